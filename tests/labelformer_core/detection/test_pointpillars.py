"""Detector: shapes, multi-frame inputs, targets, checkpoint round trip, overfitting one tiny scene."""

import dataclasses

import numpy as np
import pytest
import torch

from labelformer_core.detection.inputs import (
    SweepCache,
    detection_loss,
    make_targets,
    multi_frame_points,
    vehicle_boxes,
)
from labelformer_core.detection.pointpillars import (
    EVAL_CHUNK_POINTS,
    WEAK,
    PointPillars,
    config_from_dict,
    config_to_dict,
    crop_to_roi,
    decode,
    decode_yaw,
    ground_shift,
    pillar_cells,
)
from labelformer_core.geometry.iou import bev_iou_matrix
from labelformer_core.io import AV2Log
from labelformer_core.sim import simulate_snippet

SMALL = dataclasses.replace(WEAK, roi_x_m=(-30.0, 30.0), roi_y_m=(-20.0, 20.0))


@pytest.fixture(scope="module")
def tiny_log(tmp_path_factory):
    root = str(tmp_path_factory.mktemp("det"))
    simulate_snippet(root, "tiny", 3, duration_s=1.0)
    return AV2Log.open(root, "tiny")


def test_shapes_and_batching():
    model = PointPillars(SMALL).eval()
    pts = torch.cat(
        [
            torch.rand(500, 5) * torch.tensor([50.0, 30.0, 2.0, 1.0, 0.0])
            - torch.tensor([25.0, 15.0, 0.0, 0.0, 0.0])
        ]
        * 2
    )
    idx = torch.cat([torch.zeros(500, dtype=torch.long), torch.ones(500, dtype=torch.long)])
    heat, reg = model(pts, idx, 2)
    h, w = SMALL.grid_hw
    assert heat.shape == (2, 1, h // 2, w // 2) and reg.shape == (2, SMALL.head_channels, h // 2, w // 2)
    torch.testing.assert_close(heat[0], heat[1])  # the same points in both batch items
    out = decode(heat, reg, SMALL)
    assert len(out) == 2 and out[0][0].shape[1] == 7
    empty_heat, _ = model(torch.zeros(0, 5), torch.zeros(0, dtype=torch.long), 1)  # no points at all
    assert torch.isfinite(empty_heat).all()


def test_multi_frame_inputs_are_ego_compensated(tiny_log):
    cache = SweepCache(tiny_log)
    pts = multi_frame_points(cache, 5, SMALL).numpy()
    dts = np.unique(np.round(pts[:, 4], 2))
    np.testing.assert_allclose(dts, np.round(np.arange(-4, 5) * 0.1, 2), atol=0.011)
    # static structure lines up across frames: the ground height agrees within a few cm
    near = np.hypot(pts[:, 0], pts[:, 1]) < 15
    z_cur = np.median(pts[near & (pts[:, 4] == 0) & (pts[:, 2] < 0)][:, 2])
    z_past = np.median(pts[near & (pts[:, 4] < -0.35) & (pts[:, 2] < 0)][:, 2])
    assert abs(z_cur - z_past) < 0.05
    # past frames are strided: fewer points per context sweep than in the current one
    assert (pts[:, 4] == 0).sum() > (np.abs(pts[:, 4] + 0.1) < 0.01).sum()


def test_targets_by_hand():
    cfg = SMALL
    box = np.array([[1.0, 2.0, 0.5, 4.0, 2.0, 1.5, np.pi / 2]])
    t = make_targets(box, cfg)
    cell = cfg.pillar_m * 2
    cx, cy = int((1.0 + 30.0) / cell), int((2.0 + 20.0) / cell)
    assert t.heatmap[0, cy, cx] == 1.0 and t.mask.sum() == 1
    np.testing.assert_allclose(
        t.regression[:, cy, cx].numpy(),
        # axis (sin 2 yaw, cos 2 yaw) = (0, -1); heading: sin yaw > 0 (cos yaw = 6e-17 > 0, weighed ~0)
        [31.0 / cell - cx, 22.0 / cell - cy, 0.5, np.log(4), np.log(2), np.log(1.5), 0.0, -1.0, 1.0, 1.0],
        atol=1e-6,
    )
    assert make_targets(np.zeros((0, 7)), cfg).mask.sum() == 0
    legacy = dataclasses.replace(cfg, yaw_head="sincos")  # checkpoints made before the axis head
    np.testing.assert_allclose(
        make_targets(box, legacy).regression[6:, cy, cx].numpy(), [1.0, 0.0], atol=1e-6
    )


@pytest.mark.parametrize("yaw_deg", [0, 30, 89.9, 90, 91, 135, 180, -179, -90, -45, -120])
def test_yaw_targets_decode_back_over_the_full_circle(yaw_deg):
    yaw = np.radians(yaw_deg)
    t = make_targets(np.array([[10.0, 0.3, 0.0, 4.5, 2.0, 1.6, yaw]]), SMALL)
    r = t.regression[:, t.mask[0] > 0].clone()  # (10, 1)
    r[8:] = (2 * r[8:] - 1) * 5.0  # confident logits of the direction targets
    got = float(decode_yaw(r, SMALL)[0])
    assert abs(np.angle(np.exp(1j * (got - yaw)))) < 1e-5 and -np.pi <= got <= np.pi


def test_config_and_checkpoint_roundtrip(tmp_path):
    model = PointPillars(SMALL)
    torch.save({"model": model.state_dict(), "config": config_to_dict(SMALL)}, tmp_path / "d.pt")
    state = torch.load(tmp_path / "d.pt", weights_only=True)
    assert config_from_dict(state["config"]) == SMALL
    PointPillars(config_from_dict(state["config"])).load_state_dict(state["model"])


def test_overfits_one_tiny_scene(tiny_log):
    torch.manual_seed(0)
    cache = SweepCache(tiny_log)
    pts = multi_frame_points(cache, 5, SMALL)
    gt = vehicle_boxes(tiny_log.annotations(), int(tiny_log.lidar_timestamps_ns[5]), SMALL)
    assert len(gt) >= 5
    targets = make_targets(gt, SMALL)
    model = PointPillars(SMALL)
    opt = torch.optim.AdamW(model.parameters(), 3e-3)
    idx = torch.zeros(len(pts), dtype=torch.long)
    losses = []
    for _ in range(50):
        heat, reg = model(pts, idx, 1)
        loss, _ = detection_loss(heat, reg, [targets])
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss))
    assert losses[-1] < 0.2 * losses[0]
    model.eval()
    with torch.no_grad():
        boxes, scores = decode(*model(pts, idx, 1), SMALL)[0]
    iou = bev_iou_matrix(gt[:, [0, 1, 3, 4, 6]], boxes[:, [0, 1, 3, 4, 6]])
    assert (iou.max(axis=1) > 0.5).mean() >= 0.8


def test_points_outside_the_grid_are_ignored():
    model = PointPillars(SMALL).eval()
    pts = torch.tensor(
        [
            [0.0, 0.0, 0.5, 0.5, 0.0],
            [30.0, 20.0, 0.5, 0.5, 0.0],
            [-31.0, 0.0, 0.5, 0.5, 0.0],
            [0.0, -20.0, 0.5, 0.5, 0.0],
        ]
    )
    bev, _ = model.pfn(pts, torch.zeros(4, dtype=torch.long), 1)
    h, w = SMALL.grid_hw
    assert bev.shape == (1, SMALL.pillar_channels, h, w)
    assert int((bev.abs().sum(1) > 0).sum()) <= 2  # (0, 0) and (0, -20) fall inside; the others are dropped


def _randomise_batchnorm(model: torch.nn.Module) -> None:
    g = torch.Generator().manual_seed(0)
    for m in model.modules():
        if isinstance(m, (torch.nn.BatchNorm1d, torch.nn.BatchNorm2d)):
            m.running_mean.copy_(torch.randn(m.num_features, generator=g))
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.weight.data.copy_(torch.randn(m.num_features, generator=g))  # negative scales too
            m.bias.data.copy_(torch.randn(m.num_features, generator=g))


@pytest.mark.parametrize("frozen", [False, True])
@pytest.mark.parametrize("n_points", [3000, 2 * EVAL_CHUNK_POINTS + 17])  # one chunk; three, the last short
def test_eval_pillar_features_match_the_per_point_formula(n_points, frozen):
    """The eval path (BN folded, pillar-centre terms per cell, points in chunks; the terms precomputed
    when frozen) equals ReLU(BN(Linear([p, |dt|, p_xy - c]))) maxed per pillar (heights as they are)."""
    model = PointPillars(dataclasses.replace(SMALL, ground_window_m=0.0))
    _randomise_batchnorm(model)
    pfn = model.pfn.eval()
    if frozen:
        pfn.freeze()
    g = torch.Generator().manual_seed(1)
    pts = torch.rand(n_points, 5, generator=g) * torch.tensor([50.0, 30.0, 3.0, 1.0, 0.4]) - torch.tensor(
        [25.0, 15.0, 1.0, 0.0, 0.2]
    )
    idx = torch.randint(0, 2, (n_points,), generator=g)
    h, w = SMALL.grid_hw
    ix = torch.floor((pts[:, 0] - SMALL.roi_x_m[0]) / SMALL.pillar_m).long()
    iy = torch.floor((pts[:, 1] - SMALL.roi_y_m[0]) / SMALL.pillar_m).long()
    cx = SMALL.roi_x_m[0] + (ix + 0.5) * SMALL.pillar_m
    cy = SMALL.roi_y_m[0] + (iy + 0.5) * SMALL.pillar_m
    feats = torch.cat([pts, pts[:, 4:5].abs(), (pts[:, 0] - cx)[:, None], (pts[:, 1] - cy)[:, None]], dim=1)
    with torch.no_grad():
        f = torch.relu(pfn.norm(pfn.linear(feats)))
        ref = torch.zeros(2 * h * w, f.shape[1])
        ref.scatter_reduce_(0, ((idx * h + iy) * w + ix)[:, None].expand_as(f), f, reduce="amax")
        ref = ref.view(2, h, w, -1).permute(0, 3, 1, 2)
        bev, shift = pfn(pts, idx, 2)
        assert shift is None
        torch.testing.assert_close(bev, ref, atol=1e-5, rtol=1e-5)


def test_fused_model_matches_the_unfused_one():
    model = PointPillars(SMALL)
    _randomise_batchnorm(model)
    model.eval()
    fused = model.fused()
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
    pts = torch.rand(2000, 5) * torch.tensor([50.0, 30.0, 2.0, 1.0, 0.0]) - torch.tensor(
        [25.0, 15.0, 0.0, 0.0, 0.0]
    )
    with torch.no_grad():
        a, b = (
            model(pts, torch.zeros(2000, dtype=torch.long), 1),
            fused(pts, torch.zeros(2000, dtype=torch.long), 1),
        )
    torch.testing.assert_close(a[0], b[0], atol=1e-4, rtol=1e-4)
    torch.testing.assert_close(a[1], b[1], atol=1e-4, rtol=1e-4)


def test_crop_to_roi_keeps_the_region_in_order_and_its_bounds():
    # SMALL: x in [-30, 30), y in [-20, 20), z in [-2, 4]; the far x and y edges are open (strictly
    # inside the grid), the z bounds closed
    pts = np.array(
        [
            [0.0, 0.0, 0.0, 0.1, 0.0],  # kept
            [-30.0, -20.0, -2.0, 0.2, 0.0],  # every lower bound: kept
            [30.0, 0.0, 0.0, 0.3, 0.0],  # x at the open upper edge: dropped
            [29.99, 19.99, 4.0, 0.4, 0.0],  # just inside, z at its closed top: kept
            [0.0, 20.0, 0.0, 0.5, 0.0],  # y at the open edge: dropped
            [0.0, 0.0, 4.01, 0.6, 0.0],  # above the region: dropped
            [-30.01, 0.0, 0.0, 0.7, 0.0],  # behind it: dropped
        ],
        dtype=np.float32,
    )
    got = crop_to_roi(pts, SMALL)
    assert got.dtype == torch.float32
    np.testing.assert_array_equal(got.numpy(), pts[[0, 1, 3]])
    assert crop_to_roi(np.zeros((0, 5), np.float32), SMALL).shape == (0, 5)


# ground-relative heights: a 16 x 16 grid of 0.5 m pillars
GROUND = dataclasses.replace(WEAK, roi_x_m=(-4.0, 4.0), roi_y_m=(-4.0, 4.0), ground_window_m=1.5)


def _pillar_centres(cfg, z_of_x):
    """(P, 5) one point at each pillar centre, z = z_of_x(x)."""
    h, w = cfg.grid_hw
    x = cfg.roi_x_m[0] + (np.arange(w) + 0.5) * cfg.pillar_m
    y = cfg.roi_y_m[0] + (np.arange(h) + 0.5) * cfg.pillar_m
    gx, gy = np.meshgrid(x, y)
    pts = np.zeros((gx.size, 5), dtype=np.float32)
    pts[:, 0], pts[:, 1] = gx.ravel(), gy.ravel()
    pts[:, 2] = z_of_x(pts[:, 0])
    return torch.from_numpy(pts)


def _shift(pts, cfg):
    pts, _, _, _, cell = pillar_cells(pts, torch.zeros(len(pts), dtype=torch.long), cfg)
    grid, per_point = ground_shift(pts[:, 2].contiguous(), cell, 1, cfg)
    np.testing.assert_array_equal(per_point.numpy(), grid.reshape(-1)[cell].numpy())
    return grid[0, 0].numpy()  # (H, W)


def test_ground_shift_by_hand_keeps_a_step_and_ignores_a_stray_low_return():
    # level ground (the ego's, -0.37 m) for x < 0, a terrace 1 m higher for x > 0
    pts = _pillar_centres(GROUND, lambda x: np.where(x < 0, -0.37, 0.63))
    want = np.where(np.arange(16) < 8, 0.0, 1.0)[None, :].repeat(16, axis=0)
    np.testing.assert_allclose(_shift(pts, GROUND), want, atol=1e-6)
    stray = torch.tensor([[2.25, 1.25, -3.0, 0.0, 0.0]])  # one return 3.6 m below the terrace
    np.testing.assert_allclose(_shift(torch.cat([pts, stray]), GROUND), want, atol=1e-6)


def test_ground_shift_reaches_past_a_car_to_the_ground_beside_it():
    cfg = dataclasses.replace(GROUND, ground_window_m=5.5)
    ground = _pillar_centres(cfg, lambda x: np.full_like(x, 0.63))
    footprint = (ground[:, 0].abs() < 2.3) & (ground[:, 1].abs() < 1.0)  # the car hides the ground under it
    body = ground[footprint].clone()
    body[:, 2] = 0.93  # its lowest returns, 0.3 m above the ground
    roof = body.clone()
    roof[:, 2] = 2.13
    shift = _shift(torch.cat([ground[~footprint], body, roof]), cfg)
    np.testing.assert_allclose(shift, 1.0, atol=1e-6)


def test_ground_shift_is_zero_without_points_and_clamped():
    cfg = dataclasses.replace(GROUND, roi_x_m=(-10.0, 10.0))
    pts = torch.tensor([[-8.25, 0.25, 9.0, 0.0, 0.0]])  # a plateau far above: clamped
    shift = _shift(pts, cfg)
    assert shift[8, 3] == pytest.approx(cfg.ground_max_shift_m)
    assert shift[8, 30] == 0.0  # no return within the window
    with pytest.raises(ValueError, match="ground_window_m"):
        dataclasses.replace(WEAK, ground_window_m=-1.0)


@pytest.mark.parametrize("train", [False, True])
def test_ground_relative_detector_is_invariant_to_raising_the_scene(train):
    """With a window over the whole grid, the scene 0.7 m higher: the same heatmap and boxes, z + 0.7."""
    torch.manual_seed(0)
    cfg = dataclasses.replace(GROUND, ground_window_m=20.0)
    model = PointPillars(cfg).train(train)
    pts = torch.rand(800, 5) * torch.tensor([8.0, 8.0, 2.0, 1.0, 0.0]) - torch.tensor(
        [4.0, 4.0, 0.4, 0.0, 0.0]
    )
    raised = pts + torch.tensor([0.0, 0.0, 0.7, 0.0, 0.0])
    idx = torch.zeros(len(pts), dtype=torch.long)
    heat, reg = model(pts, idx, 1)
    heat2, reg2 = model(raised, idx, 1)
    torch.testing.assert_close(heat2, heat)
    torch.testing.assert_close(reg2[:, 2], reg[:, 2] + 0.7)
    torch.testing.assert_close(reg2[:, 3:], reg[:, 3:])
    if not train:
        fused_heat, fused_reg = model.fused()(raised, idx, 1)
        torch.testing.assert_close(fused_heat, heat2, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(fused_reg, reg2, rtol=1e-4, atol=1e-4)
