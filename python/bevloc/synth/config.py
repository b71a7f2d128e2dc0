"""Configuration of the synthetic off-road world (``bevloc synth``): one frozen dataclass per
concern and the two named presets ``small`` and ``standard``.

World frame of the generator: local ENU metres with the origin at the world's south-west corner
(x east, y north, z up). ``crs_origin`` is the CRS easting/northing of that corner, so a world
point ``(x, y)`` is ``(crs_origin[0] + x, crs_origin[1] + y)`` in ``crs``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from ..errors import ConfigError

__all__ = [
    "WorldConfig",
    "DomainGapConfig",
    "DriveConfig",
    "CameraConfig",
    "OdometryConfig",
    "GpsConfig",
    "SplitConfig",
    "SynthConfig",
    "RealConfig",
    "PRESETS",
    "preset",
]


@dataclass(frozen=True)
class WorldConfig:
    """Layout and appearance of one world."""

    size: float = 1000.0  #: edge length of the square world, m
    height_res: float = 2.0  #: terrain height raster resolution, m/px (the real DTM's 2 m)
    albedo_res: float = 0.3  #: ground albedo raster resolution, m/px (the map's 0.3 m; the renderer adds finer detail)
    shadow_res: float = 0.5  #: cast-shadow raster resolution, m/px
    relief: float = 9.0  #: peak-to-peak amplitude of the gentle terrain, m
    naip_year: int = 2016  #: NAIP year whose colours/land cover drive the ground-day albedo
    #: where the NAIP land cover comes from: a folder of tiles (or one holding ``naip/``),
    #: ``"procedural"``, or None: ``$BEVLOC_LANDCOVER``, else the project's shared data, else
    #: procedural (``bevloc.synth.landcover``)
    landcover: str | None = None
    forest_fraction: float = 0.55  #: fraction of the land covered by forest patches
    tree_density_scale: float = 10.0  #: forest stem density / crown-top density of the real canopy (a residential one, ~10/ha)
    bush_density: float = 120.0  #: bushes per hectare of forest edge / open land
    rock_density: float = 15.0  #: rocks per hectare
    buildings: int = 5  #: number of buildings (sheds, cabins) per km^2
    trail_nodes_per_km2: float = 45.0  #: junction density of the trail network
    trail_width: float = 2.6  #: trail width, m (a single-track ATV trail)
    road_width: float = 5.0  #: dirt/gravel road width, m
    crs: str = "EPSG:32617"  #: WGS 84 / UTM 17N, near Pittsburgh like TartanDrive
    crs_origin: tuple[float, float] = (585000.0, 4476000.0)  #: UTM of the world's SW corner, m
    sun_azimuth_deg: float = 140.0  #: ground day: sun azimuth, clockwise from north, deg
    sun_elevation_deg: float = 48.0  #: ground day: sun elevation, deg


@dataclass(frozen=True)
class DomainGapConfig:
    """How the aerial map's "day" differs from the ground views' day (the paper's point)."""

    strength: float = 1.0  #: 0 = the map is the same day as the ground, 1 = the full gap
    naip_year: int = 2019  #: NAIP year whose colours drive the map-day albedo
    season_shift: float = 0.35  #: late-summer -> early-autumn hue/saturation shift, 0..1
    sun_azimuth_deg: float = 215.0  #: map day: sun azimuth, clockwise from north, deg
    sun_elevation_deg: float = 38.0  #: map day: sun elevation, deg
    tree_removal: float = 0.06  #: fraction of trees present on the ground day but gone on the map
    crown_growth: float = 0.08  #: relative crown-size change (std) between the two days
    map_resolution: float = 0.3  #: aerial map resolution, m/px (TartanDrive's was 0.299)


@dataclass(frozen=True)
class DriveConfig:
    """How the robot drives along the trails."""

    speed_min: float = 1.0  #: m/s
    speed_max: float = 5.0  #: m/s
    lateral_accel: float = 1.2  #: max |v^2 * curvature|, m/s^2 (limits speed in turns)
    accel: float = 0.6  #: max |dv/dt|, m/s^2
    sim_rate: float = 50.0  #: integration / odometry / GPS rate, Hz
    camera_rate: float = 10.0  #: image rate, Hz (TartanDrive 2.0: 10 Hz)
    lane_offset_std: float = 0.25  #: lateral wander of the robot on the trail, m


@dataclass(frozen=True)
class CameraConfig:
    """Forward RGB-D camera: TartanDrive's MultiSense S21 left camera, scaled to width x height."""

    width: int = 512  #: image width, px
    height: int = 384  #: image height, px
    mount_xyz: tuple[float, float, float] = (0.6, 0.0, 1.55)  #: camera in base_link, m
    pitch_deg: float = 6.0  #: downward tilt of the optical axis, deg
    max_range: float = 80.0  #: render range, m
    depth_min: float = 2.5  #: valid depth range, m
    depth_max: float = 40.0  #: m
    disparity_noise_px: float = 0.12  #: stereo matching noise in full-resolution pixels
    dropout_fraction: float = 0.03  #: fraction of pixels lost in blob-shaped dropouts
    jpeg_quality: int = 90  #: CompressedImage JPEG quality


@dataclass(frozen=True)
class OdometryConfig:
    """Drifting odometry (wheel/visual), SE(2)."""

    scale_std: float = 0.02  #: std of the constant distance scale error (1 + s)
    yaw_rate_bias_std_deg: float = 0.4  #: std of the constant yaw-rate bias, deg/s
    yaw_rate_bias_walk_deg: float = 0.05  #: bias random walk, deg/s/sqrt(s)
    yaw_noise_deg: float = 0.05  #: white heading-increment noise per step, deg
    distance_noise: float = 0.002  #: white distance-increment noise per step, m
    #: the odometry frame is ENU-aligned (an INS with a compass, like TartanDrive's
    #: /odometry/filtered_odom): it starts at the true heading (plus ``heading_error_deg`` noise)
    #: instead of yaw 0; bevloc's fusion reads the initial heading from it by default
    enu_aligned: bool = True
    heading_error_deg: float = 2.0  #: std of the initial compass heading error, deg


@dataclass(frozen=True)
class GpsConfig:
    """NavSatFix stream."""

    rate: float = 50.0  #: Hz (TartanDrive 2.0: GPS at 50 Hz)
    sigma_white: float = 0.6  #: white horizontal noise, m
    sigma_walk: float = 1.2  #: std of the slow (Gauss-Markov) horizontal error, m
    tau: float = 60.0  #: correlation time of the slow error, s
    sigma_alt: float = 2.0  #: vertical noise, m
    altitude_offset: float = 260.0  #: ellipsoidal height of world z = 0, m
    outages_per_minute: float = 0.5  #: mean number of outages per minute of driving
    outage_duration: tuple[float, float] = (4.0, 20.0)  #: uniform outage length range, s
    imu: bool = False  #: also write sensor_msgs/Imu at 100 Hz


@dataclass(frozen=True)
class SplitConfig:
    """Trajectories per split and frames per trajectory."""

    train: int = 15  #: training trajectories (the paper's 15)
    val: int = 2  #: validation trajectories (2)
    test: int = 3  #: test trajectories (3)
    heldout_test: int = 3  #: test trajectories in the held-out world (0 = no held-out world)
    frames: int = 200  #: images per train/val trajectory (10 Hz -> 20 s; sized for a short CPU training run)
    #: images per test trajectory (both worlds; 0 = ``frames``): longer, so that odometry drift
    #: has time to grow and the GPS-denied trajectory error means something (60 s)
    test_frames: int = 600
    overlap_radius: float = 5.0  #: a test pose "overlaps" when a train pose is this close, m
    max_overlap: float = 0.05  #: required test-vs-train overlap fraction (paper: < 5 %)

    def frames_of(self, split: str) -> int:
        """Images per trajectory of ``split`` ("train", "val" or "test")."""
        return self.test_frames if split == "test" and self.test_frames > 0 else self.frames


@dataclass(frozen=True)
class SynthConfig:
    """Everything ``bevloc synth`` needs. Deterministic given ``seed``."""

    seed: int = 0  #: master seed; the held-out world uses seed + 1000
    world: WorldConfig = field(default_factory=WorldConfig)
    gap: DomainGapConfig = field(default_factory=DomainGapConfig)
    drive: DriveConfig = field(default_factory=DriveConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    odometry: OdometryConfig = field(default_factory=OdometryConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    splits: SplitConfig = field(default_factory=SplitConfig)
    ros2: bool = False  #: write ROS2 mcap folders instead of ROS1 .bag files

    def __post_init__(self) -> None:
        w, c, d = self.world, self.camera, self.drive
        checks = [
            ("world.size", w.size >= 100.0, f">= 100 m, got {w.size}"),
            ("world.albedo_res", 0 < w.albedo_res <= 2.0, f"in (0, 2] m, got {w.albedo_res}"),
            ("world.height_res", 0 < w.height_res <= 10.0, f"in (0, 10] m, got {w.height_res}"),
            ("gap.strength", 0.0 <= self.gap.strength <= 1.0, f"in [0, 1], got {self.gap.strength}"),
            ("gap.map_resolution", self.gap.map_resolution > 0, f"> 0, got {self.gap.map_resolution}"),
            ("camera.width/height", c.width >= 16 and c.height >= 16, f">= 16 px, got {c.width}x{c.height}"),
            ("camera.depth_min/max", 0 < c.depth_min < c.depth_max, f"0 < min < max, got {c.depth_min}, {c.depth_max}"),
            ("drive.speed_min/max", 0 < d.speed_min <= d.speed_max, f"0 < min <= max, got {d.speed_min}, {d.speed_max}"),
            ("drive.camera_rate", 0 < d.camera_rate <= d.sim_rate, f"0 < camera_rate <= sim_rate, got {d.camera_rate}"),
            ("splits.frames", self.splits.frames >= 2, f">= 2, got {self.splits.frames}"),
            ("splits.test_frames", self.splits.test_frames == 0 or self.splits.test_frames >= 2,
             f"0 or >= 2, got {self.splits.test_frames}"),
        ]
        for name, ok, msg in checks:
            if not ok:
                raise ConfigError(f"SynthConfig.{name}: expected {msg}")
        ratio = d.sim_rate / d.camera_rate
        if abs(ratio - round(ratio)) > 1e-9:
            raise ConfigError(f"SynthConfig.drive: sim_rate / camera_rate must be whole, got {ratio}")

    def heldout(self) -> SynthConfig:
        """The held-out world: another seed and other texture statistics (other NAIP years,
        other sun, denser and more open-land vegetation), georeferenced 5 km further east."""
        e0, n0 = self.world.crs_origin
        world = replace(self.world, naip_year=2012, crs_origin=(e0 + 5000.0, n0), sun_azimuth_deg=120.0, sun_elevation_deg=55.0,
                        forest_fraction=min(0.9, self.world.forest_fraction + 0.1),
                        tree_density_scale=self.world.tree_density_scale * 0.8, bush_density=160.0)
        gap = replace(self.gap, naip_year=2015, sun_azimuth_deg=235.0)
        return replace(self, seed=self.seed + 1000, world=world, gap=gap)


@dataclass(frozen=True)
class RealConfig:
    """Worlds built from real orthophotos (``bevloc synth --orthophotos`` / ``--preset real``);
    see ``bevloc.synth.realworld`` for what each setting does."""

    work_res: float = 0.1  #: finest ground-albedo resolution, m/px (finer photos are resampled to it)
    map_resolution: float = 0.3  #: resolution of every written map.tif, m/px (one for all places)
    class_res: float = 0.3  #: vegetation classifier / crown packing resolution (coarsest of this and the photo's)
    pad_m: float = 60.0  #: mirrored margin around the image (what the camera sees beyond it), m
    edge_margin_m: float = 10.0  #: the robot stays this far inside valid imagery (training chips reach 9 m)
    trunk_clearance_m: float = 1.0  #: free distance kept around a trunk (robot half-width + margin), m
    low_crown_m: float = 2.2  #: a crown whose base is lower than this blocks the robot entirely, m
    height_res: float = 2.0  #: terrain raster, m/px
    relief: float = 1.0  #: gentle terrain relief, m peak to peak (the photos carry no elevation)
    shadow_res: float = 0.5  #: cast-shadow raster, m/px
    sun_azimuth_deg: float = 160.0  #: the photos carry their own shadows: a high sun adds shade under crowns
    sun_elevation_deg: float = 65.0
    ambient: float = 0.35
    ground_detail: float = 0.3  #: renderer's procedural ground grain (1 = the procedural world's); the photo has its own texture
    ndvi_threshold: float = 0.12  #: vegetation where NDVI exceeds this (4-band photos)
    water_nir: float = 0.12  #: water: NIR below this (0..1) and NDVI < 0
    exg_threshold: float = 0.06  #: vegetation where the excess-green index exceeds this (RGB photos)
    texture_window_m: float = 3.0  #: window of the luminance standard deviation, m
    texture_threshold: float = 0.03  #: vegetation this textured is a crown (lawns/fields are smooth)
    dark_fraction: float = 0.75  #: ...or darker than this fraction of the place's median vegetation
    min_water_area_m2: float = 200.0  #: RGB photos: smaller bluish smooth patches are not water
    tree_open_m: float = 0.9  #: morphological opening radius of the tree mask, m
    min_crown_area_m2: float = 6.0  #: smaller tree blobs are dropped
    min_crown_radius_m: float = 1.2
    max_crown_radius_m: float = 7.0
    crown_candidate_step_m: float = 1.0  #: crown-centre candidates on a jittered grid of this step
    crown_overlap: float = 0.75  #: a crown blocks candidates within this fraction of its radius
    height_neighbours: int = 12  #: height drawn among the real crowns of the nearest radii
    under_crown_mix: float = 0.45  #: ground under a crown mixed this far towards forest floor
    nav_res: float = 0.5  #: drivable-cell grid, m
    max_nav_cells: int = 700  #: coarser grid for big places
    gap_strength: tuple[float, float] = (0.35, 1.0)  #: single-date places: uniform appearance-change strength
    gap_season: float = 0.45  #: season shift at strength 1
    gap_white_balance: float = 0.08  #: per-channel gain std at strength 1
    gap_blur_m: float = 0.45  #: blur sigma at strength 1, m (resolution loss)
    gap_tree_removal: float = 0.15  #: fraction of crowns painted out of the map at strength 1
    gap_tree_added: float = 0.08  #: crowns copied onto other ground of the map at strength 1
    frames_train: int = 30  #: images per train/val trajectory (3 s: many places rather than long clips, for a short generation)
    frames_dev: int = 150  #: images per development trajectory (15 s: long enough for odometry drift to matter)
    frames_min: int = 30  #: a place too cramped for the full drive gets a shorter one, down to this (else it fails)
    area_per_trajectory_m2: float = 15000.0  #: one trajectory per this much drivable ground (1..max)
    max_trajectories: int = 3  #: per train/val place
    max_dev_trajectories: int = 2  #: per development place
    val_fraction: float = 0.1  #: of the places of each group (city / ortho)
    dev_fraction: float = 0.15
    route_smoothing_m: float = 2.5  #: Gaussian smoothing of a planned route (corner cutting), m
    route_clearance_m: float = 1.0  #: routes are planned this far inside the drivable cells (smoothing cuts corners)

    def __post_init__(self) -> None:
        checks = [
            ("work_res", self.work_res > 0), ("map_resolution", self.map_resolution > 0),
            ("pad_m", self.pad_m >= 0), ("edge_margin_m", self.edge_margin_m >= 0),
            ("frames_train", self.frames_train >= 2), ("frames_dev", self.frames_dev >= 2),
            ("max_trajectories", self.max_trajectories >= 1),
            ("val_fraction/dev_fraction", 0 <= self.val_fraction and 0 <= self.dev_fraction and self.val_fraction + self.dev_fraction < 1),
            ("gap_strength", 0 <= self.gap_strength[0] <= self.gap_strength[1] <= 1),
        ]
        for name, ok in checks:
            if not ok:
                raise ConfigError(f"RealConfig.{name}: invalid value")


def _small() -> SynthConfig:
    """One short trajectory per split (train, val, test: every command accepts the world) in a
    200 m world; the dense trail network gives each split's zone (``splits``) trails to drive."""
    return SynthConfig(
        world=WorldConfig(size=200.0, trail_nodes_per_km2=600.0, buildings=25),
        splits=SplitConfig(train=1, val=1, test=1, heldout_test=0, frames=30, test_frames=0),
    )


#: named presets (``--preset``)
PRESETS = {"small": _small, "standard": SynthConfig}


def preset(name: str, **overrides: object) -> SynthConfig:
    """The named preset with top-level overrides (``seed``, ``ros2``, ...)."""
    if name not in PRESETS:
        raise ConfigError(f"unknown synth preset {name!r}; choose one of {sorted(PRESETS)}")
    cfg = PRESETS[name]()
    return replace(cfg, **overrides) if overrides else cfg
