"""What a simulated snippet is made of: ego poses, actor trajectories, a static world."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labelformer_core.io.av2 import EgoPoses
from labelformer_core.io.av2_map import LogMap

EGO_GROUND_Z_M = (
    -0.37
)  # ground height in the AV2 ego frame (median vehicle-cuboid bottom / ground mode, sample)


@dataclass(frozen=True)
class Actors:
    """K actor tracks over T frames in the city frame; ``present[t, k]`` says whether k exists at t."""

    track_uuid: np.ndarray  # (K,) str
    category: np.ndarray  # (K,) str
    city_boxes: np.ndarray  # (T, K, 7)
    present: np.ndarray  # (T, K) bool

    def __post_init__(self) -> None:
        t, k = self.present.shape
        if self.city_boxes.shape != (t, k, 7) or len(self.track_uuid) != k or len(self.category) != k:
            raise ValueError(
                f"Actors: inconsistent shapes boxes {self.city_boxes.shape}, present {self.present.shape}, "
                f"{len(self.track_uuid)} uuids, {len(self.category)} categories"
            )
        if not np.isfinite(self.city_boxes[self.present]).all():
            raise ValueError("Actors: non-finite box of a present actor")


@dataclass(frozen=True)
class StaticWorld:
    """Upright boxes fixed in the city frame (walls, kerbs, vegetation, poles) and the ground.

    ``city_boxes`` rows are ``(x, y, z_rel, l, w, h, yaw)`` where ``z_rel`` is the height of the
    box bottom above the local ground; ``kind``, ``hit_prob`` and ``reflectivity`` are raycast
    primitive fields.
    The ground is ``z = city_ground[0] + city_ground[1] * x + city_ground[2] * y`` (city frame),
    used by procedural scenes; a replayed log with a map takes the ground per sweep from the map's
    ground-height raster (``ground_map``), one without fits it to the cuboids.
    """

    city_boxes: np.ndarray  # (W, 7)
    kind: np.ndarray  # (W,) int
    hit_prob: np.ndarray  # (W,) float
    reflectivity: np.ndarray  # (W,) in (0, 1]: how far the surface still returns (sensor.SensorNoise)
    city_ground: np.ndarray | None = None  # (3,)
    ground_map: LogMap | None = None


@dataclass(frozen=True)
class Scenario:
    log_id: str
    timestamps_ns: np.ndarray  # (T,) int64, the sweep times
    poses: EgoPoses  # city_SE3_egovehicle at (at least) every sweep time
    actors: Actors
    world: StaticWorld
    seed: int
