"""Detector augmentations: boxes follow the points exactly; copy-paste never collides."""

import numpy as np
import pytest

from labelformer_core.detection.augment import (
    NO_AUGMENTATION,
    DetectorAugmentConfig,
    ObjectDatabase,
    augment_sample,
    drop_points,
    global_transform,
    grade_change,
    grade_rise_m,
    occluded,
    paste_objects,
    randomize_intensity,
    tilt,
)
from labelformer_core.geometry.boxes import points_in_box_3d
from labelformer_core.geometry.iou import bev_iou_matrix


def _car_points(box: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 5) points uniformly inside ``box`` (dt 0, intensity 0.2)."""
    local = rng.uniform(-0.45, 0.45, (n, 3)) * box[3:6]
    c, s = np.cos(box[6]), np.sin(box[6])
    xyz = np.c_[c * local[:, 0] - s * local[:, 1], s * local[:, 0] + c * local[:, 1], local[:, 2]] + box[:3]
    return np.c_[xyz, np.full(n, 0.2), np.zeros(n)].astype(np.float32)


def _ground(rng: np.random.Generator, radius_m: float = 60.0, n: int = 20000, z: float = -0.4) -> np.ndarray:
    xy = rng.uniform(-radius_m, radius_m, (n, 2))
    return np.c_[xy, np.full(n, z), np.full(n, 0.05), np.zeros(n)].astype(np.float32)


def test_grade_rise_by_hand():
    # the line 10 m out along +x, a 10 m parabolic curve into a 10 % grade
    xy = np.array([[5.0, 3.0], [15.0, -2.0], [20.0, 0.0], [30.0, 7.0]])
    np.testing.assert_allclose(grade_rise_m(xy, 0.0, 10.0, 0.1, 10.0), [0.0, 0.125, 0.5, 1.5], atol=1e-12)
    # along -y instead (bearing -90 deg): x no longer matters
    np.testing.assert_allclose(grade_rise_m(np.array([[50.0, -30.0]]), -np.pi / 2, 10.0, -0.1, 10.0), [-1.5])


def test_grade_change_moves_far_boxes_with_their_points_and_keeps_the_ego_level():
    rng = np.random.default_rng(3)
    box = np.array([[40.0, 0.0, 0.35, 4.0, 2.0, 1.5, 0.3]])
    pts = np.concatenate([_car_points(box[0], 200, rng), _ground(rng, radius_m=3.5, n=200)])
    cfg = DetectorAugmentConfig(grade_change=0.05, grade_start_m=(5.0, 5.0))
    moved = []
    for seed in range(20):
        p, b = grade_change(pts, box, np.random.default_rng(seed), cfg)
        np.testing.assert_array_equal(p[200:], pts[200:])  # within 5 m of the ego: before the line
        np.testing.assert_array_equal(p[:, :2], pts[:, :2])  # heights only
        assert points_in_box_3d(p[:200, :3], b[0]).mean() > 0.95  # the box stays around its car
        moved.append(b[0, 2] - box[0, 2])
    assert np.abs(moved).max() > 0.5 and min(moved) < 0 < max(moved)  # rises and dips up to ~1.6 m
    same = grade_change(pts, box, np.random.default_rng(0), DetectorAugmentConfig())
    assert same[0] is pts and same[1] is box  # off: untouched, no random draw


def test_flip_x_of_a_box_at_yaw_half_pi_by_hand():
    cfg = DetectorAugmentConfig(
        rotation_deg=0.0, scale=(1.0, 1.0), flip_x_prob=1.0, flip_y_prob=0.0, translation_std_m=(0, 0, 0)
    )
    box = np.array([[10.0, 0.0, 0.0, 4.0, 2.0, 1.5, np.pi / 2]])
    pts = np.array([[10.0, 1.5, 0.0, 0.5, 0.0]], np.float32)  # the front of the box
    p, b = global_transform(pts, box, np.random.default_rng(0), cfg)
    np.testing.assert_allclose(b[0], [-10.0, 0.0, 0.0, 4.0, 2.0, 1.5, np.pi / 2], atol=1e-9)
    np.testing.assert_allclose(p[0], [-10.0, 1.5, 0.0, 0.5, 0.0], atol=1e-6)


def test_tilt_about_the_y_axis_by_hand():
    # a tilt of 90 deg about the y axis (bearing 90 deg) takes +x to -z and +z to +x
    box = np.array([[10.0, 0.0, 0.0, 4.0, 2.0, 1.5, np.pi / 2]])
    xyz = np.array([[10.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 5.0, 0.0]])
    p, b = tilt(xyz, box, np.pi / 2, np.pi / 2)
    np.testing.assert_allclose(p, [[0.0, 0.0, -10.0], [1.0, 0.0, 0.0], [0.0, 5.0, 0.0]], atol=1e-12)
    np.testing.assert_allclose(b[0], [0.0, 0.0, -10.0, 4.0, 2.0, 1.5, np.pi / 2], atol=1e-12)
    # 2 deg: the ground 40 m ahead rises or falls by 40 sin(2 deg) = 1.40 m; a heading along x stays
    p, b = tilt(
        np.array([[40.0, 0.0, 0.0]]),
        np.array([[40.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.0]]),
        np.pi / 2,
        np.radians(2),
    )
    np.testing.assert_allclose(p[0, 2], -40.0 * np.sin(np.radians(2)), atol=1e-12)
    assert abs(b[0, 6]) < 1e-12


@pytest.mark.parametrize("seed", range(5))
def test_points_stay_inside_their_boxes_under_every_global_transform(seed):
    rng = np.random.default_rng(seed)
    boxes = np.array([[10.0, 3.0, 0.2, 4.5, 1.9, 1.6, 0.3], [-25.0, -8.0, 0.5, 11.0, 2.6, 3.2, 2.5]])
    pts = np.concatenate([_car_points(b, 200, rng) for b in boxes])
    cfg = DetectorAugmentConfig(scale=(0.9, 1.1), translation_std_m=(1.0, 1.0, 0.5), tilt_deg=3.0)
    p, b = global_transform(pts, boxes, rng, cfg)
    for k in range(2):
        before = points_in_box_3d(pts[:, :3].astype(np.float64), boxes[k])
        after = points_in_box_3d(p[:, :3].astype(np.float64), b[k])
        # the box stays upright under the tilt: points of the inner 90 % (the helper's) stay inside
        assert before.sum() == 200 and (before == after).all()


def test_paste_adds_vehicles_on_the_ground_that_overlap_nothing():
    rng = np.random.default_rng(1)
    src_box = np.array([20.0, 5.0, 0.4, 4.6, 1.9, 1.6, 0.0])
    db = ObjectDatabase(min_points=10)
    db.add(np.concatenate([_car_points(src_box, 300, rng), _ground(rng, n=2000)]), [src_box])
    assert len(db) == 1 and len(db.objects[0].points) == 300
    frame_boxes = np.array([[15.0, -6.0, 0.4, 4.6, 1.9, 1.6, 1.0], [-12.0, 14.0, 0.4, 4.6, 1.9, 1.6, 2.0]])
    frame = np.concatenate([_ground(rng, z=-1.0), *[_car_points(b, 200, rng) for b in frame_boxes]])
    pasted = 0
    for trial in range(20):
        p, b = paste_objects(
            frame, frame_boxes, db, np.random.default_rng(trial), max_objects=6, occlusion=False
        )
        assert (b[:2] == frame_boxes).all()
        iou = bev_iou_matrix(b[:, [0, 1, 3, 4, 6]], b[:, [0, 1, 3, 4, 6]])
        assert (iou[~np.eye(len(b), dtype=bool)] == 0).all()
        for box in b[2:]:
            assert abs(np.hypot(*box[:2]) - np.hypot(*src_box[:2])) < 1e-6  # the same range: turned about z
            assert box[2] - box[5] / 2 == pytest.approx(-1.0, abs=0.05)  # on this frame's ground
            assert points_in_box_3d(p[:, :3].astype(np.float64), box).sum() == 300
        pasted += len(b) - 2
    assert pasted > 0


def test_paste_never_lands_inside_structure():
    rng = np.random.default_rng(2)
    src_box = np.array([20.0, 0.0, 0.4, 4.6, 1.9, 1.6, 0.0])
    db = ObjectDatabase()
    db.add(_car_points(src_box, 300, rng), [src_box])
    angle = rng.uniform(-np.pi, np.pi, 40000)
    r = rng.uniform(15.0, 25.0, 40000)  # a ring of hedges at the object's range, 1 m tall
    ring = np.c_[r * np.cos(angle), r * np.sin(angle), rng.uniform(-0.3, 1.0, 40000), np.zeros((40000, 2))]
    p, b = paste_objects(ring.astype(np.float32), np.zeros((0, 7)), db, rng, max_objects=10)
    assert len(b) == 0 and len(p) == len(ring)


def _ray_points(bearing_rad: float, range_m: float, n: int = 50, z: float = 1.6) -> np.ndarray:
    """(n, 5) points on a short horizontal arc at the roof's height, ``range_m`` from the roof."""
    a = bearing_rad + np.linspace(-0.01, 0.01, n)
    x, y = 1.35 + range_m * np.cos(a), range_m * np.sin(a)
    return np.c_[x, y, np.full(n, z), np.full(n, 0.3), np.zeros(n)].astype(np.float32)


def test_occlusion_by_hand_a_pasted_car_hides_the_wall_behind_it_and_a_pole_hides_it():
    car = _ray_points(0.0, 20.0)  # pasted, bearing 0
    wall = _ray_points(0.0, 30.0)  # the frame's own, behind the car: in its shadow
    side = _ray_points(0.5, 30.0)  # the frame's own, another bearing: untouched
    pole = _ray_points(1.0, 10.0)  # the frame's own, in front of a pasted car at bearing 1 rad
    hidden_car = _ray_points(1.0, 25.0)
    context = _ray_points(0.0, 30.0)
    context[:, 4] = -0.1  # a past sweep: seen from elsewhere, never touched
    pts = np.concatenate([car, wall, side, pole, hidden_car, context])
    pasted = np.repeat([True, False, False, False, True, False], 50)
    hidden = occluded(pts, pasted).reshape(6, 50)
    assert not hidden[0].any() and hidden[1].all() and not hidden[2].any()
    assert not hidden[3].any() and hidden[4].all() and not hidden[5].any()


def test_paste_removes_a_vehicle_that_the_frame_hides_entirely():
    rng = np.random.default_rng(4)
    src_box = np.array([20.0, 0.0, 1.6, 4.6, 1.9, 1.6, 0.0])
    db = ObjectDatabase()
    db.add(_car_points(src_box, 300, rng), [src_box])
    # a fence 5 m out all round, a return every 0.2 deg of bearing and of elevation (-10 to 10 deg)
    angle, elev = (
        a.ravel()
        for a in np.meshgrid(np.radians(np.arange(-180, 180, 0.2)), np.radians(np.arange(-10, 10, 0.2)))
    )
    ring = np.c_[
        1.35 + 5 * np.cos(angle), 5 * np.sin(angle), 1.6 + 5 * np.tan(elev), np.zeros((len(angle), 2))
    ]
    p, b = paste_objects(ring.astype(np.float32), np.zeros((0, 7)), db, rng, max_objects=10)
    assert len(b) == 0 and len(p) == len(ring)


def test_drop_points_keeps_the_current_sweep_under_context_dropout():
    rng = np.random.default_rng(3)
    pts = _ground(rng, n=5000)
    pts[:, 4] = np.repeat([-0.2, -0.1, 0.0, 0.1, 0.2], 1000)
    cfg = DetectorAugmentConfig(
        point_dropout=(0.0, 0.0), beam_dropout_prob=0.0, context_dropout_prob=1.0, no_context_prob=0.0
    )
    out = drop_points(pts, rng, cfg)
    assert len(out) == 1000 and (out[:, 4] == 0).all()
    assert len(drop_points(pts, rng, NO_AUGMENTATION)) == 5000
    alone = DetectorAugmentConfig(point_dropout=(0.0, 0.0), beam_dropout_prob=0.0, no_context_prob=1.0)
    assert (drop_points(pts, rng, alone)[:, 4] == 0).all()


def test_intensity_stays_in_range():
    rng = np.random.default_rng(4)
    pts = _ground(rng, n=1000)
    pts[:, 3] = rng.uniform(0, 1, 1000)
    out = randomize_intensity(pts, rng, DetectorAugmentConfig(intensity_gain=(0.2, 5.0), intensity_noise=0.1))
    assert out[:, 3].min() >= 0.0 and out[:, 3].max() <= 1.0
    assert (out[:, :3] == pts[:, :3]).all()


def test_no_points_no_boxes():
    p, b = augment_sample(
        np.zeros((0, 5), np.float32),
        np.zeros((0, 7)),
        np.random.default_rng(0),
        DetectorAugmentConfig(),
        ObjectDatabase(),
    )
    assert p.shape == (0, 5) and b.shape == (0, 7)


def test_no_augmentation_is_the_identity():
    rng = np.random.default_rng(5)
    box = np.array([[10.0, 3.0, 0.2, 4.5, 1.9, 1.6, 0.3]])
    pts = np.concatenate([_car_points(box[0], 100, rng), _ground(rng, n=500)])
    p, b = augment_sample(pts, box, rng, NO_AUGMENTATION)
    assert (p == pts).all() and np.allclose(b, box)


@pytest.mark.parametrize(
    "bad",
    [
        {"rotation_deg": 270.0},
        {"tilt_deg": -1.0},
        {"grade_change": -0.02},
        {"grade_start_m": (30.0, 5.0)},
        {"scale": (1.1, 0.9)},
        {"flip_x_prob": 1.5},
        {"point_dropout": (0.0, 1.0)},
    ],
)
def test_bad_settings_are_refused(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        DetectorAugmentConfig(**bad)
