"""Where the synthetic world's real geodata comes from: NAIP land cover and crown statistics.

``resolve_landcover(spec)`` decides once per run, in this order:

1. ``spec`` (``bevloc synth --landcover DIR|procedural``, ``WorldConfig.landcover``);
2. ``$BEVLOC_LANDCOVER`` (same values);
3. the project's shared data: ``$BEVLOC_SHARED_DATA``, else ``../shared/data`` looked up from the
   source checkout (a development setup; a pip-installed wheel has none);
4. procedural land cover and built-in crown statistics.

``DIR`` is a folder of NAIP GeoTIFF tiles named like USDA's ``m_<quad>_<YYYYMMDD>.tif`` (4 bands,
R G B NIR, e.g. ``../shared/data/naip``), or a folder holding such a ``naip/`` folder (e.g.
``../shared/data``). Crown statistics come from ``elevation/hag.tif`` next to the ``naip/``
folder when it is there. A world needs two NAIP years (ground day and map day, ``naip_year``);
a year missing from ``DIR`` takes the nearest year present. ``bevloc synth`` prints the choice and
records it in ``splits.json`` (``landcover``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import ConfigError

__all__ = ["ENV", "LandCover", "resolve_landcover", "naip_tiles", "shared_data_dir"]

ENV = "BEVLOC_LANDCOVER"  #: environment variable read when no ``--landcover`` is given
PROCEDURAL = "procedural"


def naip_tiles(d: Path) -> list[Path]:
    """NAIP tiles (``m_*.tif``) in folder ``d``, sorted."""
    return sorted(d.glob("m_*.tif")) if d.is_dir() else []


@dataclass(frozen=True)
class LandCover:
    """The resolved source of the land cover and the crown statistics."""

    naip_dir: Path | None  #: folder of NAIP tiles; None = procedural land cover
    hag: Path | None  #: height-above-ground raster for crown statistics; None = built-in defaults
    origin: str  #: how it was chosen, e.g. "--landcover", "$BEVLOC_LANDCOVER", "shared data next to the checkout"

    @property
    def kind(self) -> str:
        return "naip" if self.naip_dir is not None else PROCEDURAL

    def describe(self) -> str:
        """One line for the user."""
        if self.naip_dir is None:
            cover = "procedural"
            if self.origin.startswith("no "):
                cover += f" ({self.origin}: pass --landcover DIR or set ${ENV} for real NAIP land cover)"
            else:
                cover += f" (from {self.origin})"
        else:
            cover = f"NAIP tiles in {self.naip_dir} ({len(naip_tiles(self.naip_dir))} files, from {self.origin})"
        crowns = f"{self.hag}" if self.hag is not None else "built-in defaults"
        return f"land cover: {cover}; crown statistics: {crowns}"

    def record(self) -> dict:
        """The ``splits.json`` entry."""
        return {"kind": self.kind, "naip_dir": str(self.naip_dir) if self.naip_dir else None,
                "crown_statistics": str(self.hag) if self.hag else "default", "origin": self.origin}


def _from_dir(spec: str, origin: str) -> LandCover:
    d = Path(spec).expanduser()
    if not d.is_dir():
        raise ConfigError(f"{origin} {spec}: no such folder (expected a folder of NAIP tiles m_*.tif, a folder "
                          f"holding naip/, or '{PROCEDURAL}')")
    if naip_tiles(d / "naip"):
        naip, root = d / "naip", d
    elif naip_tiles(d):
        naip, root = d, d.parent
    else:
        raise ConfigError(f"{origin} {spec}: no NAIP tiles (m_*.tif) in it or in its naip/ folder")
    hag = root / "elevation" / "hag.tif"
    return LandCover(naip.resolve(), hag.resolve() if hag.is_file() else None, origin)


def shared_data_dir() -> Path:
    """``$BEVLOC_SHARED_DATA``, else ``<repo>/../shared/data`` (the project's real geodata),
    looked up from the repository's parent upwards so git worktrees nested one level deeper
    find it too."""
    env = os.environ.get("BEVLOC_SHARED_DATA")
    if env:
        return Path(env)
    repo = Path(__file__).resolve().parents[3]
    for up in (repo.parent, *repo.parent.parents[:2]):
        if (up / "shared" / "data").is_dir():
            return up / "shared" / "data"
    return repo.parent / "shared" / "data"


def _shared_data_dir() -> tuple[Path, str]:
    if os.environ.get("BEVLOC_SHARED_DATA"):
        return shared_data_dir(), "$BEVLOC_SHARED_DATA"
    return shared_data_dir(), "the project's shared data next to the checkout"


def resolve_landcover(spec: str | None = None) -> LandCover:
    """See the module docstring. ``spec``: a folder, ``"procedural"``, or None (automatic)."""
    if spec:
        return LandCover(None, None, "--landcover") if spec == PROCEDURAL else _from_dir(spec, "--landcover")
    env = os.environ.get(ENV, "").strip()
    if env:
        return LandCover(None, None, f"${ENV}") if env == PROCEDURAL else _from_dir(env, f"${ENV}")
    shared, origin = _shared_data_dir()
    naip = shared / "naip"
    if naip_tiles(naip):
        hag = shared / "elevation" / "hag.tif"
        return LandCover(naip.resolve(), hag.resolve() if hag.is_file() else None, f"{origin}, {shared}")
    return LandCover(None, None, f"no NAIP data found (looked for {naip})")
