"""Output paths named on the command line (``--out``, ``OUT_DIR``): checked before any work starts,
so a path that cannot be used is a one-line ``ConfigError`` (exit status 2), not a traceback."""

from __future__ import annotations

from pathlib import Path

from .errors import ConfigError

__all__ = ["output_dir", "output_file"]


def _blocking_file(p: Path) -> Path | None:
    """The first existing non-folder among ``p``'s parents (which would make ``mkdir`` fail)."""
    for parent in reversed(p.parents):
        if parent.exists() and not parent.is_dir():
            return parent
    return None


def output_dir(path: str | Path, what: str = "--out") -> Path:
    """Create the output folder ``path`` (parents included) and return it. A path that exists as a
    file, lies under a file or cannot be created raises ``ConfigError`` naming ``what``."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ConfigError(f"{what} {p}: exists and is a file, not a folder; name a folder (new or existing)")
    blocker = _blocking_file(p)
    if blocker is not None:
        raise ConfigError(f"{what} {p}: {blocker} is a file, so no folder can be made under it")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise ConfigError(f"{what} {p}: cannot create the folder: {err.strerror or err}") from None
    return p


def output_file(path: str | Path, what: str = "--out") -> Path:
    """Check that the output file ``path`` can be written: not a folder, not under a file (a
    missing folder is fine: the writer creates it). Raises ``ConfigError`` naming ``what``."""
    p = Path(path)
    if p.is_dir():
        raise ConfigError(f"{what} {p}: is a folder; name the file to write")
    blocker = p.parent if p.parent.exists() and not p.parent.is_dir() else _blocking_file(p.parent)
    if blocker is not None:
        raise ConfigError(f"{what} {p}: {blocker} is a file, so {p.name} cannot be written under it")
    return p
