"""Augmentations (sub-sequence re-centring, perturbation bounds), length batching, the refine API."""

import dataclasses

import numpy as np
import pytest
import torch

from labelformer_core.geometry.transforms import SE3, transform_boxes
from labelformer_core.refinement.augment import AugmentConfig, perturb_boxes, subsequence
from labelformer_core.refinement.labelformer import LabelFormer
from labelformer_core.refinement.refine import (
    RefinerChoice,
    average_boxes,
    length_sorted_batches,
    mirrored,
    one_pose_if_static,
    refine,
    refine_or_keep,
)
from labelformer_core.refinement.train import length_batches, true_positive_tracks
from labelformer_core.tracks import TrackRow
from tests.labelformer_core.refinement.test_labelformer import TINY


def make_row(m: int, gt_uuid: str = "gt", seed: int = 0) -> TrackRow:
    rng = np.random.default_rng(seed)
    boxes = np.zeros((m, 7))
    boxes[:, 0] = np.arange(m) - m // 2  # 1 m per frame along x, middle box at the origin
    boxes[:, 3:6] = (4.0, 2.0, 1.5)
    pts = [
        np.c_[rng.uniform(-2, 2, (5, 3)) + boxes[i, :3], np.full(5, (i - m // 2) * 0.1 - 0.05)]
        for i in range(m)
    ]
    return TrackRow(
        log_id="log",
        track_id=seed,
        timestamps_ns=np.arange(m, dtype=np.int64) * 100_000_000,
        traj_boxes=boxes,
        city_SE3_traj=np.eye(4),
        scores=np.full(m, 0.9),
        detection_scores=np.full(m, 0.8),
        points=np.concatenate(pts).astype(np.float32),
        points_offsets=np.arange(m + 1, dtype=np.int64) * 5,
        gt_uuid=gt_uuid,
        gt_traj_boxes=boxes + [0.1, 0, 0, 0, 0, 0, 0] if gt_uuid else np.full((m, 7), np.nan),
    )


def test_subsequence_is_recentred_on_its_own_middle_frame():
    row = make_row(9)
    sub = subsequence(row, 5, 9)  # frames 5..8, middle frame 7 at x = 3 m
    assert sub.boxes.shape == (4, 7) and len(sub.points) == 4
    np.testing.assert_allclose(sub.boxes[2, [0, 1, 6]], 0.0, atol=1e-12)
    np.testing.assert_allclose(sub.boxes[:, 0], [-2, -1, 0, 1], atol=1e-12)
    np.testing.assert_allclose(sub.gt_boxes[:, 0], [-1.9, -0.9, 0.1, 1.1], atol=1e-12)
    new_SE3_old = SE3.from_yaw_translation(0.0, np.array([3.0, 0.0, 0.0])).inverse()
    np.testing.assert_allclose(
        sub.points[0][:, :3], new_SE3_old.transform_points(row.frame_points(5)[:, :3]), atol=1e-5
    )
    # times are relative to the new middle frame (7): frame 5 is 0.2 s before it
    np.testing.assert_allclose(sub.points[0][:, 3], row.frame_points(5)[:, 3] - 0.3, atol=1e-6)
    turned = transform_boxes(
        SE3.from_yaw_translation(np.pi / 2, np.zeros(3)), row.traj_boxes
    )  # any yaw: still centred
    sub2 = subsequence(TrackRow(**{**row.__dict__, "traj_boxes": turned}), 0, 3)
    np.testing.assert_allclose(sub2.boxes[1, [0, 1, 6]], 0.0, atol=1e-12)


def test_perturbation_stays_in_the_papers_ranges():
    boxes = np.zeros((2000, 7))
    boxes[:, 3:6] = (0.3, 0.15, 1.0)  # a tiny box: size offsets capped at half the size
    out = perturb_boxes(boxes, np.random.default_rng(0), AugmentConfig())
    d = out - boxes
    assert np.abs(d[:, :2]).max() <= 0.25 and np.abs(d[:, :2]).max() > 0.2
    assert np.abs(np.rad2deg(d[:, 6])).max() <= 10.0
    assert (
        d[:, 3].min() >= -0.15
        and d[:, 3].max() <= 0.15
        and d[:, 4].min() >= -0.075
        and d[:, 4].max() <= 0.075
    )
    assert (d[:, [2, 5]] == 0).all()


def test_length_batches_cover_everything_once():
    lengths = np.random.default_rng(0).integers(1, 150, 101)
    batches = length_batches(lengths, 8, np.random.default_rng(1))
    assert sorted(np.concatenate(batches).tolist()) == list(range(101))
    sorted_batches = length_sorted_batches(lengths.tolist(), 16, 1200)
    assert sorted(i for b in sorted_batches for i in b) == list(range(101))
    assert all(len(b) <= 16 and lengths[b[0]] * len(b) <= 1200 or len(b) == 1 for b in sorted_batches)


def test_refine_keeps_order_and_false_positives_are_excluded_from_training():
    rows = [make_row(m, seed=i) for i, m in enumerate((5, 1, 12, 3))]
    model = LabelFormer(TINY).eval()
    for p in model.parameters():
        torch.nn.init.normal_(p, 0, 0.05)
    out = refine(model, rows, batch_size=2)
    assert [len(r.timestamps_ns) for r in out] == [5, 1, 12, 3]
    for r, o in zip(rows, out):
        alone = refine(model, [r])[0]
        np.testing.assert_allclose(o.traj_boxes, alone.traj_boxes, atol=1e-5)
        assert o.track_id == r.track_id and o.points is r.points
    assert [r.track_id for r in true_positive_tracks([make_row(3, ""), make_row(3, "a", seed=1)])] == [1]


class ShiftLeftAndTurn(torch.nn.Module):
    """A refiner that moves every box 0.2 m along +y and turns it by +0.1 rad: not mirror-symmetric."""

    def __init__(self) -> None:
        super().__init__()
        self.unused = torch.nn.Parameter(torch.zeros(1))

    def forward(self, batch):
        boxes = batch.boxes + torch.tensor([0.0, 0.2, 0.0, 0.0, 0.0, 0.0, 0.1], dtype=batch.boxes.dtype)
        return dataclasses.make_dataclass("Out", ["boxes"])(boxes)


def test_mirror_average_undoes_a_refiners_left_right_bias():
    row = dataclasses.replace(make_row(5), traj_boxes=make_row(5).traj_boxes + [0, 0.5, 0, 0, 0, 0, 0.3])
    twice = mirrored(mirrored(row))
    for name in ("traj_boxes", "points", "gt_traj_boxes"):
        np.testing.assert_allclose(getattr(twice, name), getattr(row, name))
    assert mirrored(row).points[0, 1] == -row.points[0, 1]
    np.testing.assert_allclose(mirrored(row).traj_boxes[:, [1, 6]], -row.traj_boxes[:, [1, 6]])
    model = ShiftLeftAndTurn()
    plain = refine(model, [row])[0].traj_boxes
    np.testing.assert_allclose(plain[:, [1, 6]], row.traj_boxes[:, [1, 6]] + [0.2, 0.1], atol=1e-6)
    # mirrored, the same model moves the box to the mirror's left, i.e. -0.2 m and -0.1 rad here:
    # the mean of the two views is the box as it came in
    averaged = refine_or_keep(model, [row], mirror_average=True)[0].traj_boxes
    np.testing.assert_allclose(averaged, row.traj_boxes, atol=1e-6)
    # headings averaged as unit vectors, across the +-pi seam too
    a, b = np.zeros((2, 7)), np.zeros((2, 7))
    a[:, 6], b[:, 6] = [0.1, np.pi - 0.1], [-0.1, -np.pi + 0.1]
    np.testing.assert_allclose(np.cos(average_boxes(a, b)[:, 6]), [1.0, -1.0])


def test_tracks_shorter_than_the_gate_keep_their_first_stage_boxes():
    rows = [make_row(m, seed=i) for i, m in enumerate((1, 12, 3))]
    model = LabelFormer(TINY).eval()
    for p in model.parameters():
        torch.nn.init.normal_(p, 0, 0.05)
    out = refine_or_keep(model, rows, min_track_frames=4)
    assert out[0] is rows[0] and out[2] is rows[2]  # the one-frame and the 3-frame track as detected
    np.testing.assert_allclose(out[1].traj_boxes, refine(model, [rows[1]])[0].traj_boxes, atol=1e-5)
    assert not np.allclose(out[1].traj_boxes, rows[1].traj_boxes)
    assert all(a is not b for a, b in zip(refine_or_keep(model, rows), rows))  # 0: every track refined
    with pytest.raises(ValueError, match="min_track_frames"):
        RefinerChoice(min_track_frames=-1)


def test_a_static_track_keeps_one_pose_after_refinement():
    parked = dataclasses.replace(make_row(9), traj_boxes=np.tile([0, 0, 0.75, 4.0, 2.0, 1.5, 0.0], (9, 1)))
    refined_boxes = parked.traj_boxes.copy()
    refined_boxes[:, 0] = [0.1, -0.1, 0.2, 0.0, 0.3, -0.2, 0.1, 0.0, 0.1]  # per-frame jitter
    refined_boxes[:, 6] = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1 + np.pi, 0.1 - np.pi]  # two flipped
    refined = dataclasses.replace(parked, traj_boxes=refined_boxes)
    out = one_pose_if_static(parked, refined, max_travel_m=2.0).traj_boxes
    np.testing.assert_allclose(out[:, 0], 0.1)  # the median centre, by hand
    np.testing.assert_allclose(out[:, 6], 0.1, atol=1e-12)  # the way 7 of 9 frames point
    np.testing.assert_allclose(out[:, 3:6], refined_boxes[:, 3:6])  # the refined size
    moving = make_row(9)  # 1 m per frame: 4 m between the mean of the first and of the last 5 frames
    assert one_pose_if_static(moving, refined, max_travel_m=2.0) is refined
    assert one_pose_if_static(moving, refined, max_travel_m=6.0).traj_boxes[:, 0].std() == 0
    one_frame = dataclasses.replace(make_row(1), traj_boxes=parked.traj_boxes[:1])
    one_refined = dataclasses.replace(one_frame, traj_boxes=refined_boxes[:1])
    np.testing.assert_allclose(one_pose_if_static(one_frame, one_refined, 2.0).traj_boxes, refined_boxes[:1])
    with pytest.raises(ValueError, match="static_max_travel_m"):
        RefinerChoice(static_max_travel_m=float("nan"))


def test_refine_or_keep_gives_static_tracks_one_pose():
    rows = [
        dataclasses.replace(make_row(12), traj_boxes=np.tile([0, 0, 0.75, 4.0, 2.0, 1.5, 0.0], (12, 1))),
        make_row(12, seed=1),
    ]
    model = LabelFormer(TINY).eval()
    for p in model.parameters():
        torch.nn.init.normal_(p, 0, 0.05)
    free, gated = refine_or_keep(model, rows), refine_or_keep(model, rows, static_max_travel_m=2.0)
    assert free[0].traj_boxes[:, 0].std() > 0 and gated[0].traj_boxes[:, 0].std() == 0
    np.testing.assert_allclose(gated[1].traj_boxes, free[1].traj_boxes)  # the moving track as refined


def test_frame_transform_keeps_points_in_their_boxes_and_the_offsets_to_ground_truth():
    from labelformer_core.geometry.boxes import points_in_box_3d
    from labelformer_core.refinement.augment import TrainingTrack, transform_frame

    row = make_row(5)
    track = TrainingTrack(row.traj_boxes, [row.frame_points(i) for i in range(5)], row.gt_traj_boxes)
    cfg = AugmentConfig(frame_rotation_deg=180.0, mirror_prob=0.5, point_dropout=(0.0, 0.0))
    for seed in range(4):
        out = transform_frame(track, np.random.default_rng(seed), cfg)
        for i in range(5):
            before = points_in_box_3d(track.points[i][:, :3].astype(np.float64), track.boxes[i])
            after = points_in_box_3d(out.points[i][:, :3].astype(np.float64), out.boxes[i])
            assert (before == after).all()
            np.testing.assert_allclose(out.points[i][:, 3], track.points[i][:, 3])  # times untouched
        # the ground truth moves with the frame: the 0.1 m offset along each box's heading stays
        d = out.gt_boxes[:, :2] - out.boxes[:, :2]
        np.testing.assert_allclose(np.hypot(d[:, 0], d[:, 1]), 0.1, atol=1e-9)
    dropped = transform_frame(track, np.random.default_rng(0), AugmentConfig(point_dropout=(0.5, 0.5)))
    assert sum(len(p) for p in dropped.points) < sum(len(p) for p in track.points)


def test_wrong_axis_turns_the_initial_boxes_crops_their_points_and_keeps_the_frame_on_the_middle_box():
    from labelformer_core.refinement.augment import TrainingTrack, wrong_axis

    box = np.array([[0.0, 0.0, 0.5, 4.0, 2.0, 1.5, 0.0]])  # (1, 7) at the origin, along x
    pts = np.array(
        [
            [-1.8, 0, 0.5, 0],
            [-0.9, 0, 0.5, 0],
            [0, 0, 0.5, 0],
            [0.9, 0, 0.5, 0],
            [1.8, 0, 0.5, 0],
            [0, 0.9, 0.5, 0],
        ]
    )
    track = TrainingTrack(box, [pts.astype(np.float32)], box.copy())
    out = wrong_axis(track, np.pi / 2)
    # turned to lie along y, the box (enlarged 10 %) holds |x| <= 1.1: the points at x = +-1.8 are cut;
    # then all is turned back by -90 deg about the centre, (x, y) -> (y, -x)
    np.testing.assert_allclose(out.boxes, box, atol=1e-12)
    np.testing.assert_allclose(out.gt_boxes[0, 6], -np.pi / 2)
    np.testing.assert_allclose(out.gt_boxes[0, :6], box[0, :6], atol=1e-12)
    expected = np.array([[0, 0.9, 0.5, 0], [0, 0, 0.5, 0], [0, -0.9, 0.5, 0], [0.9, 0, 0.5, 0]])
    np.testing.assert_allclose(out.points[0], expected, atol=1e-6)


def test_axis_error_augmentation_puts_the_truth_off_axis_by_the_configured_range():
    from labelformer_core.refinement.augment import augment

    cfg = AugmentConfig(
        subsequence_prob=0.0,
        perturb=False,
        frame_rotation_deg=0.0,
        mirror_prob=0.0,
        point_dropout=(0.0, 0.0),
        axis_error_prob=1.0,
        axis_error_deg=(30.0, 60.0),
    )
    row = make_row(7)
    for seed in range(8):
        out = augment(row, np.random.default_rng(seed), cfg)
        off = np.degrees(np.abs(wrap_to_half_pi(out.gt_boxes[:, 6] - out.boxes[:, 6])))
        assert ((off >= 30 - 1e-9) & (off <= 60 + 1e-9)).all() and np.ptp(off) < 1e-9  # one angle per track
    with pytest.raises(ValueError, match="axis_error_deg"):
        AugmentConfig(axis_error_deg=(20.0, 120.0))
    with pytest.raises(ValueError, match="axis_error_prob"):
        AugmentConfig(axis_error_prob=1.5)


def wrap_to_half_pi(a: np.ndarray) -> np.ndarray:
    return (a + np.pi / 2) % np.pi - np.pi / 2
