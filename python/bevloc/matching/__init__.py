"""Matching a ground representation against the aerial map: correlation volumes and their
statistics (``volume``); the coarse-to-fine policy builds on them."""

from __future__ import annotations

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
    "VolumeStats",
    "chip_scores",
    "dense_scan",
    "fuse_volumes",
    "offset_centres",
    "paper_weights",
    "volume_stats",
    "volume_stats_from_prob",
]
