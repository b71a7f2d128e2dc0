"""The kernels in forked torch DataLoader workers (no deadlock) and the thread-count controls.

The scenarios run in one fresh interpreter (``subprocess`` with a timeout), so a deadlocked worker
fails the test instead of hanging the suite, and the thread settings start from scratch.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

pytest.importorskip("torch")  # the workers are torch DataLoader workers; skipped without bevloc[train]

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

    def phase():
        parent_threads = bevloc.get_num_threads()
        expected = [work(i) for i in range(6)]  # the parent's pool is up and has run jobs
        loader = DataLoader(Frames(), batch_size=None, num_workers=2, multiprocessing_context="fork")
        items = list(loader)
        return {
            "parent_threads": parent_threads,
            "worker_threads": sorted({it["threads"] for it in items}),
            "worker_pids": sorted({it["pid"] for it in items}),
            "same": all(tuple(it["result"]) == tuple(expected[it["seed"]]) for it in items),
            "seeds": sorted(it["seed"] for it in items),
        }

    out = {"parent_pid": os.getpid(), "default": phase()}
    os.environ["BEVLOC_NUM_THREADS"] = "3"  # read by the kernels at every call
    out["env"] = phase()
    bevloc.set_num_threads(2)  # overrides the variable
    out["set"] = phase()
    print(json.dumps(out))
    """
)


@pytest.fixture(scope="module")
def phases() -> dict:
    """One interpreter, three phases: defaults, BEVLOC_NUM_THREADS=3, then set_num_threads(2);
    in each, the parent runs kernels on its pool and then forks two DataLoader workers."""
    env = {k: v for k, v in os.environ.items() if k != "BEVLOC_NUM_THREADS"}
    try:
        proc = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=180)
    except subprocess.TimeoutExpired as e:  # a deadlocked worker
        pytest.fail(f"DataLoader with forked workers did not finish in {e.timeout} s (deadlock?)")
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("phase", ["default", "env", "set"])
def test_forked_workers_compute_the_parents_results(phases, phase):
    out = phases[phase]
    assert out["seeds"] == list(range(6))
    assert len(out["worker_pids"]) == 2 and phases["parent_pid"] not in out["worker_pids"]
    assert out["same"], "workers computed different results than the parent"


def test_forked_workers_default_to_one_thread(phases):
    assert phases["default"]["parent_threads"] >= 1  # the core count rayon sees (cgroup-aware)
    assert phases["default"]["worker_threads"] == [1]


def test_env_var_sets_threads_in_parent_and_workers(phases):
    assert phases["env"]["parent_threads"] == 3
    assert phases["env"]["worker_threads"] == [3]


def test_set_num_threads_overrides_env_and_is_inherited(phases):
    assert phases["set"]["parent_threads"] == 2
    assert phases["set"]["worker_threads"] == [2]
