"""Matching a ground representation against the aerial map: the interfaces of a mode (``base``:
its ``GroundWindow`` and its ``Matcher``), correlation volumes and their statistics (``volume``),
and the two modes built on them (``classical``, ``learned``)."""

from __future__ import annotations

from .base import GroundWindow, Matcher
from .volume import (
    DenseScanConfig,
    VolumeStats,
    chip_scores,
    dense_scan,
    fuse_volumes,
    offset_centres,
    paper_weights,
    volume_stats,
    volume_stats_from_prob,
)

__all__ = [
    "DenseScanConfig",
    "GroundWindow",
    "Matcher",
    "VolumeStats",
    "chip_scores",
    "dense_scan",
    "fuse_volumes",
    "offset_centres",
    "paper_weights",
    "volume_stats",
    "volume_stats_from_prob",
]
