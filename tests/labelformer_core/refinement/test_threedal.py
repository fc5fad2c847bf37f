"""3DAL: motion-state features and classifier on hand-built tracks, point sampling, routing, batching."""

import dataclasses

import numpy as np
import torch

from labelformer_core.refinement.batch import collate
from labelformer_core.refinement.labelformer import refinement_loss
from labelformer_core.refinement.threedal import (
    MotionClassifier,
    ThreeDAL,
    ThreeDALConfig,
    motion_features,
    sample_per_frame,
)
from tests.labelformer_core.refinement.test_labelformer import TINY, synthetic_track

CFG = ThreeDALConfig(box_window=9, point_window=3, max_points_per_frame=50, d_model=32, points=TINY.points)


def _track(m: int, speed_m: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    boxes = np.zeros((m, 7))
    boxes[:, 0] = np.arange(m) * speed_m + rng.normal(0, jitter, m)
    boxes[:, 1] = rng.normal(0, jitter, m)
    boxes[:, 3:6] = (4.5, 1.9, 1.5)
    return boxes


def test_motion_features_by_hand():
    boxes = torch.zeros(1, 5, 7)
    boxes[0, :, 0] = torch.tensor([0.0, 1.0, 2.0, 3.0, 4.0])  # 1 m per frame along x
    mask = torch.tensor([[True, True, True, True, True]])
    spread, begin_end, path, step = motion_features(boxes, mask)[0].tolist()
    assert (spread, begin_end, path) == (2.0, 4.0, 4.0) and abs(step - 0.8) < 1e-6
    padded = torch.cat([boxes, torch.full((1, 3, 7), 99.0)], dim=1)  # padding must not count
    torch.testing.assert_close(
        motion_features(padded, torch.cat([mask, torch.zeros(1, 3, dtype=torch.bool)], 1)),
        motion_features(boxes, mask),
    )


def test_classifier_separates_hand_built_static_and_moving_tracks():
    rng = np.random.default_rng(0)

    def make(n):
        tracks = [
            _track(int(rng.integers(5, 60)), 0.0, 0.15, rng) for _ in range(n)
        ]  # parked, detector jitter
        tracks += [
            _track(int(rng.integers(5, 60)), float(rng.uniform(0.3, 3.0)), 0.15, rng) for _ in range(n)
        ]
        b = collate(tracks, [[np.zeros((0, 4), np.float32)] * len(t) for t in tracks])
        return b, torch.tensor([0.0] * n + [1.0] * n)

    (train, y), (test, y_test) = make(40), make(20)
    clf = MotionClassifier()
    opt = torch.optim.Adam(clf.parameters(), lr=0.05)
    for _ in range(300):
        loss = torch.nn.functional.binary_cross_entropy_with_logits(clf(train.boxes, train.mask), y)
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        accuracy = ((clf(test.boxes, test.mask) > 0).float() == y_test).float().mean()
    assert accuracy >= 0.95


def test_sample_per_frame_caps_each_frame():
    slot = torch.tensor([0] * 7 + [3] * 2 + [5] * 10)
    keep = sample_per_frame(slot, 4)
    assert torch.bincount(slot[keep], minlength=6).tolist() == [4, 0, 0, 2, 0, 4]
    assert keep.tolist() == [
        0,
        1,
        2,
        3,
        7,
        8,
        9,
        10,
        11,
        12,
    ]  # without a generator: the first points, in order
    random = sample_per_frame(slot, 4, torch.Generator().manual_seed(0))
    assert torch.bincount(slot[random], minlength=6).tolist() == [4, 0, 0, 2, 0, 4]


def test_even_points_see_the_whole_of_a_dense_frame_and_the_named_configs_use_them():
    from labelformer_core.refinement.methods import refiner_config

    rng = np.random.default_rng(3)
    init, pts, _ = synthetic_track(4, rng)
    pts = [p[np.argsort(p[:, 0])] for p in pts]  # stored in one sweep order: front to back
    batch = collate([init], [pts])
    first, even = (
        ThreeDAL(dataclasses.replace(CFG, max_points_per_frame=10, even_points=e)).eval()
        for e in (False, True)
    )
    torch.manual_seed(0)
    for p in first.parameters():  # the heads start at zero: random weights, so points show in the boxes
        p.data.normal_(0, 0.1)
    even.load_state_dict(first.state_dict())
    with torch.no_grad():
        assert not torch.allclose(first(batch, branch="dynamic").boxes, even(batch, branch="dynamic").boxes)
        dense = dataclasses.replace(CFG, max_points_per_frame=10_000, even_points=True)
        all_points = ThreeDAL(dense).eval()
        all_points.load_state_dict(first.state_dict())
        uncapped = ThreeDAL(dataclasses.replace(dense, even_points=False)).eval()
        uncapped.load_state_dict(first.state_dict())
        torch.testing.assert_close(
            all_points(batch).boxes, uncapped(batch).boxes
        )  # nothing to drop: the same
    assert refiner_config("3dal", "cpu").even_points and refiner_config("3dal", "paper").even_points
    assert not ThreeDALConfig().even_points  # a checkpoint's config stored before the field: its first points


def test_routing_and_batching():
    torch.manual_seed(0)
    model = ThreeDAL(CFG).eval()
    for p in model.parameters():
        p.data.normal_(0, 0.1)
    rng = np.random.default_rng(1)
    tracks = [synthetic_track(m, rng) for m in (12, 3, 7)]
    batch = collate([t[0] for t in tracks], [t[1] for t in tracks])
    with torch.no_grad():
        static = model(batch, branch="static").boxes
        for i, (init, _, _) in enumerate(tracks):  # one box for the whole track: the same size and heading
            assert torch.allclose(static[i, : len(init), 3], static[i, 0, 3])
            assert torch.allclose(static[i, : len(init), 6], static[i, 0, 6])
        together = model(batch).boxes
        for i, (init, pts, _) in enumerate(tracks):
            torch.testing.assert_close(
                together[i, : len(init)], model(collate([init], [pts])).boxes[0], atol=1e-5, rtol=0
            )
        highway = ThreeDAL(dataclasses.replace(CFG, dynamic_only=True))
        assert bool(highway.is_dynamic(batch, batch.boxes).all())


def test_dynamic_branch_gradients_stay_finite_when_a_short_track_shares_a_long_batch():
    """Padded frames more than half a box window past a short track's end see no box at all: the
    branch must give them a finite feature, or the weight gradients turn NaN (seen in training)."""
    torch.manual_seed(0)
    model = ThreeDAL(dataclasses.replace(CFG, dynamic_only=True))
    rng = np.random.default_rng(2)
    tracks = [synthetic_track(m, rng) for m in (1, 12)]  # 12 > 1 + box_window // 2
    batch = collate([t[0] for t in tracks], [t[1] for t in tracks], [t[2] for t in tracks])
    loss = refinement_loss(model(batch, branch="dynamic"), batch.gt_boxes, batch.mask, 0.1)
    loss.backward()
    assert torch.isfinite(loss)
    assert all(torch.isfinite(p.grad).all() for p in model.dynamic.parameters() if p.grad is not None)
