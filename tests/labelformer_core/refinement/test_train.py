"""Refiner training stages: which module learns in which stage, the 3DAL classifier fit, resume by stage."""

import dataclasses

import numpy as np
import pytest
import torch

from labelformer_core.assets import shipped_models_dir
from labelformer_core.refinement.auto4d import Auto4D, Auto4DConfig
from labelformer_core.refinement.labelformer import LabelFormer
from labelformer_core.refinement.threedal import ThreeDAL, ThreeDALConfig
from labelformer_core.refinement.train import (
    RefinerTrainConfig,
    fit_motion_classifier,
    train_refiner,
    training_stages,
)
from labelformer_core.tracks import TrackRow
from tests.labelformer_core.refinement.test_labelformer import TINY, synthetic_track

TINY_AUTO4D = Auto4DConfig(window=4, d_model=32, points=TINY.points)
TINY_3DAL = ThreeDALConfig(
    box_window=9, point_window=3, max_points_per_frame=50, d_model=32, points=TINY.points
)
CFG = RefinerTrainConfig(max_steps=4, batch_size=2, warmup_steps=1, checkpoint_every_steps=2)


def track_row(k: int, m: int, speed_m: float, rng: np.random.Generator) -> TrackRow:
    """A synthetic track row whose ground truth moves ``speed_m`` per frame (0: parked)."""
    init, points, gt = synthetic_track(m, rng)
    for boxes in (init, gt):
        boxes[:, 0] += np.arange(m) * speed_m - gt[:, 0]
    return TrackRow(
        log_id="l",
        track_id=k,
        timestamps_ns=np.arange(m, dtype=np.int64) * 100_000_000,
        traj_boxes=init,
        city_SE3_traj=np.eye(4),
        scores=np.full(m, 0.9),
        detection_scores=np.full(m, 0.8),
        points=np.concatenate(points),
        points_offsets=np.r_[0, np.cumsum([len(p) for p in points])],
        gt_uuid=f"gt{k}",
        gt_traj_boxes=gt,
    )


def rows(rng: np.random.Generator) -> list[TrackRow]:
    return [track_row(k, 8, 0.0 if k % 2 else 1.0, rng) for k in range(4)]


def params(module: torch.nn.Module) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in module.parameters()]).clone()


def test_stages_of_each_method():
    names = lambda m: [s.name for s in training_stages(m)]  # noqa: E731
    assert names(LabelFormer(TINY)) == ["labelformer"]
    assert names(Auto4D(TINY_AUTO4D)) == ["size", "motion"]
    assert names(ThreeDAL(TINY_3DAL)) == ["static", "dynamic"]
    assert names(ThreeDAL(dataclasses.replace(TINY_3DAL, dynamic_only=True))) == ["dynamic"]


def test_auto4d_trains_size_then_motion_with_the_size_frozen():
    torch.manual_seed(0)
    model = Auto4D(TINY_AUTO4D)
    size_before, motion_before = params(model.size), params(model.motion)
    reports, snapshots = [], []

    def report(metrics, state):
        reports.append(metrics["stage"])
        snapshots.append((metrics["stage"], params(model.size), params(model.motion)))

    final = train_refiner(model, rows(np.random.default_rng(0)), CFG, report)
    assert final["stage"] == 1 and set(reports) == {0, 1}
    end_of_size = [s for s in snapshots if s[0] == 0][-1]
    end_of_motion = [s for s in snapshots if s[0] == 1][-1]
    assert not torch.equal(end_of_size[1], size_before)  # the size branch learns first ...
    assert torch.equal(end_of_size[2], motion_before)  # ... alone
    assert torch.equal(end_of_size[1], end_of_motion[1])  # the size is frozen in the motion stage
    assert not torch.equal(end_of_size[2], end_of_motion[2])  # the motion branch learns
    assert all(p.requires_grad for p in model.parameters())  # nothing left frozen afterwards


def test_resume_continues_in_the_stage_of_the_checkpoint():
    torch.manual_seed(0)
    data = rows(np.random.default_rng(0))
    states = []
    train_refiner(Auto4D(TINY_AUTO4D), data, CFG, lambda m, s: s is not None and states.append(s))
    in_motion = next(s for s in states if s["stage"] == 1)
    seen = []
    resumed = Auto4D(TINY_AUTO4D)
    train_refiner(resumed, data, CFG, lambda m, s: seen.append(m["stage"]), in_motion)
    assert set(seen) == {1}  # the size stage is not run again


def test_motion_classifier_fit_separates_parked_and_moving_tracks():
    torch.manual_seed(0)
    model = ThreeDAL(TINY_3DAL)
    data = [track_row(k, 10, 0.0 if k % 2 else 1.5, np.random.default_rng(k)) for k in range(12)]
    assert fit_motion_classifier(model.classifier, data) == 1.0


def test_a_stage_without_tracks_is_an_error():
    moving_only = [track_row(k, 8, 1.0, np.random.default_rng(k)) for k in range(2)]
    with pytest.raises(ValueError, match="stage 'static'"):
        train_refiner(ThreeDAL(TINY_3DAL), moving_only, CFG, lambda m, s: None)


def test_refiner_choice_none_keeps_the_first_stage_and_a_wrong_method_is_an_error(tmp_path):
    from labelformer_core.refinement.methods import model_config_dict
    from labelformer_core.refinement.refine import RefinerChoice, refine_or_keep

    data = rows(np.random.default_rng(0))
    choice = RefinerChoice(method="none")
    assert choice.load("urban") is None and refine_or_keep(None, data) == data
    model = Auto4D(TINY_AUTO4D)
    torch.save({"model": model.state_dict(), "config": model_config_dict(model)}, tmp_path / "a.pt")
    assert isinstance(RefinerChoice(method="auto4d", checkpoint=str(tmp_path / "a.pt")).load("urban"), Auto4D)
    with pytest.raises(ValueError, match="holds method auto4d, not the chosen 3dal"):
        RefinerChoice(method="3dal", checkpoint=str(tmp_path / "a.pt")).load("urban")
    assert RefinerChoice(method="3dal").path("highway") == str(shipped_models_dir() / "3dal_highway.pt")
    with pytest.raises(ValueError, match="unknown refiner method"):
        RefinerChoice(method="auto5d")


@pytest.mark.parametrize("method", ["labelformer", "auto4d", "3dal"])
def test_every_refiner_handles_tracks_of_one_and_two_frames(method):
    from labelformer_core.refinement.refine import refine
    from tests.labelformer_core.refinement.test_augment_and_refine import make_row

    torch.manual_seed(0)
    model = {
        "labelformer": lambda: LabelFormer(TINY),
        "auto4d": lambda: Auto4D(TINY_AUTO4D),
        "3dal": lambda: ThreeDAL(TINY_3DAL),
    }[method]()
    for p in model.parameters():
        torch.nn.init.normal_(p, 0, 0.05)  # not the zero-initialised heads: the output must move
    rows = [make_row(1, seed=0), make_row(2, seed=1), make_row(7, seed=2)]
    out = refine(model, rows)
    assert [len(r.traj_boxes) for r in out] == [1, 2, 7]
    assert all(np.isfinite(r.traj_boxes).all() and (r.traj_boxes[:, 3:6] > 0).all() for r in out)
