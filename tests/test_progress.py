"""Progress bars: a bar on a terminal; off a terminal (CI, ``> log``) a plain line every few
seconds, never one per update (a 600-frame localize once wrote 200 kB of carriage returns)."""

from __future__ import annotations

import io
import re
import time
from pathlib import Path

import pytest

from bevloc import _core
from bevloc._progress import progress

ROOT = Path(__file__).resolve().parents[1]


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_off_a_terminal_hundreds_of_updates_write_two_lines():
    f = io.StringIO()
    bar = progress(total=600, file=f, desc="localize (learned)", unit="frame")
    for i in range(600):
        bar.update(1)
        bar.set_postfix(fps="12.0", reg=i)  # tqdm's own set_postfix redraws on every call
    bar.close()
    out = f.getvalue()
    assert "\r" not in out and out.endswith("\n")
    lines = out.splitlines()
    assert len(lines) == 2, lines  # the start and the final status (the interval never elapsed)
    assert lines[-1].startswith("localize (learned): 600/600 frame") and "reg=599" in lines[-1]


def test_off_a_terminal_one_line_per_interval():
    f = io.StringIO()
    bar = progress(file=f, desc="synth", unit="frame", interval=0.1)
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 0.55:
        bar.update(1)
        time.sleep(0.002)
    bar.close()
    lines = f.getvalue().splitlines()
    assert bar.n > 100
    assert 3 <= len(lines) <= 9, lines  # ~ one per 0.1 s, plus the first and the last
    assert all(re.match(r"synth: \d+ frame \[", line) for line in lines)


def test_iterable_and_disable():
    f = io.StringIO()
    assert list(progress(range(5), file=f, desc="eval", unit="traj")) == [0, 1, 2, 3, 4]
    assert f.getvalue().splitlines()[-1].startswith("eval: 5/5 traj")
    g = io.StringIO()
    bar = progress(total=3, file=g, disable=True)
    bar.update(3)
    bar.close()
    assert g.getvalue() == ""


def test_on_a_terminal_it_is_a_tqdm_bar():
    f = _Tty()
    bar = progress(total=10, file=f, desc="x", unit="frame", mininterval=0)
    for _ in range(10):
        bar.update(1)
    bar.close()
    assert "\r" in f.getvalue() and "|" in f.getvalue()  # redrawn in place, with a bar


def test_every_bar_of_the_package_goes_through_the_helper():
    offenders = []
    for path in [*(ROOT / "python" / "bevloc").rglob("*.py"), *(ROOT / "scripts").glob("*.py")]:
        if path.name == "_progress.py":
            continue
        text = path.read_text()
        if re.search(r"^\s*(from tqdm|import tqdm)", text, re.M):
            offenders.append(str(path.relative_to(ROOT)))
    assert not offenders, f"use bevloc._progress.progress instead of tqdm in {offenders}"


@pytest.mark.skipif(not hasattr(_core, "Scene"), reason="the synthetic-world renderer is not built")
def test_localize_off_a_terminal_writes_no_carriage_returns(tiny_world, tmp_path, capsys):
    from bevloc.cli import main

    world = tiny_world(25)
    bag = sorted(world.glob("*.bag"))[0]
    assert main(["localize", "--classical", str(bag), "--map", str(world / "map.tif"), "--out", str(tmp_path), "--volumes", "0"]) == 0
    err = capsys.readouterr().err  # pytest's capture is not a terminal
    assert "\r" not in err
    status = [line for line in err.splitlines() if line.startswith("localize (classical)")]
    assert 1 <= len(status) <= 3 and "25 frame" in status[-1], err
