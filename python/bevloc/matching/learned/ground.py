"""The ground side of the learned mode online: ``LearnedGround``, the window of lifted BEVs that
becomes ``E_G``."""

from __future__ import annotations

from collections import deque

import numpy as np

from ...backends import EmbeddingBackend, as_backend
from ..base import StackBuffer

__all__ = ["LearnedGround", "as_numpy"]


def as_numpy(x) -> np.ndarray:
    """A numpy array of ``x`` (a torch tensor is detached and moved to the CPU; torch is never imported)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x)


class LearnedGround:
    """The ground side online (a ``GroundWindow``): one lifted BEV per frame (computed when the
    frame arrives), the last ``GroundConfig.frames`` of them stacked into ``E_G`` on demand.

    ``model``: an ``EmbeddingBackend`` (``bevloc.backends``) or a ``BEVLocModel`` (wrapped in the
    torch backend)."""

    def __init__(self, model: EmbeddingBackend | object) -> None:
        self.backend = as_backend(model)
        self._frames: deque[tuple[np.ndarray, np.ndarray, np.ndarray]] = deque(maxlen=self.backend.cfg.ground.frames)
        self._stack = StackBuffer()  # the window's BEVs, stacked at every embedding

    def __len__(self) -> int:
        return len(self._frames)

    def ready(self) -> bool:
        """Whether the window is full (``GroundConfig.frames`` frames)."""
        return len(self._frames) == self._frames.maxlen

    def add(self, frame, odom: np.ndarray) -> None:
        """Add a ``bevloc.io.Frame`` at odometry pose ``odom`` (3,) (``GroundWindow``)."""
        self.add_images(frame.rgb, frame.depth, frame.K, frame.T_base_cam, odom)

    def add_images(self, rgb: np.ndarray, depth: np.ndarray, K: np.ndarray, T_base_cam: np.ndarray, odom: np.ndarray) -> None:
        """rgb (H, W, 3) uint8, depth (H, W) float32 m, K (3, 3), T_base_cam (4, 4), odom (3,)."""
        bev, occ = self.backend.frame_bev(rgb, depth, np.asarray(K), np.asarray(T_base_cam))
        self._frames.append((bev, np.asarray(odom, dtype=np.float64), occ))

    def coverage(self) -> float:
        """Share of pillars with data in any frame of the window (each in its own frame)."""
        if not self._frames:
            return 0.0
        occ = np.stack([o for _, _, o in self._frames]).any(axis=0)
        return float(occ.mean())

    def bevs(self) -> tuple[np.ndarray, np.ndarray]:
        """The window's per-frame BEV features (B, C, nx, ny) and odometry poses (B, 3), oldest
        first (each BEV in its own frame; for pictures: ``bevloc.localize.recording``)."""
        return np.stack([b for b, _, _ in self._frames]), np.stack([p for _, p, _ in self._frames])

    def embedding(self) -> np.ndarray:
        """E_G [D] float32 of the current window (needs ``ready()``)."""
        bevs = self._stack.stack([b for b, _, _ in self._frames])[None]
        poses = np.stack([p for _, p, _ in self._frames])[None]
        return self.backend.encode_ground(bevs, poses)[0]
