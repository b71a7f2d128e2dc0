"""A static transform tree from ``/tf_static`` and chain lookups through it.

Each ``TransformStamped`` gives ``T_parent_child`` (``header.frame_id`` -> ``child_frame_id``).
``lookup(target, source)`` composes the chain between any two connected frames, walking edges in
either direction (inverting where the chain goes child -> parent), and returns
``T_target_source``. Frame ids are compared without a leading ``/`` (ROS1 tf allowed one).
"""

from __future__ import annotations

from collections import deque
from typing import Any, Iterable

import numpy as np

from ..errors import TransformNotFoundError
from ._se3 import invert, make_transform, quat_to_matrix

__all__ = ["TfTree"]


def _norm(frame: str) -> str:
    return frame.lstrip("/")


class TfTree:
    """Static transforms keyed by (parent, child); the last message wins for a repeated pair."""

    def __init__(self) -> None:
        self.edges: dict[tuple[str, str], np.ndarray] = {}

    def add(self, parent: str, child: str, T_parent_child: np.ndarray) -> None:
        self.edges[(_norm(parent), _norm(child))] = np.asarray(T_parent_child, dtype=np.float64)

    def add_message(self, msg: Any) -> None:
        """Add every transform of a ``tf2_msgs/TFMessage``."""
        for ts in msg.transforms:
            tr, q = ts.transform.translation, ts.transform.rotation
            R = quat_to_matrix(np.array([q.x, q.y, q.z, q.w]))
            self.add(ts.header.frame_id, ts.child_frame_id, make_transform(R, [tr.x, tr.y, tr.z]))

    @classmethod
    def from_messages(cls, msgs: Iterable[Any]) -> "TfTree":
        tree = cls()
        for m in msgs:
            tree.add_message(m)
        return tree

    @property
    def frames(self) -> list[str]:
        return sorted({f for e in self.edges for f in e})

    def lookup(self, target: str, source: str) -> np.ndarray:
        """``T_target_source`` (4, 4): maps points in ``source`` into ``target``."""
        target, source = _norm(target), _norm(source)
        if target == source:
            return np.eye(4)
        adj: dict[str, list[tuple[str, np.ndarray]]] = {}
        for (p, c), T in self.edges.items():
            adj.setdefault(p, []).append((c, T))  # T_p_c: from p, stepping to c multiplies by T_p_c
            adj.setdefault(c, []).append((p, invert(T)))
        # BFS from target; acc = T_target_node
        seen = {target: np.eye(4)}
        todo = deque([target])
        while todo:
            node = todo.popleft()
            for nxt, T in adj.get(node, []):
                if nxt not in seen:
                    seen[nxt] = seen[node] @ T
                    if nxt == source:
                        return seen[nxt]
                    todo.append(nxt)
        known = ", ".join(self.frames) or "(none)"
        raise TransformNotFoundError(
            f"no transform chain from {source!r} to {target!r} in the static tf tree; frames: {known}"
        )
