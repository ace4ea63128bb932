"""The service's JSON model as typed, immutable results (see the REST API in the
repository's README, or ``/openapi.json`` on a running server)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Sequence, Tuple

Vec3 = Tuple[float, float, float]


def _vec3(v: Sequence[float]) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


@dataclass(frozen=True)
class Alignment:
    """A robot's alignment: ``aligned`` (with its transform) or ``pending``."""

    state: str
    yaw: Optional[float]
    translation: Optional[Vec3]
    matched_pairs: int
    inliers: int
    runner_up: int = 0
    pending_group: List[str] = field(default_factory=list)
    conflicts: int = 0
    last_decision: Optional[str] = None

    @classmethod
    def from_json(cls, j: Dict[str, Any]) -> "Alignment":
        t = j.get("translation")
        return cls(
            state=j["state"],
            yaw=j.get("yaw"),
            translation=_vec3(t) if t is not None else None,
            matched_pairs=j["matched_pairs"],
            inliers=j["inliers"],
            runner_up=j.get("runner_up", 0),
            pending_group=list(j.get("pending_group", [])),
            conflicts=j.get("conflicts", 0),
            last_decision=j.get("last_decision"),
        )

    @property
    def aligned(self) -> bool:
        """Whether the robot's nodes are in the global map."""
        return self.state == "aligned"

    @property
    def withdrawn(self) -> bool:
        """Pending again because its alignment was withdrawn."""
        return self.state == "pending" and self.last_decision == "withdrawn"


@dataclass(frozen=True)
class Robot:
    """One robot as ``GET /v1/robots`` lists it."""

    robot: str
    version: int
    alignment: Alignment
    nodes: int
    edges: int
    bytes_received: int
    codec: Optional[str]
    #: Nodes received at each feature tier, by tier id ("raw": sent uncoded).
    tiers: Dict[str, int]

    @classmethod
    def from_json(cls, j: Dict[str, Any]) -> "Robot":
        return cls(
            robot=j["robot"],
            version=j["version"],
            alignment=Alignment.from_json(j["alignment"]),
            nodes=j["nodes"],
            edges=j["edges"],
            bytes_received=j["bytes_received"],
            codec=j.get("codec"),
            tiers=dict(j.get("tiers", {})),
        )


@dataclass(frozen=True)
class Member:
    """A robot node fused into a global node."""

    robot: str
    node: int


def _members(js: List[Dict[str, Any]]) -> List[Member]:
    return [Member(robot=m["robot"], node=m["node"]) for m in js]


@dataclass(frozen=True)
class MapNode:
    """A node of the global map, in the global frame."""

    id: int
    position: Vec3
    size: Vec3
    label: str
    members: List[Member]
    feature: Optional[List[float]] = None

    @classmethod
    def from_json(cls, j: Dict[str, Any]) -> "MapNode":
        return cls(
            id=j["id"],
            position=_vec3(j["position"]),
            size=_vec3(j["size"]),
            label=j["label"],
            members=_members(j["members"]),
            feature=j.get("feature"),
        )

    @property
    def robots(self) -> List[str]:
        """The robots that saw it, each once."""
        return sorted({m.robot for m in self.members})


@dataclass(frozen=True)
class GlobalMap:
    """``GET /v1/map``: nodes and edges (as pairs of node ids)."""

    nodes: List[MapNode]
    edges: List[Tuple[int, int]]

    @classmethod
    def from_json(cls, j: Dict[str, Any]) -> "GlobalMap":
        return cls(
            nodes=[MapNode.from_json(n) for n in j["nodes"]],
            edges=[(a, b) for a, b in j["edges"]],
        )

    def node(self, id: int) -> Optional[MapNode]:
        """The node with this id, if any."""
        return next((n for n in self.nodes if n.id == id), None)


@dataclass(frozen=True)
class QueryHit:
    """One ranked result of a query."""

    node: int
    score: float
    label: str
    position: Vec3
    size: Vec3
    members: List[Member]

    @classmethod
    def from_json(cls, j: Dict[str, Any]) -> "QueryHit":
        return cls(
            node=j["node"],
            score=j["score"],
            label=j["label"],
            position=_vec3(j["position"]),
            size=_vec3(j["size"]),
            members=_members(j["members"]),
        )


@dataclass(frozen=True)
class UploadReceipt:
    """The answer to an accepted delta."""

    robot: str
    version: int
    alignment: Alignment
    global_nodes_created: int
    global_nodes_merged: int
    bytes: int

    @classmethod
    def from_json(cls, j: Dict[str, Any]) -> "UploadReceipt":
        return cls(
            robot=j["robot"],
            version=j["version"],
            alignment=Alignment.from_json(j["alignment"]),
            global_nodes_created=j["global_nodes_created"],
            global_nodes_merged=j["global_nodes_merged"],
            bytes=j["bytes"],
        )


@dataclass(frozen=True)
class AlignmentDecision:
    """One alignment decision in a robot's history."""

    robot_version: int
    kind: str
    via: Optional[str]
    yaw: float
    translation: Vec3
    matched_pairs: int
    inliers: int
    runner_up: int
    decided_at: str
    conflicts: int = 0

    @classmethod
    def from_json(cls, j: Dict[str, Any]) -> "AlignmentDecision":
        return cls(
            robot_version=j["robot_version"],
            kind=j["kind"],
            via=j.get("via"),
            yaw=j["yaw"],
            translation=_vec3(j["translation"]),
            matched_pairs=j["matched_pairs"],
            inliers=j["inliers"],
            runner_up=j["runner_up"],
            decided_at=j["decided_at"],
            conflicts=j.get("conflicts", 0),
        )


@dataclass(frozen=True)
class MapHistoryEntry:
    """One recorded change to the global map: the delta that made it, and
    when it was received (RFC 3339, for ``Client.map(at=...)``)."""

    at: str
    robot: str
    seq: int

    @classmethod
    def from_json(cls, j: Dict[str, Any]) -> "MapHistoryEntry":
        return cls(at=j["at"], robot=j["robot"], seq=j["seq"])


@dataclass(frozen=True)
class MapChange:
    """One event of the change feed; the first is a snapshot of the whole map."""

    sequence: int
    snapshot: bool
    upserted: List[MapNode]
    removed: List[int]
    added_edges: List[Tuple[int, int]]
    removed_edges: List[Tuple[int, int]]

    @classmethod
    def from_json(cls, j: Dict[str, Any]) -> "MapChange":
        return cls(
            sequence=j["sequence"],
            snapshot=j["snapshot"],
            upserted=[MapNode.from_json(n) for n in j["upserted"]],
            removed=list(j["removed"]),
            added_edges=[(a, b) for a, b in j["added_edges"]],
            removed_edges=[(a, b) for a, b in j["removed_edges"]],
        )


@dataclass
class Node:
    """A node of a delta to upload, in the robot's own frame. Give exactly one
    of ``feature`` (the raw D floats) and ``code`` (the codec's k floats, with
    ``Delta.codec`` set)."""

    id: int
    position: Sequence[float]
    size: Sequence[float]
    label: str
    feature: Optional[Sequence[float]] = None
    code: Optional[Sequence[float]] = None

    def to_json(self) -> Dict[str, Any]:
        if (self.feature is None) == (self.code is None):
            raise ValueError(f"node {self.id}: give exactly one of feature and code")
        j: Dict[str, Any] = {
            "id": self.id,
            "position": [float(v) for v in self.position],
            "size": [float(v) for v in self.size],
            "label": self.label,
        }
        if self.feature is not None:
            j["feature"] = [float(v) for v in self.feature]
        if self.code is not None:
            j["code"] = [float(v) for v in self.code]
        return j


@dataclass
class Delta:
    """What is new in a robot's graph since its last delta; ``seq`` counts 1, 2, 3, ..."""

    seq: int
    nodes: List[Node] = field(default_factory=list)
    edges: List[Tuple[int, int]] = field(default_factory=list)
    removed_nodes: List[int] = field(default_factory=list)
    removed_edges: List[Tuple[int, int]] = field(default_factory=list)
    heading: Optional[float] = None
    codec: Optional[str] = None

    def to_json(self) -> Dict[str, Any]:
        j: Dict[str, Any] = {
            "seq": self.seq,
            "nodes": [n.to_json() for n in self.nodes],
            "edges": [list(e) for e in self.edges],
            "removed_nodes": list(self.removed_nodes),
            "removed_edges": [list(e) for e in self.removed_edges],
        }
        if self.heading is not None:
            j["heading"] = self.heading
        if self.codec is not None:
            j["codec"] = self.codec
        return j
