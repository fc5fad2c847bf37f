import dataclasses
import io
import math

import numpy as np
import pytest
import torch

from labelformer_core.geometry.iou import bev_iou_pairs
from labelformer_core.refinement import point_encoder
from labelformer_core.refinement.batch import collate
from labelformer_core.refinement.labelformer import (
    CPU,
    LabelFormer,
    Refinement,
    box_motion,
    flip_vote,
    pool_static_points,
    refinement_loss,
    stays_put,
)
from labelformer_core.refinement.methods import build_refiner, model_config_dict
from labelformer_core.refinement.point_encoder import (
    PointEncoder,
    PointEncoderConfig,
    centre_conv_feature,
    centre_feature,
)

TINY = dataclasses.replace(
    CPU,
    d_model=32,
    n_blocks=2,
    ffn_dim=64,
    points=PointEncoderConfig(
        voxel_m=0.4,
        stem_channels=(8, 8, 8),
        stage_blocks=(1, 1, 1),
        stage_channels=(16, 16, 16),
        fpn_channels=16,
    ),
)


def synthetic_track(m: int, rng: np.random.Generator, noise: float = 0.3):
    """A car driving along x: ground truth, a noisy initialisation, and points on the two visible sides."""
    gt = np.zeros((m, 7))
    gt[:, 0] = np.linspace(-0.5 * m, 0.5 * m, m)
    gt[:, 3:6] = (4.6, 1.9, 1.5)
    gt[:, 2] = 0.75
    init = gt.copy()
    init[:, :2] += rng.normal(0, noise, (m, 2))
    init[:, 3] += rng.normal(0, 0.3)
    init[:, 6] += rng.normal(0, 0.05, m)
    points = []
    for b in gt:
        n = 150
        along = rng.uniform(-b[3] / 2, b[3] / 2, n)
        side = np.c_[b[0] + along, np.full(n, b[1] + b[4] / 2), rng.uniform(0, b[5], n)]
        back = np.c_[
            np.full(n // 2, b[0] - b[3] / 2),
            b[1] + rng.uniform(-b[4] / 2, b[4] / 2, n // 2),
            rng.uniform(0, b[5], n // 2),
        ]
        xyz = np.r_[side, back]
        points.append(np.c_[xyz, np.zeros(len(xyz))].astype(np.float32))
    return init, points, gt


def test_padding_invariance_batch_equals_each_track_alone():
    torch.manual_seed(0)
    model = LabelFormer(TINY).eval()
    for p in model.parameters():  # the heads start at zero: make every path matter
        p.data.normal_(0, 0.1)
    rng = np.random.default_rng(0)
    tracks = [synthetic_track(m, rng) for m in (9, 1, 4, 17)]
    with torch.no_grad():
        together = model(collate([t[0] for t in tracks], [t[1] for t in tracks])).boxes
        for i, (init, pts, _) in enumerate(tracks):
            alone = model(collate([init], [pts])).boxes[0]
            torch.testing.assert_close(together[i, : len(init)], alone, atol=1e-5, rtol=0)
            assert not torch.allclose(alone, torch.as_tensor(init, dtype=torch.float32), atol=1e-3)


def test_flip_vote_turns_the_minority():
    yaw = torch.tensor([[0.1, math.pi - 0.1, 0.0, -0.05, 0.0]])
    mask = torch.tensor([[True, True, True, True, False]])
    out = flip_vote(yaw, mask)
    torch.testing.assert_close(out[0, :4], torch.tensor([0.1, -0.1, 0.0, -0.05]))
    # the middle frame is the odd one out: the majority still wins
    yaw = torch.tensor([[math.pi, math.pi + 0.1, 0.0, math.pi - 0.1]])
    out = flip_vote(yaw, torch.ones(1, 4, dtype=torch.bool))
    assert (torch.cos(out - math.pi) > 0.99).all()


def test_loss_on_hand_built_boxes():
    gt = torch.tensor([[[0.0, 0.0, 0.0, 4.0, 2.0, 1.5, 0.0]]])
    mask = torch.ones(1, 1, dtype=torch.bool)
    assert float(refinement_loss(Refinement(gt.clone(), gt), gt, mask)) == pytest.approx(0.0, abs=1e-6)
    shifted = gt.clone()
    shifted[..., 0] = 1.0
    # lambda * smoothL1(1) = 0.1 * 0.5; IoU of 4x2 boxes 1 m apart = 6 / 10 -> 1 - IoU = 0.4
    assert float(refinement_loss(Refinement(shifted, gt), gt, mask)) == pytest.approx(0.45, abs=1e-6)
    turned = gt.clone()
    turned[..., 6] = (
        math.pi / 2
    )  # sin 2yaw 0 -> 0, cos 2yaw 1 -> -1: smoothL1(2) = 1.5; IoU 4x2 vs 4x2 axis-aligned unchanged
    assert float(refinement_loss(Refinement(turned, gt), gt, mask)) == pytest.approx(1.5, abs=1e-6)
    nan_gt = torch.full_like(gt, float("nan"))  # no ground truth: no loss, no NaN
    assert float(refinement_loss(Refinement(shifted, gt), nan_gt, mask)) == 0.0


def test_centre_feature_reads_the_exact_centre():
    fmap = torch.arange(4 * 6, dtype=torch.float32).view(1, 1, 4, 6)
    assert float(centre_feature(fmap)[0, 0]) == pytest.approx((8 + 9 + 14 + 15) / 4)
    assert float(centre_feature(torch.arange(9.0).view(1, 1, 3, 3))[0, 0]) == 4.0


def test_sparse_first_conv_equals_the_dense_conv_of_the_bev_map():
    torch.manual_seed(0)
    enc = PointEncoder(CPU.points)
    n_frames = 3  # frame 1 has no points at all
    points = torch.rand(400, 4) * torch.tensor([24.0, 8.0, 3.2, 1.0]) - torch.tensor([12.0, 4.0, 0.2, 0.0])
    frame = torch.randint(0, 2, (400,)) * 2
    points[:5, :2] = torch.tensor(
        [[-12.0, -4.0], [11.99, 3.99], [-11.9, 3.9], [11.9, -3.9], [0.0, 0.0]]
    )  # edges
    dense = enc.stem[0][0](enc.bev(points, frame, n_frames))
    sparse = enc.first_conv(*enc.pillars(points, frame, n_frames), n_frames)
    assert sparse.shape == dense.shape and float(dense[1].abs().max()) == 0.0
    torch.testing.assert_close(sparse, dense, atol=1e-5, rtol=1e-5)


def test_frame_chunked_cnn_equals_one_pass_over_all_frames(monkeypatch):
    """At inference on CPU the BEV CNN runs over the frames in chunks (and channels-last, as
    ``load_refiner`` returns it): the same per-frame features as one pass, frames in order."""
    torch.manual_seed(0)
    enc = PointEncoder(TINY.points).eval()
    n_frames = 11
    points = torch.rand(900, 4) * torch.tensor([6.0, 3.0, 2.0, 1.0]) - torch.tensor([3.0, 1.5, 0.0, 0.0])
    frame = torch.randint(0, 8, (900,))  # frames 8-10 have no points: the last chunk has no pillars
    with torch.no_grad():
        monkeypatch.setattr(point_encoder, "CPU_CHUNK_FRAMES", n_frames)
        whole = enc(points, frame, n_frames)
        monkeypatch.setattr(point_encoder, "CPU_CHUNK_FRAMES", 4)  # chunks of 4, 4, 3 frames
        chunked = enc(points, frame, n_frames)
        chunked_cl = enc.to(memory_format=torch.channels_last)(points, frame, n_frames)
    assert whole.shape == (n_frames, TINY.points.fpn_channels)
    torch.testing.assert_close(chunked, whole, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(chunked_cl, whole, atol=1e-5, rtol=1e-5)
    assert not torch.equal(whole[0], whole[-1])  # frames are not all alike, so order is checked


@pytest.mark.parametrize("hw", [(30, 10), (15, 5), (6, 4), (2, 1), (1, 1)])
def test_centre_conv_equals_the_full_conv_read_at_the_centre(hw):
    torch.manual_seed(0)
    conv = torch.nn.Conv2d(5, 7, 3, 1, 1)
    fmap = torch.randn(4, 5, *hw)
    torch.testing.assert_close(
        centre_conv_feature(conv, fmap), centre_feature(conv(fmap)), atol=1e-5, rtol=1e-5
    )


def test_tiny_overfit_loss_falls_iou_rises():
    torch.manual_seed(0)
    rng = np.random.default_rng(1)
    tracks = [synthetic_track(m, rng) for m in (12, 8, 15, 10)]
    batch = collate([t[0] for t in tracks], [t[1] for t in tracks], [t[2] for t in tracks])
    model = LabelFormer(dataclasses.replace(TINY, dropout=0.0))
    opt = torch.optim.AdamW(model.parameters(), lr=2e-3)
    losses = []
    for _ in range(80):
        loss = refinement_loss(model(batch), batch.gt_boxes, batch.mask)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert np.mean(losses[-5:]) < 0.5 * losses[0]
    cols = [0, 1, 3, 4, 6]
    m = batch.mask.numpy()
    with torch.no_grad():
        refined = model.eval()(batch).boxes.numpy()[m][:, cols]
    init, gt = batch.boxes.numpy()[m][:, cols], batch.gt_boxes.numpy()[m][:, cols]
    assert bev_iou_pairs(refined, gt).mean() > bev_iou_pairs(init, gt).mean() + 0.1


def test_checkpoint_round_trip_weights_only():
    model = LabelFormer(TINY).eval()
    buf = io.BytesIO()
    torch.save({"model": model.state_dict(), "config": model_config_dict(model)}, buf)
    buf.seek(0)
    state = torch.load(buf, weights_only=True)
    again = build_refiner(state["config"])
    again.load_state_dict(state["model"])
    assert again.cfg == model.cfg
    rng = np.random.default_rng(2)
    init, pts, _ = synthetic_track(5, rng)
    with torch.no_grad():
        torch.testing.assert_close(
            model(collate([init], [pts])).boxes, again.eval()(collate([init], [pts])).boxes
        )


@pytest.mark.parametrize(
    "variant",
    [
        dict(use_points=False),
        dict(use_boxes=False),
        dict(mixer="mlp"),
        dict(positions="absolute"),
        dict(window=5, motion_frames=()),
        dict(motion_frames=(1, 3)),
        dict(motion_frames=()),
    ],
)
def test_ablation_variants_run(variant):
    model = LabelFormer(dataclasses.replace(TINY, **variant)).eval()
    rng = np.random.default_rng(3)
    init, pts, _ = synthetic_track(6, rng)
    with torch.no_grad():
        out = model(collate([init], [pts])).boxes
    assert out.shape == (1, 6, 7) and torch.isfinite(out).all()


def test_track_with_no_points_and_bad_config():
    model = LabelFormer(TINY).eval()
    init = np.zeros((3, 7))
    init[:, 3:6] = (4.0, 2.0, 1.5)
    with torch.no_grad():
        out = model(collate([init], [[np.zeros((0, 4), np.float32)] * 3])).boxes
    assert torch.isfinite(out).all()
    with pytest.raises(ValueError, match="n_heads"):
        dataclasses.replace(TINY, n_heads=5)


def test_windowed_ablation_sees_only_its_window():
    """With window 3, a frame's output depends on frames i-1..i+1 only; padding still does not matter."""
    torch.manual_seed(0)
    model = LabelFormer(dataclasses.replace(TINY, window=3, motion_frames=())).eval()
    for p in model.parameters():
        p.data.normal_(0, 0.1)
    rng = np.random.default_rng(4)
    init, pts, _ = synthetic_track(8, rng)
    with torch.no_grad():
        base = model(collate([init], [pts])).boxes[0]
        moved = init.copy()
        moved[7, 0] += 3.0  # the last frame only
        out = model(collate([moved], [pts])).boxes[0]
        torch.testing.assert_close(out[:6], base[:6])  # frames 0..5 never see frame 7
        assert not torch.allclose(out[6], base[6])
        other, _, _ = synthetic_track(3, rng)
        batched = model(collate([init, other], [pts, [p[:10] for p in pts[:3]]])).boxes[0]
        torch.testing.assert_close(batched, base, atol=1e-5, rtol=0)


def test_static_rule_on_padded_tracks_by_hand():
    xy = torch.zeros(3, 12, 2)
    xy[1, :, 0] = torch.arange(12.0)  # 1 m per frame: 7 m from the first 5 frames' mean to the last 5's
    xy[2, :3, 0] = torch.tensor([0.0, 1.0, 2.0])  # 3 frames: both ends are all 3 frames, 0 m
    xy[2, 3:] = 99.0  # padding never counts
    mask = torch.ones(3, 12, dtype=torch.bool)
    mask[2, 3:] = False
    assert stays_put(xy, mask, 2.0, 5).tolist() == [True, False, True]
    assert stays_put(xy, mask, 8.0, 5).tolist() == [True, True, True]


def test_pool_static_points_gives_each_frame_its_neighbours_retimed():
    # track 0 parked: 3 frames at t = -0.1, 0, 0.1 s, frame 1 with two points; track 1 moves 10 m a frame
    boxes = torch.zeros(2, 6, 7)
    boxes[..., 3:6] = torch.tensor([4.0, 2.0, 1.5])
    boxes[1, :, 0] = 10.0 * torch.arange(6.0)
    mask = torch.ones(2, 6, dtype=torch.bool)
    mask[0, 3:] = False
    points = torch.tensor(
        [[0.0, 0, 0, -0.1], [1.0, 0, 0, 0.0], [1.5, 0, 0, 0.0], [2.0, 0, 0, 0.1], [5.0, 0, 0, 0.0]]
    )
    slot = torch.tensor([0, 1, 1, 2, 8])  # b * T + t
    out, out_slot = pool_static_points(points, slot, boxes, mask, half_window=1, max_points=10)
    got = sorted((int(s), float(p[0]), round(float(p[3]), 6)) for p, s in zip(out, out_slot))
    assert got == [
        (0, 0.0, -0.1), (0, 1.0, -0.1), (0, 1.5, -0.1),  # frame 0: its own point and frame 1's, at its time
        (1, 0.0, 0.0), (1, 1.0, 0.0), (1, 1.5, 0.0), (1, 2.0, 0.0),
        (2, 1.0, 0.1), (2, 1.5, 0.1), (2, 2.0, 0.1),  # never into the padded slot 3
        (8, 5.0, 0.0),  # the moving track's point stays alone
    ]  # fmt: skip
    # at most 3 points a frame: each of the 3 frames of a window gives 1 (frame 1 the first of its 2)
    out, out_slot = pool_static_points(points, slot, boxes, mask, half_window=1, max_points=3)
    got = sorted((int(s), float(p[0])) for p, s in zip(out, out_slot))
    assert got == [(0, 0.0), (0, 1.0), (1, 0.0), (1, 1.0), (1, 2.0), (2, 1.0), (2, 2.0), (8, 5.0)]


def test_static_points_window_keeps_padding_invariance_and_changes_only_static_tracks():
    torch.manual_seed(0)
    plain = LabelFormer(TINY).eval()
    for p in plain.parameters():
        p.data.normal_(0, 0.1)
    pooled = LabelFormer(dataclasses.replace(TINY, static_points_window=2)).eval()
    pooled.load_state_dict(plain.state_dict())
    rng = np.random.default_rng(5)
    moving = synthetic_track(9, rng)
    parked_init, parked_pts, _ = synthetic_track(6, rng)
    parked_init[:, :2] = parked_init[0, :2]  # the first stage's one box of a parked car
    with torch.no_grad():
        together = pooled(collate([moving[0], parked_init], [moving[1], parked_pts])).boxes
        torch.testing.assert_close(together[1, :6], pooled(collate([parked_init], [parked_pts])).boxes[0])
        torch.testing.assert_close(together[0], plain(collate([moving[0]], [moving[1]])).boxes[0])
        assert not torch.allclose(together[1, :6], plain(collate([parked_init], [parked_pts])).boxes[0])
    with pytest.raises(ValueError, match="static_points_window"):
        dataclasses.replace(TINY, static_points_window=-1)


def test_box_motion_by_hand():
    """A box heading +y (yaw = pi/2) that moves +1 m in x a frame (10 m/s): along 0, across -10 m/s
    (to its right), at the ends too, where the gap is clamped; a one-frame track and padding give 0."""
    boxes = torch.zeros(2, 4, 7)
    boxes[0, :, 0] = torch.arange(4.0)
    boxes[0, :, 6] = math.pi / 2
    boxes[1, 0, 6] = 0.3
    mask = torch.tensor([[True] * 4, [True, False, False, False]])
    v = box_motion(boxes, mask, (1, 5))  # (2, 4, 4)
    torch.testing.assert_close(v[0, :, [0, 2]], torch.zeros(4, 2), atol=1e-5, rtol=0)
    torch.testing.assert_close(v[0, :, [1, 3]], torch.full((4, 2), -10.0))
    assert (v[1] == 0).all()


def test_motion_frames_keep_padding_invariance_and_round_trip():
    torch.manual_seed(0)
    cfg = dataclasses.replace(TINY, motion_frames=(2, 5))
    model = LabelFormer(cfg).eval()
    for p in model.parameters():
        p.data.normal_(0, 0.1)
    rng = np.random.default_rng(6)
    long_track, short_track = synthetic_track(9, rng), synthetic_track(4, rng)
    with torch.no_grad():
        together = model(collate([long_track[0], short_track[0]], [long_track[1], short_track[1]])).boxes
        alone = model(collate([short_track[0]], [short_track[1]])).boxes
        torch.testing.assert_close(together[1, :4], alone[0])
    again = build_refiner(model_config_dict(model))
    assert again.cfg == cfg and again.box_encoder.in_features == 9
    with pytest.raises(ValueError, match="motion_frames"):
        dataclasses.replace(TINY, motion_frames=(0,))
    with pytest.raises(ValueError, match="window 5"):
        dataclasses.replace(TINY, window=5, motion_frames=(2,))
