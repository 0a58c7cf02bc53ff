"""The HTTP client of the flexid service, on the standard library (``urllib``)."""

from __future__ import annotations

import json
import urllib.error
import urllib.parse
import urllib.request
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from .types import Axis, Estimates, Event, Ingested, Parameters

#: The fields a sample record may carry, in the order the service knows them: time [s],
#: scale position [m], motor force [N], TCP acceleration [m/s^2], TCP reference position
#: [m], the periodic process force's fundamental [Hz].
FIELDS = ("t", "u", "f", "ddy", "y", "tooth_hz")
#: The fields every record needs.
REQUIRED = ("t", "u", "f")
#: Column names of a plain 2-D array, by its number of columns.
DEFAULT_FIELDS = {3: ("t", "u", "f"), 4: ("t", "u", "f", "ddy"), 5: ("t", "u", "f", "ddy", "y")}
#: Records per request by default (the service's default `--max-records` is 1 000 000).
DEFAULT_CHUNK = 200_000


class FlexidError(Exception):
    """An error answer of the service: the HTTP ``status``, the service's JSON ``code``
    (``not_found``, ``period_mismatch``, ``non_finite``…), its ``detail`` in words and, for
    a refused record, its ``index`` in the request and the records ``accepted`` before it.
    """

    def __init__(
        self,
        status: int,
        code: str,
        detail: str,
        index: Optional[int] = None,
        accepted: Optional[int] = None,
        body: Any = None,
    ):
        self.status = status
        self.code = code
        self.detail = detail
        self.index = index
        self.accepted = accepted
        self.body = body
        where = f" (record {index})" if index is not None else ""
        super().__init__(f"{status} {code}: {detail}{where}")


class FlexidConnectionError(FlexidError):
    """The service could not be reached (``code`` is ``connection``, ``status`` 0)."""


def _fields_of(names: Sequence[str], where: str) -> List[str]:
    """The known sample fields among ``names`` (exact, lower-case names), ``t,u,f``
    required."""
    known = [n for n in FIELDS if n in names]
    missing = [n for n in REQUIRED if n not in known]
    if missing:
        raise ValueError(
            f"{where}: missing column(s) {', '.join(missing)}; found {', '.join(map(str, names))}"
            f" (the fields are {', '.join(FIELDS)})"
        )
    return known


def pack_samples(data: Any, fields: Optional[Sequence[str]] = None) -> Tuple[List[str], np.ndarray]:
    """The fields and the ``(n, len(fields))`` float64 array of ``data``:

    - a 2-D numpy array (or nested sequence), columns ``t,u,f[,ddy[,y]]`` or as ``fields``
      names them;
    - a numpy structured array, a pandas DataFrame or a mapping of column name to 1-D
      array: the columns named ``t, u, f`` and any of ``ddy, y, tooth_hz`` (other columns
      are ignored).

    An optional column that is NaN throughout is left out (the binary format has no
    missing value); a NaN elsewhere is sent, and the service refuses it as ``non_finite``.
    """
    if hasattr(data, "columns") and hasattr(data, "to_numpy"):  # a pandas DataFrame
        names = [str(c) for c in data.columns]
        chosen = list(fields) if fields else _fields_of(names, "DataFrame")
        cols = {n: np.asarray(data[n].to_numpy(), dtype=np.float64) for n in chosen}
    elif isinstance(data, Mapping):
        names = [str(k) for k in data.keys()]
        chosen = list(fields) if fields else _fields_of(names, "dict of columns")
        cols = {n: np.asarray(data[n], dtype=np.float64).reshape(-1) for n in chosen}
    elif isinstance(data, np.ndarray) and data.dtype.names:
        names = list(data.dtype.names)
        chosen = list(fields) if fields else _fields_of(names, "structured array")
        cols = {n: np.asarray(data[n], dtype=np.float64) for n in chosen}
    else:
        arr = np.asarray(data, dtype=np.float64)
        if arr.ndim != 2:
            raise ValueError(f"a sample array is 2-D (records x fields); got shape {arr.shape}")
        if fields is None:
            if arr.shape[1] not in DEFAULT_FIELDS:
                raise ValueError(
                    f"an array of {arr.shape[1]} columns needs `fields` (3 to 5 columns are "
                    "read as t,u,f[,ddy[,y]])"
                )
            fields = DEFAULT_FIELDS[arr.shape[1]]
        if len(fields) != arr.shape[1]:
            raise ValueError(f"{len(fields)} fields named for {arr.shape[1]} columns")
        cols = {n: arr[:, i] for i, n in enumerate(fields)}
        chosen = list(fields)
    unknown = [n for n in chosen if n not in FIELDS]
    if unknown:
        raise ValueError(f"unknown field(s) {', '.join(unknown)} (known: {', '.join(FIELDS)})")
    if len(set(chosen)) != len(chosen):
        raise ValueError(f"a field named twice in {', '.join(chosen)}")
    lengths = {n: len(c) for n, c in cols.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"columns of different lengths: {lengths}")
    chosen = [n for n in chosen if n in REQUIRED or not np.all(np.isnan(cols[n]))]
    packed = np.empty((lengths[chosen[0]], len(chosen)), dtype="<f8")
    for i, n in enumerate(chosen):
        packed[:, i] = cols[n]
    return chosen, packed


class EventStream:
    """The Server-Sent Events of an axis, as an iterator of :class:`~flexid_client.types.Event`.

    The connection is open once the stream is made (events from then on are delivered);
    ``close()`` (or leaving a ``with`` block) ends it. ``timeout`` bounds the wait for a
    byte (the service sends a keep-alive comment every 15 s); past it ``next()`` raises
    ``TimeoutError``.
    """

    def __init__(self, response):
        self._response = response
        self.last_event_id: Optional[str] = None

    def __iter__(self) -> "EventStream":
        return self

    def __next__(self) -> Event:
        kind, data, ident = "message", [], None
        while True:
            try:
                line = self._response.readline()
            except OSError as e:  # socket.timeout is an OSError
                if "timed out" in str(e):
                    raise TimeoutError("no event within the stream's timeout") from e
                raise
            if not line:
                raise StopIteration
            line = line.decode("utf-8").rstrip("\r\n")
            if line == "":
                if data:
                    if ident is not None:
                        self.last_event_id = ident
                    return Event.parse(kind, ident, json.loads("\n".join(data)))
                kind, data, ident = "message", [], None
                continue
            if line.startswith(":"):
                continue  # a comment: the keep-alive
            name, _, value = line.partition(":")
            value = value[1:] if value.startswith(" ") else value
            if name == "event":
                kind = value
            elif name == "data":
                data.append(value)
            elif name == "id":
                ident = value

    def close(self) -> None:
        self._response.close()

    def __enter__(self) -> "EventStream":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Client:
    """A client of one flexid service.

    >>> c = Client("http://127.0.0.1:8080")              # doctest: +SKIP
    >>> c.create_axis("x", sample_period_s=1e-4)         # doctest: +SKIP
    >>> c.post_samples("x", {"t": t, "u": u, "f": f, "ddy": ddy})   # doctest: +SKIP
    >>> c.parameters("x").ekf.fn_hz                      # doctest: +SKIP

    ``token`` is the service's bearer token (``flexid serve --token``), ``timeout`` the
    seconds to wait for an answer.
    """

    def __init__(self, base_url: str, token: Optional[str] = None, timeout: float = 60.0):
        self.base_url = base_url.rstrip("/")
        self.token = token
        self.timeout = timeout

    # ---- plumbing ---------------------------------------------------------------------

    def _request(
        self,
        method: str,
        path: str,
        *,
        query: Optional[Dict[str, Any]] = None,
        body: Optional[bytes] = None,
        headers: Optional[Dict[str, str]] = None,
        timeout: Optional[float] = None,
        stream: bool = False,
    ):
        url = self.base_url + path
        if query:
            q = {k: v for k, v in query.items() if v is not None}
            if q:
                url += "?" + urllib.parse.urlencode(q)
        h = dict(headers or {})
        if self.token:
            h["Authorization"] = "Bearer " + self.token
        req = urllib.request.Request(url, data=body, method=method, headers=h)
        try:
            resp = urllib.request.urlopen(req, timeout=self.timeout if timeout is None else timeout)
        except urllib.error.HTTPError as e:
            raw = e.read()
            try:
                doc = json.loads(raw)
            except ValueError:
                doc = None
            if isinstance(doc, dict) and "error" in doc:
                raise FlexidError(
                    e.code,
                    doc["error"],
                    doc.get("detail", ""),
                    doc.get("index"),
                    doc.get("accepted"),
                    doc,
                ) from None
            raise FlexidError(e.code, "http", raw.decode("utf-8", "replace")[:500], body=raw) from None
        except urllib.error.URLError as e:
            raise FlexidConnectionError(0, "connection", f"{url}: {e.reason}") from None
        if stream:
            return resp
        with resp:
            raw = resp.read()
        return json.loads(raw) if raw else None

    def _json(self, method: str, path: str, doc: Any = None, **kw):
        body = None if doc is None else json.dumps(doc).encode()
        headers = {"Content-Type": "application/json"} if body is not None else {}
        return self._request(method, path, body=body, headers=headers, **kw)

    @staticmethod
    def _axis_path(axis_id: str) -> str:
        return "/v1/axes/" + urllib.parse.quote(axis_id, safe="")

    # ---- the API -----------------------------------------------------------------------

    def healthy(self) -> bool:
        """``GET /healthz``: whether the service answers ``ok``."""
        return self._request("GET", "/healthz").get("status") == "ok"

    def create_axis(
        self,
        id: str,
        sample_period_s: float,
        initial: Optional[Mapping[str, float]] = None,
        identifiers: Optional[Sequence[str]] = None,
        sensors: Optional[Mapping[str, float]] = None,
    ) -> Axis:
        """``POST /v1/axes``. ``initial``: the starting guess, ``{fn_hz or wn_rad_s, xi,
        m1_kg, mu}`` (default: the service's generic guess); ``identifiers``: ``["ekf",
        "rls"]`` or one of them; ``sensors``: ``{"acc_bandwidth_hz", "acc_noise_m_s2",
        "scale_resolution_m", "force_noise_n"}``, any of them (the accelerometer's noise and
        the scale's step left out are read off the axis's first second of samples; the
        axis's ``sensors`` says which figure is in use and where it came from)."""
        doc: Dict[str, Any] = {"id": id, "sample_period_s": float(sample_period_s)}
        if initial is not None:
            doc["initial"] = {k: float(v) for k, v in dict(initial).items()}
        if identifiers is not None:
            doc["identifiers"] = list(identifiers)
        if sensors is not None:
            doc["sensors"] = {k: float(v) for k, v in dict(sensors).items()}
        return Axis.from_json(self._json("POST", "/v1/axes", doc))

    def axes(self) -> List[Axis]:
        """``GET /v1/axes``."""
        return [Axis.from_json(a) for a in self._request("GET", "/v1/axes")["axes"]]

    def axis(self, id: str) -> Axis:
        """``GET /v1/axes/{id}``."""
        return Axis.from_json(self._request("GET", self._axis_path(id)))

    def delete_axis(self, id: str) -> None:
        """``DELETE /v1/axes/{id}``."""
        self._request("DELETE", self._axis_path(id))

    def post_samples(
        self,
        id: str,
        data: Any,
        fields: Optional[Sequence[str]] = None,
        chunk: int = DEFAULT_CHUNK,
    ) -> Ingested:
        """``POST /v1/axes/{id}/samples`` as packed little-endian f64 records
        (``application/octet-stream``, the fields in ``X-Flexid-Fields``).

        ``data``: a 2-D numpy array (columns ``t,u,f[,ddy[,y]]``, or as ``fields`` names
        them), a structured array, a pandas DataFrame or a dict of columns — see
        :func:`pack_samples`. SI units: ``t`` [s], ``u`` [m], ``f`` [N], ``ddy`` [m/s²],
        ``y`` [m]. Sent in requests of at most ``chunk`` records; each is applied up to
        its first bad record, which raises :class:`FlexidError` (``accepted`` counts the
        records applied by the whole call before it).
        """
        names, packed = pack_samples(data, fields)
        if chunk < 1:
            raise ValueError("chunk: at least one record per request")
        total: Optional[Ingested] = None
        accepted = gaps = restarts = swaps = requests = 0
        for start in range(0, max(len(packed), 1), chunk):
            part = packed[start : start + chunk]
            try:
                doc = self._request(
                    "POST",
                    self._axis_path(id) + "/samples",
                    body=part.tobytes(),
                    headers={
                        "Content-Type": "application/octet-stream",
                        "X-Flexid-Fields": ",".join(names),
                    },
                )
            except FlexidError as e:
                if e.index is not None:
                    e.index += start
                e.accepted = accepted + (e.accepted or 0)
                raise
            total = Ingested.from_json(doc)
            accepted += total.accepted
            gaps += total.gaps_bridged
            restarts += total.restarts
            swaps += total.swaps
            requests += 1
        assert total is not None
        return Ingested(
            accepted=accepted,
            samples=total.samples,
            snapshot_samples=total.snapshot_samples,
            gaps_bridged=gaps,
            restarts=restarts,
            swaps=swaps,
            requests=requests,
        )

    def parameters(self, id: str) -> Parameters:
        """``GET /v1/axes/{id}/parameters``: every identifier's estimate, the observer's
        parameters, the truth of a simulated axis, health."""
        return Parameters.from_json(self._request("GET", self._axis_path(id) + "/parameters"))

    def estimates(self, id: str, since: Optional[float] = None, limit: Optional[int] = None) -> Estimates:
        """``GET /v1/axes/{id}/estimates``: the observer's latest TCP estimate and its
        decimated history, oldest first; ``since`` [s] (entries after it) and ``limit``
        (the newest so many) are passed to the service as query parameters."""
        q = {"since": None if since is None else repr(float(since)), "limit": limit}
        return Estimates.from_json(self._request("GET", self._axis_path(id) + "/estimates", query=q))

    def observer(self, id: str) -> Dict[str, Any]:
        """``GET /v1/axes/{id}/observer`` (the matrices and swap log), as JSON."""
        return self._request("GET", self._axis_path(id) + "/observer")

    def drift(self, id: str, since: Optional[float] = None, limit: Optional[int] = None) -> Dict[str, Any]:
        """``GET /v1/axes/{id}/drift``, as JSON; ``since`` [s] (history entries after it)
        and ``limit`` (the newest so many) are passed to the service as query parameters,
        as for :meth:`estimates`."""
        q = {"since": None if since is None else repr(float(since)), "limit": limit}
        return self._request("GET", self._axis_path(id) + "/drift", query=q)

    def sensitivity(self, id: str) -> Dict[str, Any]:
        """``GET /v1/axes/{id}/sensitivity`` (the paper's figure 5), as JSON."""
        return self._request("GET", self._axis_path(id) + "/sensitivity")

    def simulate(self, id: str, scenario: str, speed: float = 1.0, **extra: Any) -> Dict[str, Any]:
        """``POST /v1/axes/{id}/simulate``: streams a built-in **simulated** axis into
        ``id`` (``duration_s``, ``loop``, ``seed`` as keywords)."""
        return self._json(
            "POST", self._axis_path(id) + "/simulate", dict(scenario=scenario, speed=speed, **extra)
        )

    def events(
        self, id: str, last_event_id: Optional[str] = None, timeout: Optional[float] = 60.0
    ) -> EventStream:
        """``GET /v1/axes/{id}/events``: ``swap``, ``alarm`` and ``gap`` as they happen and
        ``parameters`` once a second, as an :class:`EventStream` (iterate it; close it, or
        use it in a ``with`` block). ``last_event_id`` asks for the events after that one
        that the axis still keeps; ``timeout`` [s] bounds the wait for a byte."""
        headers = {"Accept": "text/event-stream"}
        if last_event_id is not None:
            headers["Last-Event-ID"] = str(last_event_id)
        resp = self._request(
            "GET", self._axis_path(id) + "/events", headers=headers, timeout=timeout, stream=True
        )
        return EventStream(resp)

