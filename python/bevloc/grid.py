"""The voxel grid around the robot (the paper's feature volume), shared by lifting and warping.

Frames (see ``rust/src/lib.rs`` for the project-wide conventions):

* The **grid frame** is the robot body frame ``base`` (FLU: x forward, y left, z up, origin at the
  robot's base on the ground). Voxel ``(i, j, k)`` covers
  ``[x0 + i*vx, x0 + (i+1)*vx) x [y0 + j*vy, ...) x [z0 + k*vz, ...)`` with ``origin = (x0, y0, z0)``.
* Flat voxel index: ``(i * ny + j) * nz + k`` (z fastest, so a pillar is contiguous).
* A BEV is ``(C, nx, ny)``: first spatial axis along +x (forward), second along +y (left).

Default: the paper's text — voxels of 0.3 x 0.3 x 3.0 m over 32 x 32 x 16 m with the robot at the
centre. 32 m is not a whole number of 0.3 m voxels, so the extent is rounded to the nearest whole
voxel count: 107 x 107 x 5 voxels = 32.1 x 32.1 x 15.0 m. ``GridSpec.paper_code()`` is the grid of
the paper's public code: 32 x 32 voxels of 0.3 m (9.6 m), which matches a 32-pixel map cell at
0.3 m/px.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .errors import ConfigError

__all__ = ["GridSpec"]


def _positive3(name: str, v: tuple[float, ...]) -> tuple[float, float, float]:
    if len(v) != 3:
        raise ConfigError(f"GridSpec.{name}: expected 3 values, got {len(v)}")
    out = tuple(float(x) for x in v)
    if not all(x > 0 and x == x and x != float("inf") for x in out):
        raise ConfigError(f"GridSpec.{name}: every value must be finite and > 0, got {out}")
    return out  # type: ignore[return-value]


@dataclass(frozen=True)
class GridSpec:
    """A regular voxel grid in the robot-centred grid frame (FLU, metres)."""

    #: voxel edge lengths (vx, vy, vz) in metres — the paper's [0.3, 0.3, 3.0].
    voxel_size: tuple[float, float, float] = (0.3, 0.3, 3.0)
    #: number of voxels (nx, ny, nz): 32 m / 0.3 m rounded, 16 m / 3 m rounded.
    shape: tuple[int, int, int] = (107, 107, 5)
    #: grid-frame coordinates (m) of the min corner of voxel (0, 0, 0); None = robot at the centre.
    origin: tuple[float, float, float] | None = field(default=None)

    def __post_init__(self) -> None:
        object.__setattr__(self, "voxel_size", _positive3("voxel_size", tuple(self.voxel_size)))
        shape = tuple(int(s) for s in self.shape)
        if len(shape) != 3 or min(shape) < 1:
            raise ConfigError(f"GridSpec.shape: expected 3 positive voxel counts, got {self.shape}")
        object.__setattr__(self, "shape", shape)
        if self.origin is None:
            origin = tuple(-0.5 * n * v for n, v in zip(shape, self.voxel_size))
        else:
            origin = tuple(float(o) for o in self.origin)
            if len(origin) != 3 or not all(abs(o) < float("inf") for o in origin):
                raise ConfigError(f"GridSpec.origin: expected 3 finite values, got {self.origin}")
        object.__setattr__(self, "origin", origin)

    @classmethod
    def from_extent(
        cls,
        extent: tuple[float, float, float] = (32.0, 32.0, 16.0),
        voxel_size: tuple[float, float, float] = (0.3, 0.3, 3.0),
        robot_at: tuple[float, float, float] = (0.5, 0.5, 0.5),
    ) -> GridSpec:
        """A grid covering ``extent`` metres (rounded to whole voxels) with the robot at the given
        fraction of each axis (0.5 = centre)."""
        vs = _positive3("voxel_size", tuple(voxel_size))
        ext = _positive3("extent", tuple(extent))
        shape = tuple(max(1, round(e / v)) for e, v in zip(ext, vs))
        origin = tuple(-f * n * v for f, n, v in zip(robot_at, shape, vs))
        return cls(voxel_size=vs, shape=shape, origin=origin)  # type: ignore[arg-type]

    @classmethod
    def paper_code(cls) -> GridSpec:
        """The grid of the paper's public code: 32 x 32 x 5 voxels of 0.3 x 0.3 x 3 m."""
        return cls(voxel_size=(0.3, 0.3, 3.0), shape=(32, 32, 5))

    @property
    def extent(self) -> tuple[float, float, float]:
        """Edge lengths of the whole grid in metres."""
        return tuple(n * v for n, v in zip(self.shape, self.voxel_size))  # type: ignore[return-value]

    @property
    def num_voxels(self) -> int:
        nx, ny, nz = self.shape
        return nx * ny * nz

    @property
    def bev_shape(self) -> tuple[int, int]:
        """(nx, ny): the spatial shape of a BEV on this grid."""
        return self.shape[0], self.shape[1]

    def core_args(self) -> tuple[tuple[float, float, float], tuple[int, int, int], tuple[float, float, float]]:
        """(voxel_size, shape, origin) as the native kernels take them."""
        return self.voxel_size, self.shape, self.origin  # type: ignore[return-value]
