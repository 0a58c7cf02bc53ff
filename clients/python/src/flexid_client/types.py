"""Typed results of the flexid API: one dataclass per response shape of ``/v1``.

Every ``from_json`` takes the service's JSON object and keeps what it does not know in
``raw`` (so that a newer service's extra fields never break an older client). Units are SI
and in the field names, as on the wire (``fn_hz``, ``m1_kg``, ``y_m``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional

#: The status words of an identifier's estimate, as the service says them.
STATUSES = (
    "converging",
    "converged",
    "insufficient_excitation",
    "diverged",
    "disturbed",
)


def _opt(cls, value):
    return None if value is None else cls.from_json(value)


@dataclass(frozen=True)
class Params:
    """Modal parameters of the two-mass model."""

    wn_rad_s: float  #: natural frequency [rad/s]
    fn_hz: float  #: natural frequency [Hz]
    xi: float  #: damping ratio [-]
    m1_kg: float  #: slide mass M1 [kg]
    mu: float  #: mass ratio M2/M1 [-]

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Params":
        return cls(
            wn_rad_s=float(d["wn_rad_s"]),
            fn_hz=float(d["fn_hz"]),
            xi=float(d["xi"]),
            m1_kg=float(d["m1_kg"]),
            mu=float(d["mu"]),
        )


@dataclass(frozen=True)
class Std:
    """Standard deviations of the parameters."""

    wn_rad_s: float
    xi: float
    m1_kg: float
    mu: float

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Std":
        return cls(float(d["wn_rad_s"]), float(d["xi"]), float(d["m1_kg"]), float(d["mu"]))


@dataclass(frozen=True)
class Figures:
    """The figures behind an identifier's status."""

    nis: float  #: mean normalised innovation squared (1 when consistent)
    excitation: float
    excitation_threshold: float
    resets: int
    #: a force on the TCP keeps the accelerometer out of the update (status ``disturbed``)
    tcp_force: bool = False
    #: a second structural mode above the first [Hz] (``None`` while none is named)
    second_mode_hz: Optional[float] = None
    #: the part of ``std`` that allows for a parameter that moves; the rest,
    #: ``sqrt(std² - tracking_std²)``, is the estimation part (``None`` from an older server)
    tracking_std: Optional[Std] = None

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Figures":
        return cls(
            float(d["nis"]),
            float(d["excitation"]),
            float(d["excitation_threshold"]),
            int(d["resets"]),
            bool(d.get("tcp_force", False)),
            None if d.get("second_mode_hz") is None else float(d["second_mode_hz"]),
            None if d.get("tracking_std") is None else Std.from_json(d["tracking_std"]),
        )


@dataclass(frozen=True)
class Estimate:
    """One identifier's estimate (EKF or RLS)."""

    status: str  #: one of :data:`STATUSES`
    params: Params
    m2_kg: float  #: headstock mass mu M1 [kg]
    std: Std
    figures: Figures

    @property
    def fn_hz(self) -> float:
        return self.params.fn_hz

    @property
    def wn_rad_s(self) -> float:
        return self.params.wn_rad_s

    @property
    def xi(self) -> float:
        return self.params.xi

    @property
    def m1_kg(self) -> float:
        return self.params.m1_kg

    @property
    def mu(self) -> float:
        return self.params.mu

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Estimate":
        return cls(
            status=d["status"],
            params=Params.from_json(d),
            m2_kg=float(d["m2_kg"]),
            std=Std.from_json(d["std"]),
            figures=Figures.from_json(d["figures"]),
        )


@dataclass(frozen=True)
class HealthEntry:
    """One thing wrong with an axis's data (``issue``), its figures and words."""

    issue: str
    detail: str
    fields: Dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "HealthEntry":
        rest = {k: v for k, v in d.items() if k not in ("issue", "detail")}
        return cls(issue=d["issue"], detail=d.get("detail", ""), fields=rest)


@dataclass(frozen=True)
class ObserverParams:
    """The observer's matrices: the parameters they were built from, their version."""

    params: Params
    version: int
    swaps: int
    refused: Dict[str, int]

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "ObserverParams":
        return cls(
            params=Params.from_json(d),
            version=int(d["version"]),
            swaps=int(d["swaps"]),
            refused=dict(d.get("refused", {})),
        )


@dataclass(frozen=True)
class Truth:
    """The simulator's truth on a simulated axis (never a measurement)."""

    params: Params
    t: float  #: time [s]

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Truth":
        return cls(params=Params.from_json(d), t=float(d["t"]))


@dataclass(frozen=True)
class Parameters:
    """``GET /v1/axes/{id}/parameters`` (and the SSE ``parameters`` event)."""

    axis: str
    samples: int
    t: Optional[float]  #: time of the last sample [s]
    active: Optional[str]  #: the identifier the observer follows (``ekf``, ``rls``)
    ekf: Optional[Estimate]
    rls: Optional[Estimate]
    observer: ObserverParams
    truth: Optional[Truth]
    u_m: Optional[float]  #: last slide position [m]
    health: List[HealthEntry]
    raw: Dict[str, Any] = field(repr=False, compare=False, default_factory=dict)

    @property
    def active_estimate(self) -> Optional[Estimate]:
        """The estimate of the identifier the observer follows."""
        return {"ekf": self.ekf, "rls": self.rls}.get(self.active or "")

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Parameters":
        return cls(
            axis=d["axis"],
            samples=int(d["samples"]),
            t=d.get("t"),
            active=d.get("active"),
            ekf=_opt(Estimate, d.get("ekf")),
            rls=_opt(Estimate, d.get("rls")),
            observer=ObserverParams.from_json(d["observer"]),
            truth=_opt(Truth, d.get("truth")),
            u_m=d.get("u_m"),
            health=[HealthEntry.from_json(h) for h in d.get("health", [])],
            raw=d,
        )


@dataclass(frozen=True)
class Axis:
    """``GET /v1/axes/{id}``: an axis's summary."""

    id: str
    sample_period_s: float
    samples: int
    active: Optional[str]
    status: Optional[str]
    identifiers: List[str]
    simulated: bool
    health: List[HealthEntry]
    #: the sensor figures the identifiers use, each with its ``*_source``: ``stated``,
    #: ``read`` (off the axis's first second of samples) or ``default``
    sensors: Dict[str, Any] = field(default_factory=dict)
    raw: Dict[str, Any] = field(repr=False, compare=False, default_factory=dict)

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Axis":
        return cls(
            id=d["id"],
            sample_period_s=float(d["sample_period_s"]),
            samples=int(d["samples"]),
            active=d.get("active"),
            status=d.get("status"),
            identifiers=list(d.get("identifiers", [])),
            simulated=bool(d.get("simulated", False)),
            health=[HealthEntry.from_json(h) for h in d.get("health", [])],
            sensors=dict(d.get("sensors", {})),
            raw=d,
        )


@dataclass(frozen=True)
class Ingested:
    """The answer to ``POST /v1/axes/{id}/samples`` (summed over the requests of one
    :meth:`flexid_client.Client.post_samples` call)."""

    accepted: int  #: records applied by this call
    samples: int  #: records applied to the axis so far
    snapshot_samples: int  #: samples of the last committed snapshot (what survives a crash)
    gaps_bridged: int
    restarts: int
    swaps: int  #: observer swaps during this call
    requests: int = 1  #: HTTP requests the call took

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Ingested":
        return cls(
            accepted=int(d["accepted"]),
            samples=int(d["samples"]),
            snapshot_samples=int(d["snapshot_samples"]),
            gaps_bridged=int(d["gaps_bridged"]),
            restarts=int(d["restarts"]),
            swaps=int(d["swaps"]),
        )


#: The columns of :meth:`Estimates.columns`, in the order of a history entry.
TCP_FIELDS = (
    "t",
    "y_m",
    "dy_m_s",
    "ddy_m_s2",
    "ddy_spring_m_s2",
    "u_m",
    "du_m_s",
    "version",
)


@dataclass(frozen=True)
class TcpPoint:
    """The observer's TCP estimate at one sample, with what was measured there."""

    t: float  #: time [s]
    y_m: float  #: TCP position [m]
    dy_m_s: float  #: TCP velocity [m/s]
    ddy_m_s2: float  #: TCP acceleration with the external force [m/s^2]
    ddy_spring_m_s2: float  #: TCP acceleration from the spring alone [m/s^2]
    u_m: float  #: slide position, estimated [m]
    du_m_s: float  #: slide velocity [m/s]
    version: int  #: the observer matrices' version that produced it
    u_measured_m: Optional[float] = None  #: the scale's reading [m] (history only)
    y_reference_m: Optional[float] = None  #: the TCP reference, when streamed [m]

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "TcpPoint":
        return cls(
            *(float(d[k]) for k in TCP_FIELDS[:-1]),
            version=int(d["version"]),
            u_measured_m=d.get("u_measured_m"),
            y_reference_m=d.get("y_reference_m"),
        )


@dataclass(frozen=True)
class Estimates:
    """``GET /v1/axes/{id}/estimates``: the latest TCP estimate and the decimated history,
    oldest first."""

    axis: str
    latest: Optional[TcpPoint]
    history: List[TcpPoint]
    raw: Dict[str, Any] = field(repr=False, compare=False, default_factory=dict)

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Estimates":
        return cls(
            axis=d["axis"],
            latest=_opt(TcpPoint, d.get("latest")),
            history=[TcpPoint.from_json(h) for h in d.get("history", [])],
            raw=d,
        )

    def columns(self) -> Dict[str, Any]:
        """The history as one numpy array per field (``u_measured_m`` and
        ``y_reference_m`` with NaN where absent)."""
        import numpy as np

        out = {k: np.array([getattr(p, k) for p in self.history], dtype=float) for k in TCP_FIELDS}
        for k in ("u_measured_m", "y_reference_m"):
            out[k] = np.array(
                [np.nan if getattr(p, k) is None else getattr(p, k) for p in self.history],
                dtype=float,
            )
        return out

    def to_dataframe(self):
        """The history as a pandas DataFrame (needs pandas)."""
        import pandas as pd

        return pd.DataFrame(self.columns())


@dataclass(frozen=True)
class Swap:
    """The observer's matrices were swapped (SSE ``swap``)."""

    t: float
    version: int
    parameters: Params

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Swap":
        return cls(float(d["t"]), int(d["version"]), Params.from_json(d["parameters"]))


@dataclass(frozen=True)
class Alarm:
    """The drift tracker raised an alarm (SSE ``alarm``)."""

    t: float
    parameter: str
    z: float

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Alarm":
        return cls(float(d["t"]), d["parameter"], float(d["z"]))


@dataclass(frozen=True)
class Gap:
    """A gap in the stream (SSE ``gap``)."""

    t: float  #: time of the sample after the gap [s]
    missing: int  #: samples missing
    restarted: bool  #: whether the estimators restarted

    @classmethod
    def from_json(cls, d: Dict[str, Any]) -> "Gap":
        return cls(float(d["t"]), int(d["missing"]), bool(d["restarted"]))


_EVENT_TYPES = {"parameters": Parameters, "swap": Swap, "alarm": Alarm, "gap": Gap}


@dataclass(frozen=True)
class Event:
    """One Server-Sent Event of an axis: its name, its id (``None`` for ``parameters``,
    which are not numbered) and its data, typed when the name is known (else the JSON)."""

    kind: str
    id: Optional[str]
    data: Any

    @classmethod
    def parse(cls, kind: str, id: Optional[str], data: Dict[str, Any]) -> "Event":
        t = _EVENT_TYPES.get(kind)
        return cls(kind=kind, id=id, data=t.from_json(data) if t else data)
