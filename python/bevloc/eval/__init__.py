"""Evaluation: the paper's metrics and the benchmark report (``bevloc eval``).

Modules: ``metrics`` (recall@k with the containment rule, fine RMSE, NEES, evo APE/RPE),
``config`` (EvalConfig, Method, the two GPS settings), ``data`` (a ``bevloc synth`` folder's test
trajectories per world), ``runs`` (resumable ``localize_bag`` runs and their registrations),
``coarse`` (recall of learned checkpoints and of the classical NCC baseline), ``aggregate``
(pooling over trajectories, target checks), ``report`` (Markdown tables), ``plots``,
``pipeline`` (``evaluate``) and ``cli``.
"""

from __future__ import annotations

from .config import SETTINGS, EvalConfig, Method
from .pipeline import evaluate

__all__ = ["EvalConfig", "Method", "SETTINGS", "evaluate"]
