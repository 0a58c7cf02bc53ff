"""Python client of the flexid service: online identification of the flexible dynamics
of machine-tool feed axes (two-mass model: ``wn``, ``xi``, ``M1``, ``mu``) and the TCP
observer tuned to them.

>>> from flexid_client import Client          # doctest: +SKIP
>>> c = Client("http://127.0.0.1:8080")       # doctest: +SKIP
"""

from .client import (
    DEFAULT_FIELDS,
    FIELDS,
    Client,
    EventStream,
    FlexidConnectionError,
    FlexidError,
    pack_samples,
)
from .types import (
    STATUSES,
    Alarm,
    Axis,
    Estimate,
    Estimates,
    Event,
    Figures,
    Gap,
    HealthEntry,
    Ingested,
    ObserverParams,
    Parameters,
    Params,
    Std,
    Swap,
    TcpPoint,
    Truth,
)

__version__ = "0.1.0"

__all__ = [
    "Client",
    "EventStream",
    "FlexidError",
    "FlexidConnectionError",
    "pack_samples",
    "FIELDS",
    "DEFAULT_FIELDS",
    "STATUSES",
    "Alarm",
    "Axis",
    "Estimate",
    "Estimates",
    "Event",
    "Figures",
    "Gap",
    "HealthEntry",
    "Ingested",
    "ObserverParams",
    "Parameters",
    "Params",
    "Std",
    "Swap",
    "TcpPoint",
    "Truth",
]
