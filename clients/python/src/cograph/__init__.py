"""Python client of the cograph map service.

``Client`` speaks the REST API; results are the typed dataclasses of
``cograph.models``; a refused request raises ``CographError``.
"""

from .client import Client, CographError
from .models import (
    Alignment,
    AlignmentDecision,
    Delta,
    GlobalMap,
    MapChange,
    MapHistoryEntry,
    MapNode,
    Member,
    Node,
    QueryHit,
    Robot,
    UploadReceipt,
)

__all__ = [
    "Alignment",
    "AlignmentDecision",
    "Client",
    "CographError",
    "Delta",
    "GlobalMap",
    "MapChange",
    "MapHistoryEntry",
    "MapNode",
    "Member",
    "Node",
    "QueryHit",
    "Robot",
    "UploadReceipt",
]
