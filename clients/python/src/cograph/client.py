"""``Client``: the cograph REST API over httpx."""

from __future__ import annotations

import json
import os
import tempfile
import time
from typing import Any, Dict, Iterator, List, Optional, Sequence, Union

import httpx

from .models import (
    AlignmentDecision,
    Delta,
    GlobalMap,
    MapChange,
    MapHistoryEntry,
    QueryHit,
    Robot,
    UploadReceipt,
)


class CographError(Exception):
    """The service refused a request: ``status`` is the HTTP status, ``code``
    the service's stable error code (``seq_gap``, ``no_text_model``, ...),
    ``field`` the offending field when one is to blame."""

    def __init__(
        self,
        status: int,
        code: str,
        message: str,
        field: Optional[str] = None,
        retry_after: Optional[float] = None,
    ):
        super().__init__(f"{status} {code}: {field + ': ' if field else ''}{message}")
        self.status = status
        self.code = code
        self.message = message
        self.field = field
        #: Seconds the service said to wait before sending again (429, 503).
        self.retry_after = retry_after

    @property
    def transient(self) -> bool:
        """Whether the service said to send the request again later (503: a
        copy still being stored, shutting down; 429 with Retry-After), not
        ``writes_stopped``, which waits for an operator's restart."""
        if self.code == "writes_stopped":
            return False
        return self.status == 503 or (self.status == 429 and self.retry_after is not None)


#: Most times ``Client.push`` sends a delta again after a transient refusal.
UPLOAD_RETRIES = 8


class Client:
    """A cograph map service at ``base_url`` (e.g. ``http://127.0.0.1:8080``),
    with a ``token`` when the service checks them (default: ``$COGRAPH_TOKEN``),
    for one of its maps: ``map`` (default: ``$COGRAPH_MAP``, else
    ``"default"``, the map of the routes under ``/v1``; others are under
    ``/v1/maps/{map}``). Use it as a context manager, or call ``close()``."""

    def __init__(
        self,
        base_url: str,
        token: Optional[str] = None,
        timeout: float = 30.0,
        map: Optional[str] = None,
    ):
        token = token if token is not None else os.environ.get("COGRAPH_TOKEN")
        headers = {"authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=base_url.rstrip("/"), timeout=timeout, headers=headers)
        #: The map this client works on.
        self.map_name: str = map if map is not None else os.environ.get("COGRAPH_MAP", "default")
        self._routes = "/v1" if self.map_name == "default" else f"/v1/maps/{self.map_name}"

    def _in_map(self, path: str) -> str:
        # A route of the client's map: ``path`` after ``/v1`` or ``/v1/maps/{map}``.
        return f"{self._routes}{path}"

    def maps(self) -> List[Dict[str, Any]]:
        """Every map of the deployment, ``default`` first (``GET /v1/maps``):
        each its ``name``, ``thresholds`` and ``created_at``."""
        return self._answer(self._http.get("/v1/maps"))["maps"]

    def create_map(self, name: str, thresholds: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
        """Makes map ``name`` (``PUT /v1/maps/{map}``, admin), with merge
        ``thresholds`` (default: the server's), or answers it as it is."""
        body: Dict[str, Any] = {} if thresholds is None else {"thresholds": thresholds}
        return self._answer(self._http.put(f"/v1/maps/{name}", json=body))

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Closes the connections."""
        self._http.close()

    def _answer(self, r: httpx.Response) -> Any:
        if r.is_success:
            return r.json()
        try:
            retry_after: Optional[float] = float(r.headers["retry-after"])
        except (KeyError, ValueError):
            retry_after = None
        try:
            e = r.json()["error"]
            code, message, field = e["code"], e["message"], e.get("field")
        except (ValueError, KeyError, TypeError):
            code, message, field = "unexpected", r.text, None
        raise CographError(r.status_code, code, message, field, retry_after)

    def info(self) -> Dict[str, Any]:
        """Feature dimension, codecs, merge thresholds, limits (``GET /v1/info``)."""
        return self._answer(self._http.get(self._in_map("/info")))

    def robots(self) -> List[Robot]:
        """Every robot the service knows, by name."""
        return [Robot.from_json(r) for r in self._answer(self._http.get(self._in_map("/robots")))["robots"]]

    def alignments(self, robot: str) -> List[AlignmentDecision]:
        """Every alignment decision about ``robot``, oldest first."""
        j = self._answer(self._http.get(self._in_map(f"/robots/{robot}/alignments")))
        return [AlignmentDecision.from_json(a) for a in j["alignments"]]

    def map(self, features: bool = False, at: Optional[str] = None) -> GlobalMap:
        """The global map; with ``at`` (RFC 3339), as it was then."""
        params: Dict[str, str] = {"features": str(features).lower()}
        if at is not None:
            params["at"] = at
        return GlobalMap.from_json(self._answer(self._http.get(self._in_map("/map"), params=params)))

    def map_history(self) -> List[MapHistoryEntry]:
        """Every recorded change to the global map (one per stored delta),
        oldest first."""
        j = self._answer(self._http.get(self._in_map("/map/history")))
        return [MapHistoryEntry.from_json(c) for c in j["changes"]]

    def spark_dsg(self, at: Optional[str] = None) -> Dict[str, Any]:
        """The global map as Spark-DSG node-link JSON (a dict)."""
        params = {"format": "spark-dsg"}
        if at is not None:
            params["at"] = at
        return self._answer(self._http.get(self._in_map("/map"), params=params))

    def export_spark_dsg(self, path: Union[str, "os.PathLike[str]"], at: Optional[str] = None) -> Dict[str, Any]:
        """Writes the Spark-DSG JSON to ``path`` (whole or not at all) and returns it;
        ``spark_dsg.DynamicSceneGraph.load(path)`` reads it."""
        doc = self.spark_dsg(at)
        folder = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(doc, f)
            os.replace(tmp, path)
        except BaseException:
            os.unlink(tmp)
            raise
        return doc

    def backup(self, path: Union[str, "os.PathLike[str]"]) -> Dict[str, Any]:
        """Writes a consistent copy of the service's database to ``path`` (whole
        or not at all; ``GET /v1/backup``, an admin's with auth on) while robots
        go on uploading; what it holds: ``bytes``, ``deltas``, ``last_order``,
        ``last_received_at``. ``cogctl restore`` checks and restores it."""
        folder = os.path.dirname(os.path.abspath(path))
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".partial")
        try:
            with os.fdopen(fd, "wb") as f, self._http.stream("GET", self._in_map("/backup")) as r:
                if not r.is_success:
                    r.read()
                    self._answer(r)
                size = 0
                for chunk in r.iter_bytes():
                    f.write(chunk)
                    size += len(chunk)
                f.flush()
                os.fsync(f.fileno())
                h = r.headers
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        last = h.get("x-cograph-last-order")
        return {
            "bytes": size,
            "deltas": int(h.get("x-cograph-deltas", "0")),
            "last_order": int(last) if last is not None else None,
            "last_received_at": h.get("x-cograph-last-received-at"),
        }

    def query(
        self,
        text: Optional[str] = None,
        embedding: Optional[Sequence[float]] = None,
        k: int = 5,
        robot: Optional[str] = None,
        near: Optional[Dict[str, Any]] = None,
        at: Optional[str] = None,
        exact: bool = False,
    ) -> List[QueryHit]:
        """The ``k`` nodes nearest to words (``text``, embedded by the
        service's text model) or to an ``embedding`` (D floats), best first;
        optionally only ``robot``'s, only within ``near`` =
        ``{"center": [x, y, z], "radius": r}``, or as the map was ``at``.
        ``exact`` ranks every node even where a large map would rank only
        its ANN index's candidates."""
        if (text is None) == (embedding is None):
            raise ValueError("give exactly one of text and embedding")
        body: Dict[str, Any] = {"k": k}
        if text is not None:
            body["text"] = text
        if embedding is not None:
            body["embedding"] = [float(v) for v in embedding]
        if robot is not None:
            body["robot"] = robot
        if near is not None:
            body["near"] = near
        if at is not None:
            body["at"] = at
        if exact:
            body["exact"] = True
        j = self._answer(self._http.post(self._in_map("/query"), json=body))
        return [QueryHit.from_json(h) for h in j["results"]]

    def push(self, robot: str, delta: Union[Delta, Dict[str, Any]]) -> UploadReceipt:
        """Uploads one delta of ``robot``'s graph (a ``Delta`` or its JSON dict).
        Sent again, as the service says (``Retry-After``, at most 10 s), while
        it answers that the refusal is transient (``CographError.transient``),
        up to ``UPLOAD_RETRIES`` times: a delta is idempotent, so a copy that
        did land gets its stored answer."""
        body = delta.to_json() if isinstance(delta, Delta) else delta
        fallback = 0.2
        for attempt in range(UPLOAD_RETRIES + 1):
            r = self._http.post(self._in_map(f"/robots/{robot}/deltas"), json=body)
            try:
                return UploadReceipt.from_json(self._answer(r))
            except CographError as e:
                if not e.transient or attempt == UPLOAD_RETRIES:
                    raise
                time.sleep(min(e.retry_after if e.retry_after is not None else fallback, 10.0))
                fallback *= 2
        raise AssertionError("unreachable")

    def changes(self) -> Iterator[MapChange]:
        """The live change feed (``GET /v1/events``): a snapshot of the whole
        map, then every change, until the server stops or the caller stops
        iterating."""
        with self._http.stream("GET", self._in_map("/events"), timeout=httpx.Timeout(None, connect=10.0)) as r:
            if not r.is_success:
                r.read()
                self._answer(r)
            data: List[str] = []
            event = "message"
            for line in r.iter_lines():
                if line == "":
                    if event == "change" and data:
                        yield MapChange.from_json(json.loads("\n".join(data)))
                    data, event = [], "message"
                elif line.startswith(":"):
                    continue  # keep-alive comment
                elif line.startswith("event:"):
                    event = line[6:].strip()
                elif line.startswith("data:"):
                    data.append(line[5:].lstrip(" "))
