"""Every progress bar of bevloc, made by ``progress(...)`` (tqdm's arguments).

On a terminal it is a plain tqdm bar. Off a terminal (CI, ``> log``, a pipe) tqdm would redraw the
bar in place with a carriage return on every update, which in a file is one long line per run
(a 600-frame ``bevloc localize`` wrote 200 kB of them). There it instead writes one plain,
newline-terminated status line at most every ``interval`` seconds (default 10 s,
``BEVLOC_PROGRESS_INTERVAL`` overrides it) plus the final one, no bar graphics.
"""

from __future__ import annotations

import os
import sys
from typing import Any, Iterable

from tqdm import tqdm

__all__ = ["progress", "is_terminal", "DEFAULT_INTERVAL"]

DEFAULT_INTERVAL = 10.0  #: seconds between two status lines off a terminal

_PLAIN_FORMAT = "{desc}: {n_fmt}{total_part} {unit} [{elapsed}{remaining_part}, {rate_fmt}{postfix}]"


def is_terminal(file: Any) -> bool:
    """True when ``file`` is an interactive terminal."""
    try:
        return bool(file.isatty())
    except (AttributeError, ValueError, OSError):  # no isatty, or a closed file
        return False


class _LineFile:
    """A file for tqdm off a terminal: each status tqdm draws (``\\r`` + text + padding) becomes one
    plain line; the blanking writes and repeats of the last line are dropped."""

    def __init__(self, fp: Any) -> None:
        self.fp = fp
        self._last = ""

    def write(self, s: str) -> int:
        for part in s.replace("\n", "\r").split("\r"):
            text = part.strip()
            if text and text != self._last:
                self.fp.write(text + "\n")
                self._last = text
        return len(s)

    def flush(self) -> None:
        flush = getattr(self.fp, "flush", None)
        if flush is not None:
            flush()

    def __getattr__(self, name: str) -> Any:  # encoding, closed, ... as the wrapped file
        return getattr(self.fp, name)


class _PlainTqdm(tqdm):
    """tqdm whose ``set_postfix``/``set_description`` never force a redraw (tqdm's default does,
    on every call: that, not ``update``, wrote a line per frame); the next timed refresh or
    ``close`` shows them."""

    def set_postfix(self, ordered_dict: Any = None, refresh: bool = True, **kwargs: Any) -> None:
        super().set_postfix(ordered_dict, refresh=False, **kwargs)

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        super().set_postfix_str(s, refresh=False)

    def set_description(self, desc: str | None = None, refresh: bool = True) -> None:
        super().set_description(desc, refresh=False)

    def set_description_str(self, desc: str | None = None, refresh: bool = True) -> None:
        super().set_description_str(desc, refresh=False)


def _interval() -> float:
    try:
        v = float(os.environ.get("BEVLOC_PROGRESS_INTERVAL", DEFAULT_INTERVAL))
    except ValueError:
        return DEFAULT_INTERVAL
    return v if v >= 0 else DEFAULT_INTERVAL


def progress(iterable: Iterable | None = None, *, file: Any = None, disable: bool = False,
             interval: float | None = None, **kwargs: Any) -> tqdm:
    """A ``tqdm`` over ``iterable`` (or a manual one: ``total=``, ``.update(n)``) writing to
    ``file`` (default stderr): a bar on a terminal, a plain line every ``interval`` s otherwise."""
    fp = sys.stderr if file is None else file
    if disable or is_terminal(fp):
        return tqdm(iterable, file=fp, disable=disable, **kwargs)
    every = _interval() if interval is None else float(interval)
    total = kwargs.get("total")
    if total is None and iterable is not None and hasattr(iterable, "__len__"):
        total = len(iterable)  # type: ignore[arg-type]
    fmt = _PLAIN_FORMAT.replace("{total_part}", "/{total_fmt}" if total else "")
    fmt = fmt.replace("{remaining_part}", "<{remaining}" if total else "")
    kwargs.setdefault("bar_format", fmt)
    kwargs.setdefault("desc", "progress")
    kwargs.setdefault("unit", "it")
    return _PlainTqdm(iterable, file=_LineFile(fp), mininterval=every, maxinterval=max(every, 10.0), miniters=1,
                dynamic_ncols=False, ascii=True, **kwargs)
