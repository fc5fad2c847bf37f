"""Detector training augmentations, the OpenPCDet / mmdetection3d recipe for LiDAR detectors.

Applied to one multi-frame sample before it is cropped to the detector's region, in this order:

1. ground-truth copy-paste (``ObjectDatabase``): vehicles cut from other training frames, each
   turned about the ego's z axis to a new bearing (so the sensor still sees the same sides of it at
   the same range), set on the local ground of this frame, kept only if it overlaps no box of this
   frame, no other pasted one and no structure (points above the ground inside it); points already
   inside a pasted box are removed, and the sweep's occlusion is redone on a range image seen from
   the roof: what a pasted vehicle hides goes, so does what hides the pasted vehicle;
2. point dropout (a random share of all points) and beam dropout (elevation bands seen from the
   roof, a stand-in for lasers that return nothing);
3. context dropout: each past / future sweep of the sample dropped with a probability, or now and
   then all of them (the start and end of a log, and single-sweep data, hold fewer neighbours);
4. intensity randomisation: a per-sample log-uniform gain, then per-point noise;
5. a grade change: beyond a line across the scene at a random bearing and distance from the ego,
   everything rises or falls with a new grade (a parabolic vertical curve into it, as where a
   street climbs or dips ahead or at a cross street), the ground under the ego level as before;
   boxes follow their centres;
6. global transforms: a small tilt about a random horizontal axis (the ground under the far
   vehicles rises or falls against the ego's, as on hills and crowned roads), flips of x and y, a
   rotation about z over the full circle, scaling, and a small translation; boxes follow (their
   centres and headings exactly; they stay upright, off by at most the tilt).

Points are (P, 5) float32 x, y, z, intensity in [0, 1], dt (s); boxes (N, 7) x, y, z, l, w, h, yaw.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from labelformer_core.geometry.boxes import points_in_box_3d
from labelformer_core.geometry.iou import bev_iou_matrix
from labelformer_core.geometry.rotation import quat_to_mat, wrap_angle

logger = logging.getLogger(__name__)

ROOF_SENSOR_XYZ_M = np.array([1.35, 0.0, 1.6])  # where beam elevations are measured from (AV2 roof LiDARs)


@dataclass(frozen=True)
class DetectorAugmentConfig:
    rotation_deg: float = 180.0  # global rotation about z, uniform in [-r, r]: the full circle
    scale: tuple[float, float] = (0.95, 1.05)  # global scaling, uniform
    flip_x_prob: float = 0.5  # mirror x -> -x
    flip_y_prob: float = 0.5  # mirror y -> -y
    translation_std_m: tuple[float, float, float] = (0.2, 0.2, 0.2)
    tilt_deg: float = 0.0  # tilt about a horizontal axis of random bearing, uniform in [0, t]
    # grade change (rise per metre) beyond a line at grade_start_m from the ego, uniform in [-g, g];
    # the vertical curve into it spans grade_curve_m
    grade_change: float = 0.0
    grade_start_m: tuple[float, float] = (5.0, 30.0)
    grade_curve_m: float = 10.0
    paste_max_objects: int = 15  # ground-truth copy-paste: up to this many vehicles per sample
    paste_min_points: int = 10  # database objects hold at least this many points
    paste_occlusion: bool = True  # pasted vehicles cast their shadow and are hidden behind nearer returns
    point_dropout: tuple[float, float] = (0.0, 0.15)  # share of points dropped, uniform per sample
    beam_dropout_prob: float = 0.3  # chance a sample loses some beams
    beam_dropout_share: float = 0.2  # then each 0.5 deg elevation band is dropped with this probability
    context_dropout_prob: float = 0.15  # each context sweep dropped with this probability
    no_context_prob: float = 0.1  # the sample keeps only its own sweep (single-sweep data, log ends)
    intensity_gain: tuple[float, float] = (0.4, 1.6)  # log-uniform per-sample gain on intensity
    intensity_noise: float = 0.02  # per-point Gaussian noise (intensity / 255 units)

    def __post_init__(self) -> None:
        if not 0.0 <= self.tilt_deg <= 10.0:
            raise ValueError(f"tilt_deg must be in [0, 10], got {self.tilt_deg}")
        if not 0.0 <= self.grade_change <= 0.2:
            raise ValueError(f"grade_change must be in [0, 0.2] (rise per metre), got {self.grade_change}")
        if not 0.0 <= self.grade_start_m[0] <= self.grade_start_m[1] or not self.grade_curve_m > 0:
            raise ValueError(
                f"grade_start_m must be 0 <= low <= high and grade_curve_m > 0, got "
                f"{self.grade_start_m} and {self.grade_curve_m}"
            )
        if not 0.0 <= self.rotation_deg <= 180.0:
            raise ValueError(f"rotation_deg must be in [0, 180], got {self.rotation_deg}")
        if not 0.0 < self.scale[0] <= self.scale[1]:
            raise ValueError(f"scale must be 0 < low <= high, got {self.scale}")
        if not 0.0 < self.intensity_gain[0] <= self.intensity_gain[1]:
            raise ValueError(f"intensity_gain must be 0 < low <= high, got {self.intensity_gain}")
        for name in (
            "flip_x_prob",
            "flip_y_prob",
            "beam_dropout_prob",
            "beam_dropout_share",
            "context_dropout_prob",
        ):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0.0 <= self.point_dropout[0] <= self.point_dropout[1] < 1.0:
            raise ValueError(f"point_dropout must be 0 <= low <= high < 1, got {self.point_dropout}")
        if self.paste_max_objects < 0:
            raise ValueError(f"paste_max_objects must be >= 0, got {self.paste_max_objects}")


NO_AUGMENTATION = DetectorAugmentConfig(
    rotation_deg=0.0,
    scale=(1.0, 1.0),
    flip_x_prob=0.0,
    flip_y_prob=0.0,
    translation_std_m=(0.0, 0.0, 0.0),
    paste_max_objects=0,
    point_dropout=(0.0, 0.0),
    beam_dropout_prob=0.0,
    context_dropout_prob=0.0,
    no_context_prob=0.0,
    intensity_gain=(1.0, 1.0),
    intensity_noise=0.0,
)


@dataclass(frozen=True)
class DatabaseObject:
    """One vehicle cut from a training sample: its points in its own box frame (centre at the
    origin, yaw 0) and its ego-frame box."""

    points: np.ndarray  # (n, 5) x, y, z box-local; intensity; dt
    ego_box: np.ndarray  # (7,)


class ObjectDatabase:
    """Vehicles for ground-truth copy-paste, gathered from training samples (``add``)."""

    def __init__(self, min_points: int = 10, max_objects: int = 4000) -> None:
        self.min_points = min_points
        self.max_objects = max_objects  # the oldest go first beyond this
        self.objects: list[DatabaseObject] = []

    def __len__(self) -> int:
        return len(self.objects)

    def add(self, points: np.ndarray, boxes: Iterable[np.ndarray]) -> None:
        """Cut every box of one sample (points (P, 5), ego frame) with enough points."""
        for box in boxes:
            inside = points_in_box_3d(points[:, :3], box)
            if inside.sum() < self.min_points:
                continue
            local = points[inside].copy()
            c, s = np.cos(box[6]), np.sin(box[6])
            d = local[:, :2] - box[:2]
            local[:, 0], local[:, 1] = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
            local[:, 2] -= box[2]
            self.objects.append(DatabaseObject(local.astype(np.float32), np.asarray(box, np.float64).copy()))
        del self.objects[: max(0, len(self.objects) - self.max_objects)]


def _ground_z(points: np.ndarray, xy: np.ndarray, radius_m: float = 2.5) -> float | None:
    """The local ground under ``xy``: a low percentile of the heights of nearby points."""
    near = np.hypot(points[:, 0] - xy[0], points[:, 1] - xy[1]) < radius_m
    if near.sum() < 3:
        return None
    return float(np.percentile(points[near, 2], 5))


def paste_objects(
    points: np.ndarray,
    boxes: np.ndarray,
    database: ObjectDatabase,
    rng: np.random.Generator,
    max_objects: int,
    ego_clear_m: tuple[float, float] = (4.5, 2.5),
    occlusion: bool = True,
    min_visible_points: int = 5,
) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth copy-paste with a collision check; returns (points, boxes) with the pasted ones added.
    With ``occlusion`` the sweep's visibility is redone (``occluded``); a pasted vehicle left with fewer
    than ``min_visible_points`` points is taken out again."""
    if max_objects == 0 or len(database) == 0:
        return points, boxes
    n = int(rng.integers(0, max_objects + 1))
    placed = list(boxes)
    num_frame_boxes = len(placed)
    new_points, removed = [], np.zeros(len(points), dtype=bool)
    for j in rng.integers(0, len(database), n):
        obj = database.objects[j]
        turn = rng.uniform(-np.pi, np.pi)
        c, s = np.cos(turn), np.sin(turn)
        box = obj.ego_box.copy()
        box[:2] = [c * box[0] - s * box[1], s * box[0] + c * box[1]]
        box[6] = wrap_angle(box[6] + turn)
        if abs(box[0] - ROOF_SENSOR_XYZ_M[0]) < ego_clear_m[0] and abs(box[1]) < ego_clear_m[1]:
            continue  # on the ego
        if placed:
            grown = np.r_[box[:3], box[3:5] + 0.5, box[5:]]
            if (bev_iou_matrix(grown[None, [0, 1, 3, 4, 6]], np.array(placed)[:, [0, 1, 3, 4, 6]]) > 0).any():
                continue  # overlaps a vehicle of the frame or one pasted before
        ground = _ground_z(points, box[:2])
        if ground is not None:
            box[2] = ground + box[5] / 2
        inside = points_in_box_3d(points[:, :3], box)
        above = inside & (points[:, 2] > box[2] - box[5] / 2 + 0.3)
        if above.sum() > 5:
            continue  # a wall, a tree, a pedestrian: something is already standing there
        p = obj.points.copy()
        bc, bs = np.cos(box[6]), np.sin(box[6])
        p[:, 0], p[:, 1] = (
            bc * obj.points[:, 0] - bs * obj.points[:, 1] + box[0],
            (bs * obj.points[:, 0] + bc * obj.points[:, 1] + box[1]),
        )
        p[:, 2] += box[2]
        removed |= inside
        new_points.append(p)
        placed.append(box)
    if not new_points:
        return points, boxes
    out_points = np.concatenate([points[~removed], *new_points]).astype(np.float32)
    owner = np.concatenate(
        [np.full((~removed).sum(), -1), *[np.full(len(p), k) for k, p in enumerate(new_points)]]
    )  # (P',) the pasted object of each point, -1: the frame's own
    out_boxes = np.array(placed, dtype=np.float64).reshape(-1, 7)
    if not occlusion:
        return out_points, out_boxes
    keep = ~occluded(out_points, owner >= 0)
    counts = np.bincount(owner[keep & (owner >= 0)], minlength=len(new_points))
    gone = np.flatnonzero(counts < min_visible_points)
    keep &= ~np.isin(owner, gone)
    kept_boxes = np.ones(len(out_boxes), dtype=bool)
    kept_boxes[num_frame_boxes + gone] = False
    return out_points[keep], out_boxes[kept_boxes]


def occluded(
    points: np.ndarray,
    pasted: np.ndarray,
    azimuth_res_deg: float = 0.4,
    elevation_res_deg: float = 0.4,
    margin_m: float = 0.5,
) -> np.ndarray:
    """(P,) bool: the points of the sample's own sweep (dt = 0) that a z-buffer over the roof's
    range image hides, pasted points (``pasted``, (P,) bool) against the frame's own and back:
    a point is hidden when a point of the other kind lies in its (azimuth, elevation) cell more than
    ``margin_m`` nearer. Every return lies on one of the rig's beams and a pasted vehicle keeps its
    range, so both kinds fall on the same elevations: cells finer than the beam spacing are safe.
    Context sweeps were seen from elsewhere (the ego moved) and are left alone."""
    d = points[:, :3].astype(np.float64) - ROOF_SENSOR_XYZ_M  # (P, 3)
    range_m = np.linalg.norm(d, axis=1)
    az = np.floor((np.degrees(np.arctan2(d[:, 1], d[:, 0])) + 180.0) / azimuth_res_deg).astype(np.int64)
    el = np.floor((np.degrees(np.arcsin(d[:, 2] / np.maximum(range_m, 1e-6))) + 90.0) / elevation_res_deg)
    cell = az * (int(180.0 / elevation_res_deg) + 1) + el.astype(np.int64)  # (P,)
    current = points[:, 4] == 0
    hidden = np.zeros(len(points), dtype=bool)
    for mine, theirs in ((pasted, ~pasted), (~pasted, pasted)):
        front = current & theirs
        cells, inverse = np.unique(cell[front], return_inverse=True)
        nearest = np.full(len(cells), np.inf)
        np.minimum.at(nearest, inverse, range_m[front])
        idx = np.flatnonzero(current & mine)
        pos = np.clip(np.searchsorted(cells, cell[idx]), 0, max(len(cells) - 1, 0))
        if len(cells):
            behind = (cells[pos] == cell[idx]) & (nearest[pos] + margin_m < range_m[idx])
            hidden[idx[behind]] = True
    return hidden


def drop_points(points: np.ndarray, rng: np.random.Generator, cfg: DetectorAugmentConfig) -> np.ndarray:
    """Point dropout, beam (elevation band) dropout and context-sweep dropout."""
    keep = rng.uniform(size=len(points)) >= rng.uniform(*cfg.point_dropout)
    if rng.uniform() < cfg.beam_dropout_prob:
        d = points[:, :3] - ROOF_SENSOR_XYZ_M
        elev_deg = np.degrees(np.arctan2(d[:, 2], np.hypot(d[:, 0], d[:, 1])))
        band = np.floor(elev_deg / 0.5).astype(np.int64)
        bands = np.unique(band)
        dropped = bands[rng.uniform(size=len(bands)) < cfg.beam_dropout_share]
        keep &= ~np.isin(band, dropped)
    if rng.uniform() < cfg.no_context_prob:
        keep &= points[:, 4] == 0
    elif cfg.context_dropout_prob > 0:
        dts = np.unique(points[:, 4])
        dropped = dts[(dts != 0) & (rng.uniform(size=len(dts)) < cfg.context_dropout_prob)]
        keep &= ~np.isin(points[:, 4], dropped)
    return points[keep]


def randomize_intensity(
    points: np.ndarray, rng: np.random.Generator, cfg: DetectorAugmentConfig
) -> np.ndarray:
    out = points.copy()
    gain = np.exp(rng.uniform(np.log(cfg.intensity_gain[0]), np.log(cfg.intensity_gain[1])))
    noise = rng.normal(0.0, cfg.intensity_noise, len(out)) if cfg.intensity_noise > 0 else 0.0
    out[:, 3] = np.clip(out[:, 3] * gain + noise, 0.0, 1.0)
    return out


def tilt(xyz: np.ndarray, boxes: np.ndarray, bearing: float, angle: float) -> tuple[np.ndarray, np.ndarray]:
    """Rotate (P, 3) points and (N, 7) boxes by ``angle`` (rad) about the horizontal axis through
    the origin at ``bearing`` (rad from x). Box centres and headings (the heading vector's new
    bearing) follow exactly; the boxes stay upright."""
    axis = np.array([np.cos(bearing), np.sin(bearing), 0.0])
    rot = quat_to_mat(np.r_[np.cos(angle / 2), np.sin(angle / 2) * axis])  # (3, 3)
    b = boxes.copy()
    b[:, :3] = boxes[:, :3] @ rot.T
    heading = np.c_[np.cos(boxes[:, 6]), np.sin(boxes[:, 6]), np.zeros(len(boxes))] @ rot.T  # (N, 3)
    b[:, 6] = np.arctan2(heading[:, 1], heading[:, 0])
    return xyz @ rot.T, b


def grade_rise_m(xy: np.ndarray, bearing: float, start_m: float, grade: float, curve_m: float) -> np.ndarray:
    """(N,) height added at ego-frame xy (N, 2) by a grade change: zero up to ``start_m`` along the
    bearing (rad from x), then a parabolic vertical curve over ``curve_m`` into ``grade`` (rise per
    metre), so the added height and its slope are continuous."""
    s = xy @ np.array([np.cos(bearing), np.sin(bearing)]) - start_m  # (N,) metres beyond the line
    into = np.clip(s, 0.0, curve_m)
    return grade * (into**2 / (2 * curve_m) + np.maximum(s - curve_m, 0.0))


def grade_change(
    points: np.ndarray, boxes: np.ndarray, rng: np.random.Generator, cfg: DetectorAugmentConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Points (P, 5) and boxes (N, 7) with a random grade change (module docstring, 5.)."""
    if cfg.grade_change <= 0:  # drawn only when on, so a config without it keeps its random stream
        return points, boxes
    bearing = rng.uniform(-np.pi, np.pi)
    start_m = rng.uniform(*cfg.grade_start_m)
    grade = rng.uniform(-cfg.grade_change, cfg.grade_change)
    p, b = points.copy(), boxes.copy()
    p[:, 2] += grade_rise_m(points[:, :2].astype(np.float64), bearing, start_m, grade, cfg.grade_curve_m)
    b[:, 2] += grade_rise_m(boxes[:, :2].astype(np.float64), bearing, start_m, grade, cfg.grade_curve_m)
    return p, b


def global_transform(
    points: np.ndarray, boxes: np.ndarray, rng: np.random.Generator, cfg: DetectorAugmentConfig
) -> tuple[np.ndarray, np.ndarray]:
    """Tilt, flips, rotation about z, scaling and translation of points and boxes alike."""
    p = points.astype(np.float64)  # (P, 5)
    b = boxes.astype(np.float64).copy()  # (N, 7)
    if cfg.tilt_deg > 0:  # drawn only when on, so a config without it keeps its random stream
        p[:, :3], b = tilt(p[:, :3], b, rng.uniform(-np.pi, np.pi), np.radians(rng.uniform(0, cfg.tilt_deg)))
    if rng.uniform() < cfg.flip_x_prob:
        p[:, 0] = -p[:, 0]
        b[:, 0] = -b[:, 0]
        b[:, 6] = np.pi - b[:, 6]
    if rng.uniform() < cfg.flip_y_prob:
        p[:, 1] = -p[:, 1]
        b[:, 1] = -b[:, 1]
        b[:, 6] = -b[:, 6]
    angle = np.radians(rng.uniform(-cfg.rotation_deg, cfg.rotation_deg))
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    p[:, :2] = p[:, :2] @ rot.T
    b[:, :2] = b[:, :2] @ rot.T
    b[:, 6] += angle
    scale = rng.uniform(*cfg.scale)
    shift = rng.normal(0.0, 1.0, 3) * np.asarray(cfg.translation_std_m)
    p[:, :3] = p[:, :3] * scale + shift
    b[:, :6] *= scale
    b[:, :3] += shift
    b[:, 6] = wrap_angle(b[:, 6])
    return p.astype(np.float32), b


def augment_sample(
    points: np.ndarray,
    boxes: np.ndarray,
    rng: np.random.Generator,
    cfg: DetectorAugmentConfig,
    database: ObjectDatabase | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The whole recipe on one sample (points (P, 5), boxes (N, 7), ego frame, not yet cropped)."""
    if database is not None:
        points, boxes = paste_objects(
            points, boxes, database, rng, cfg.paste_max_objects, occlusion=cfg.paste_occlusion
        )
    points = drop_points(points, rng, cfg)
    points = randomize_intensity(points, rng, cfg)
    points, boxes = grade_change(points, boxes, rng, cfg)
    return global_transform(points, boxes, rng, cfg)
