"""The kernels in forked torch DataLoader workers (no deadlock) and the thread-count controls.

Each scenario runs in a fresh interpreter (``subprocess`` with a timeout), so a deadlocked worker
fails the test instead of hanging the suite, and the thread settings start from scratch.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent(
    """
    import json, os, sys
    import numpy as np
    import torch
    from torch.utils.data import DataLoader, Dataset

    import bevloc
    from bevloc import GridSpec, _core

    GRID = GridSpec()
    K = np.array([[200.0, 0, 63.5], [0, 200.0, 47.5], [0, 0, 1]])
    T = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 1.5], [0, 0, 0, 1.0]])

    def frame(seed):
        rng = np.random.default_rng(seed)
        depth = rng.uniform(1.0, 12.0, size=(96, 128)).astype(np.float32)
        feats = rng.normal(size=(8, 24, 32)).astype(np.float32)
        return feats, depth

    def work(seed):
        feats, depth = frame(seed)
        bev, occ = _core.lift_bev(feats, depth, K, T, *GRID.core_args(), 4)
        poses = np.array([[0.0, 0.0, 0.0], [0.5, 0.1, 0.05], [1.0, 0.1, 0.1]])
        stack = _core.temporal_stack(np.stack([bev] * 3), poses, GRID.voxel_size[:2], GRID.origin[:2])
        return float(np.float64(bev.sum())), int(occ.sum()), float(np.float64(stack.sum()))

    class Frames(Dataset):
        def __len__(self):
            return 6

        def __getitem__(self, i):
            return {"seed": i, "result": work(i), "threads": bevloc.get_num_threads(), "pid": os.getpid()}

    initial_threads = bevloc.get_num_threads()
    if sys.argv[1] == "set":
        bevloc.set_num_threads(2)
    parent_threads = bevloc.get_num_threads()
    expected = [work(i) for i in range(6)]  # the parent's pool is up and has run jobs
    loader = DataLoader(Frames(), batch_size=None, num_workers=2, multiprocessing_context="fork")
    items = list(loader)
    print(json.dumps({
        "initial_threads": initial_threads,
        "parent_threads": parent_threads,
        "parent_pid": os.getpid(),
        "worker_threads": sorted({it["threads"] for it in items}),
        "worker_pids": sorted({it["pid"] for it in items}),
        "same": all(tuple(it["result"]) == tuple(expected[it["seed"]]) for it in items),
        "seeds": sorted(it["seed"] for it in items),
    }))
    """
)


def _run(mode: str, env_threads: str | None) -> dict:
    env = {k: v for k, v in os.environ.items() if k != "BEVLOC_NUM_THREADS"}
    if env_threads is not None:
        env["BEVLOC_NUM_THREADS"] = env_threads
    try:
        proc = subprocess.run(
            [sys.executable, "-c", SCRIPT, mode], env=env, capture_output=True, text=True, timeout=120
        )
    except subprocess.TimeoutExpired as e:  # a deadlocked worker
        pytest.fail(f"DataLoader with forked workers did not finish in {e.timeout} s (deadlock?)")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_forked_workers_after_parent_used_the_pool():
    """BEVLOC_NUM_THREADS=3, then set_num_threads(2) overrides it; the parent runs kernels on its
    2-thread pool, then forks two DataLoader workers which must compute the same results."""
    out = _run("set", "3")
    assert out["initial_threads"] == 3
    assert out["parent_threads"] == 2
    assert out["seeds"] == list(range(6))
    assert len(out["worker_pids"]) == 2 and out["parent_pid"] not in out["worker_pids"]
    assert out["same"], "workers computed different results than the parent"
    assert out["worker_threads"] == [2]  # an explicit set_num_threads is inherited


def test_forked_workers_default_to_one_thread():
    out = _run("default", None)
    assert out["parent_threads"] >= 1  # the core count rayon sees (cgroup-aware)
    assert out["worker_threads"] == [1]
    assert out["same"]


def test_env_var_sets_threads_in_workers_too():
    out = _run("default", "3")
    assert out["parent_threads"] == 3
    assert out["worker_threads"] == [3]
    assert out["same"]
