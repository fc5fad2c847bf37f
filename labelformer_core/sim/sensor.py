"""Spinning multi-beam LiDAR models and the two presets.

``av2``: two Velodyne VLP-32C on the roof, as in Argoverse 2. The elevation of each laser number
is the VLP-32C's published non-uniform table (-25 deg .. +15 deg); its order by laser number, the
mount poses, the firing phase and the spin were measured on the real sample sweeps
(``benchmarks/realism.py --calibrate`` prints the measurement): laser ``k`` of ``up_lidar`` is
laser number ``k``, of ``down_lidar`` (mounted upside down, 180 deg apart in phase) ``32 + k``;
both spin clockwise seen from above, one turn per 100 ms.

``highway128``: one 128-beam sensor, denser near the horizon, mounted higher.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from labelformer_core.geometry.rotation import quat_to_mat
from labelformer_core.geometry.transforms import SE3

# VLP-32C vertical angles (deg) in laser-number order, as measured on the AV2 sample (median
# elevation of each laser's returns agrees with the datasheet table to 0.01 deg).
# fmt: off
VLP32C_ELEVATION_DEG = (
    7.0, -1.667, 1.667, -0.667, 15.0, -0.333, 3.333, 0.667,
    1.333, 0.0, 1.0, 2.333, 0.333, -1.0, 4.667, 10.333,
    -6.148, -15.639, -3.0, -2.0, -4.0, -8.843, -4.667, -3.333,
    -2.667, -5.333, -1.333, -7.254, -3.667, -11.31, -2.333, -25.0,
)
# fmt: on

# egovehicle_SE3_sensor of the two AV2 LiDARs (sample log 7fab2350, calibration/egovehicle_SE3_sensor.feather).
_AV2_UP_QUAT = (0.999987, 0.0, 0.0, -0.005085)
_AV2_UP_T = (1.350180, 0.0, 1.640420)
_AV2_DOWN_QUAT = (-0.000538, -0.994920, 0.100671, -0.000141)
_AV2_DOWN_T = (1.346761, 0.004567, 1.525496)


@dataclass(frozen=True)
class LidarSensor:
    """One spinning LiDAR. ``elevation_deg[k]`` fires as ``laser_number_offset + k``."""

    name: str
    ego_SE3_sensor: SE3
    elevation_deg: tuple[float, ...]
    laser_number_offset: int = 0
    disabled_lasers: tuple[int, ...] = ()
    azimuth_steps: int = 1800  # 0.2 deg at 10 Hz
    phase_rad: float = 0.0  # ego-frame azimuth fired at the start of the sweep
    sweep_period_ns: int = 100_000_000
    max_range_m: float = 200.0
    min_range_m: float = 1.0

    @property
    def num_beams(self) -> int:
        return len(self.elevation_deg)

    def rays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Unit ray directions in the ego frame (R, 3), their laser numbers (R,), firing offsets (R,) ns.

        One spin, clockwise seen from above: the ego-frame azimuth falls by 2 pi per sweep period.
        """
        enabled = np.array([k for k in range(self.num_beams) if k not in self.disabled_lasers])
        elev = np.radians(np.asarray(self.elevation_deg)[enabled])
        az_sensor = np.arange(self.azimuth_steps) * (2 * np.pi / self.azimuth_steps)
        ce = np.cos(elev)[None, :]  # (1, B)
        d_sensor = np.stack(
            [
                np.cos(az_sensor)[:, None] * ce,
                np.sin(az_sensor)[:, None] * ce,
                np.broadcast_to(np.sin(elev)[None, :], ce.shape[:0] + (self.azimuth_steps, len(elev))),
            ],
            axis=-1,
        ).reshape(-1, 3)  # (A * B, 3), azimuth-major
        d_ego = d_sensor @ self.ego_SE3_sensor.rotation.T
        az_ego = np.arctan2(d_ego[:, 1], d_ego[:, 0])
        frac = np.mod(self.phase_rad - az_ego, 2 * np.pi) / (2 * np.pi)
        offset_ns = (frac * self.sweep_period_ns).astype(np.int64)
        lasers = np.tile(enabled + self.laser_number_offset, self.azimuth_steps).astype(np.uint8)
        order = np.argsort(offset_ns, kind="stable")  # firing order, as real sweeps are stored
        return d_ego[order], lasers[order], offset_ns[order]


@dataclass(frozen=True)
class SensorNoise:
    """Measurement model shared by every sensor of a preset."""

    range_noise_m: float = 0.02  # VLP-32C datasheet: +-3 cm typical accuracy
    dropout: float = 0.02  # per-ray loss of return, independent of what is hit
    # Vehicles return less with range (dark paint, glass, grazing incidence): the probability a
    # vehicle hit returns is vehicle_return * clip(1 - (r - r0) / span, floor, 1).
    vehicle_return: float = 0.95
    vehicle_falloff_start_m: float = 30.0
    vehicle_falloff_span_m: float = 150.0
    vehicle_return_floor: float = 0.2
    # The share of rays a car's cabin glass returns; the rest cross it (clear glass passes 905 nm light;
    # the returns come off frames, pillars and tinted panes) to the interior or beyond the car.
    glass_return: float = 0.5
    # Ground returns weaken at grazing incidence far away: p = clip(1 - (r - r0) / span, floor, 1).
    ground_falloff_start_m: float = 35.0
    ground_falloff_span_m: float = 45.0
    ground_return_floor: float = 0.05
    # Static structure returns out to static_max_range_m * sqrt(reflectivity) (the echo falls as
    # reflectivity / r^2), fading over the last static_fade_m.
    static_max_range_m: float = 150.0
    static_fade_m: float = 15.0


@dataclass(frozen=True)
class IntensityModel:
    """Return intensity (0-255) per surface: log-normal about a per-surface median.

    The medians and spreads were read off the intensity statistics of real AV2 VLP-32C sweeps by
    surface and range (``benchmarks/realism.py`` prints them): ground about 5-11, vehicle paint from
    near 1 (dark) to about 60 (light) per vehicle with a few retro-reflective returns (plates,
    lamps), structure rising with its reflectivity, vegetation dim. No model is fitted to them.
    """

    ground_median: float = 7.0
    ground_sigma: float = 0.6
    paint_median: tuple[float, float] = (2.0, 60.0)  # per vehicle, log-uniform
    paint_sigma: float = 0.7
    glass_median: float = 5.0
    retro_share: float = 0.03  # vehicle returns from plates and lamps, and signs among structure
    retro_range: tuple[float, float] = (100.0, 255.0)
    structure_median: tuple[float, float] = (2.0, 30.0)  # low + span * reflectivity^1.5
    structure_sigma: float = 0.6
    vegetation_median: tuple[float, float] = (4.0, 20.0)  # low + span * reflectivity
    actor_median: float = 15.0  # pedestrians, cyclists, bollards


@dataclass(frozen=True)
class LidarRig:
    """The sensors of a vehicle and their noise model."""

    name: str
    sensors: tuple[LidarSensor, ...]
    noise: SensorNoise = field(default_factory=SensorNoise)
    intensity: IntensityModel = field(default_factory=IntensityModel)
    ego_length_m: float = 4.9  # the ego body: rays hitting it return nothing (as in real sweeps)
    ego_width_m: float = 2.0
    ego_height_m: float = 0.8  # hood/trunk line: real sweeps keep most -25 deg returns
    ego_center_x_m: float = 1.45


def av2_rig() -> LidarRig:
    up = LidarSensor(
        name="up_lidar",
        ego_SE3_sensor=SE3(quat_to_mat(np.array(_AV2_UP_QUAT)), np.array(_AV2_UP_T)),
        elevation_deg=VLP32C_ELEVATION_DEG,
        laser_number_offset=0,
        phase_rad=np.radians(144.0),
    )
    down = LidarSensor(
        name="down_lidar",
        ego_SE3_sensor=SE3(quat_to_mat(np.array(_AV2_DOWN_QUAT)), np.array(_AV2_DOWN_T)),
        elevation_deg=VLP32C_ELEVATION_DEG,
        laser_number_offset=32,
        phase_rad=np.radians(-36.0),
    )
    return LidarRig(name="av2", sensors=(up, down))


def highway128_rig() -> LidarRig:
    elev = np.concatenate(
        [
            np.linspace(-25.0, -8.0, 24, endpoint=False),
            np.linspace(-8.0, 2.0, 80, endpoint=False),
            np.linspace(2.0, 15.0, 24),
        ]
    )
    sensor = LidarSensor(
        name="top_lidar",
        ego_SE3_sensor=SE3(np.eye(3), np.array([1.4, 0.0, 2.1])),
        elevation_deg=tuple(float(e) for e in elev),
        phase_rad=np.pi,
        max_range_m=250.0,
    )
    return LidarRig(name="highway128", sensors=(sensor,), noise=SensorNoise(vehicle_falloff_start_m=60.0))


def rig_by_name(name: str) -> LidarRig:
    """``av2`` or ``highway128``."""
    if name == "av2":
        return av2_rig()
    if name == "highway128":
        return highway128_rig()
    raise ValueError(f"unknown sensor preset '{name}' (presets: av2, highway128)")
