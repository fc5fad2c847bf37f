"""train-refiner and refine on a local Ray: track rows -> checkpoint -> refined auto-label logs -> evaluate."""

import dataclasses

import numpy as np
import pytest
import torch

from labelformer_core.evaluation.evaluate import EvalConfig, evaluate
from labelformer_core.first_stage import sweep_poses, tracks_to_cuboids, write_auto_labels
from labelformer_core.io import AV2Log
from labelformer_core.io.schemas import VEHICLE_CATEGORIES
from labelformer_core.refinement.refine import RefinerChoice, load_refiner
from labelformer_core.refinement.train import RefinerTrainConfig
from labelformer_core.sim import simulate_snippet
from labelformer_core.tracking.tracker import Track
from labelformer_core.tracks import build_track_rows, city_ground_truth, write_track_rows
from workflows.ray_env import StageResources
from workflows.refine import RefineConfig, run_refine
from workflows.study_ablations import StudyAblationsConfig, run_study_ablations
from workflows.train_refiner import (
    Ablation,
    RefinerSetup,
    TrainRefinerConfig,
    _require_same_model,
    model_config,
    run_train_refiner,
)


def noisy_ground_truth_tracks(log: AV2Log, rng: np.random.Generator) -> list[Track]:
    """Every vehicle's ground truth with per-frame noise: a stand-in first stage."""
    truth = city_ground_truth(log, VEHICLE_CATEGORIES)
    tracks = []
    for k, uuid in enumerate(np.unique(truth.track_uuid)):
        boxes = truth.trajectory(str(uuid), log.lidar_timestamps_ns)
        ok = np.flatnonzero(np.isfinite(boxes).all(axis=1))
        boxes = boxes[ok] + np.c_[rng.normal(0, 0.2, (len(ok), 2)), np.zeros((len(ok), 5))]
        m = len(ok)
        tracks.append(
            Track(k, ok, log.lidar_timestamps_ns[ok], boxes, np.full(m, 0.8), np.ones(m), np.ones(m, bool))
        )
    return tracks


def stand_in_first_stage(tmp_path):
    """A labelled log and a first-stage output (auto-labels + track rows) made from noisy ground truth."""
    logs, rows_dir = tmp_path / "logs", tmp_path / "rows"
    simulate_snippet(str(logs), "r0", 3, duration_s=0.6)
    log = AV2Log.open(str(logs), "r0")
    tracks = noisy_ground_truth_tracks(log, np.random.default_rng(0))
    rows = build_track_rows(log, tracks, truth=city_ground_truth(log, VEHICLE_CATEGORIES))
    write_track_rows(str(rows_dir), "r0", rows)
    write_auto_labels(str(rows_dir), "r0", sweep_poses(log), tracks_to_cuboids(tracks, log.poses))
    return logs, rows_dir, tracks


def test_train_refine_evaluate(local_ray, tmp_path, monkeypatch):
    logs, rows_dir, tracks = stand_in_first_stage(tmp_path)
    monkeypatch.chdir(tmp_path)  # a relative data path must reach the Ray Train workers too
    cfg = TrainRefinerConfig(
        train_data=(rows_dir.name,),
        output=str(tmp_path / "lf.pt"),
        name="lf",
        storage=str(tmp_path / "runs"),
        train=RefinerTrainConfig(max_steps=2, batch_size=4, warmup_steps=1, checkpoint_every_steps=1),
    )
    out = run_train_refiner(cfg)
    assert torch.load(out, weights_only=True)["step"] == 2
    assert load_refiner(out).cfg.d_model == 128  # the cpu config
    labels = tmp_path / "refined"
    (row,) = run_refine(
        RefineConfig(
            input=str(rows_dir),
            output=str(labels),
            refiner=RefinerChoice(checkpoint=str(out)),
            refine=StageResources(num_actors=1),
        )
    )
    assert row["n_tracks"] == len(tracks)
    refined = AV2Log.open(str(labels), "r0").annotations()
    assert len(refined) == sum(len(t) for t in tracks) and set(refined.refiner) == {"labelformer"}
    report = evaluate(str(labels), str(logs), EvalConfig())
    assert report["overall"]["n_tracks"] == len(tracks) and 0.3 < report["overall"]["mean_iou"] <= 1.0
    # the same refiner with a confidence model: the same boxes, each scored by its predicted IoU
    from labelformer_core.refinement.confidence import FEATURES, fit_confidence, save_confidence

    rng = np.random.default_rng(3)
    save_confidence(
        fit_confidence(rng.normal(size=(100, len(FEATURES))), rng.uniform(0.2, 0.6, 100)),
        tmp_path / "c.json",
        {},
    )
    scored = tmp_path / "scored"
    run_refine(
        RefineConfig(
            input=str(rows_dir),
            output=str(scored),
            refiner=RefinerChoice(checkpoint=str(out), confidence=str(tmp_path / "c.json")),
            refine=StageResources(num_actors=1),
        )
    )
    again = AV2Log.open(str(scored), "r0").annotations()
    np.testing.assert_allclose(again.ego_boxes, refined.ego_boxes)
    assert (again.score < 0.7).all() and not np.allclose(again.score, refined.score)


def test_a_refiner_checkpoint_starts_a_new_run_from_exported_weights(local_ray, tmp_path):
    _, rows_dir, _ = stand_in_first_stage(tmp_path)
    train = RefinerTrainConfig(max_steps=1, batch_size=4, warmup_steps=1, lr=0.0)
    cfg = TrainRefinerConfig(
        train_data=(str(rows_dir),),
        ablation=Ablation(n_blocks=1),
        output=str(tmp_path / "a.pt"),
        name="a",
        storage=str(tmp_path / "runs"),
        train=train,
    )
    first = torch.load(run_train_refiner(cfg), weights_only=True)
    tuned = dataclasses.replace(
        cfg,
        refiner=RefinerSetup(checkpoint=cfg.output),
        output=str(tmp_path / "b.pt"),
        name="b",
        train=dataclasses.replace(train, seed=1),  # its own initialisation would differ
    )
    second = torch.load(run_train_refiner(tuned), weights_only=True)
    assert second["step"] == 1  # a new run, not a resume of "a"
    for key, value in first["model"].items():  # lr 0: the weights it started from
        torch.testing.assert_close(second["model"][key], value)
    with pytest.raises(ValueError, match="another refiner.*n_blocks"):
        run_train_refiner(dataclasses.replace(tuned, ablation=Ablation(n_blocks=2), name="c"))


def test_a_checkpoint_that_predates_a_setting_fine_tunes_with_this_runs_value(caplog):
    want = model_config(TrainRefinerConfig(method="auto4d"))
    older = {k: v for k, v in want.items() if k != "max_points_per_frame"}  # saved before the setting
    _require_same_model("old.pt", older, want)
    assert "predates the settings {'max_points_per_frame': 1024}" in caplog.text
    with pytest.raises(ValueError, match="another refiner.*max_points_per_frame.*0, 1024"):
        _require_same_model("other.pt", {**want, "max_points_per_frame": 0}, want)


def test_study_ablations_writes_the_table(local_ray, tmp_path):
    logs, rows_dir, _ = stand_in_first_stage(tmp_path)
    cfg = StudyAblationsConfig(
        train_data=(str(rows_dir),),
        val_tracks=str(rows_dir),
        truth=str(logs),
        rows=("M3", "MLP1"),
        output=str(tmp_path / "abl"),
        report=str(tmp_path / "ablations.md"),
        train=RefinerTrainConfig(max_steps=1, batch_size=4, warmup_steps=1),
    )
    table = run_study_ablations(cfg).read_text().splitlines()
    assert [line.split(" | ")[0] for line in table if line.startswith("| ") and "---" not in line][1:] == [
        "| init",
        "| M3",
        "| MLP1",
    ]
    assert "1 (MLP)" in table[-1] and table[-1].endswith("| 70.14 |")  # the paper's value beside it
    # a rerun with the same settings reuses the finished rows; other settings retrain them
    checkpoint = tmp_path / "abl" / "M3" / "refiner.pt"
    before = checkpoint.stat().st_mtime_ns
    assert run_study_ablations(cfg).read_text().splitlines() == table
    assert checkpoint.stat().st_mtime_ns == before
    run_study_ablations(dataclasses.replace(cfg, rows=("M3",), train=dataclasses.replace(cfg.train, seed=3)))
    assert checkpoint.stat().st_mtime_ns != before


def test_study_refiners_tables_timing_and_reuse(local_ray, tmp_path, monkeypatch):
    from labelformer_core.refinement.auto4d import Auto4D
    from labelformer_core.refinement.labelformer import LabelFormer
    from labelformer_core.refinement.methods import model_config_dict
    from labelformer_core.refinement.threedal import ThreeDAL
    from tests.labelformer_core.refinement.test_train import TINY, TINY_3DAL, TINY_AUTO4D
    from workflows.study_refiners import Setting, StudyRefinersConfig, run_study_refiners

    logs, rows_dir, tracks = stand_in_first_stage(tmp_path)
    models = tmp_path / "models"
    models.mkdir()
    for name, model in (
        ("labelformer", LabelFormer(TINY)),
        ("auto4d", Auto4D(TINY_AUTO4D)),
        ("3dal", ThreeDAL(TINY_3DAL)),
    ):
        torch.save(
            {"model": model.state_dict(), "config": model_config_dict(model)}, models / f"{name}_urban.pt"
        )
    cfg = StudyRefinersConfig(
        settings=(Setting("urban", "weak", str(rows_dir), str(logs)),),
        models_dir=str(models),
        output=str(tmp_path / "study"),
        report=str(tmp_path / "refiners.md"),
        timing_tracks=3,
    )
    text = run_study_refiners(cfg).read_text()
    for method in ("none", "auto4d", "3dal", "labelformer"):
        assert f"| {method} | {len(tracks)} |" in text
    assert "| urban | labelformer |" in text and "1.00x" in text and "| urban | 3dal |" in text
    assert "LabelFormer" in text and (tmp_path / "refiners.json").is_file()

    # a rerun reuses every stored result; a retrained checkpoint redoes only its method
    import workflows.study_refiners as study

    redone = []
    real = study.run_refine
    monkeypatch.setattr(study, "run_refine", lambda c: redone.append(c.refiner.method) or real(c))
    assert (
        run_study_refiners(cfg).read_text().split("## time per track")[0]
        == text.split("## time per track")[0]
    )
    assert redone == []
    model = LabelFormer(TINY)
    torch.save(
        {"model": model.state_dict(), "config": model_config_dict(model)},
        models / "labelformer_urban.pt",
    )
    run_study_refiners(cfg)
    assert redone == ["labelformer"]

    # a second training seed (here the same checkpoints again) refines every method once more
    redone.clear()
    text = run_study_refiners(dataclasses.replace(cfg, seed_models_dirs=(str(models),))).read_text()
    assert sorted(redone) == ["3dal", "auto4d", "labelformer"]
    assert (tmp_path / "study" / "urban-weak" / "labelformer-seed1").is_dir()
    assert "2 training seeds per refiner" in text and "± 0.00 |" in text
    assert "within the seed noise of auto4d" in text

    # a seed directory without one method's checkpoint: that method keeps its one seed
    seed1 = tmp_path / "seed1"
    seed1.mkdir()
    for name in ("labelformer", "auto4d"):
        (seed1 / f"{name}_urban.pt").write_bytes((models / f"{name}_urban.pt").read_bytes())
    text = run_study_refiners(dataclasses.replace(cfg, seed_models_dirs=(str(seed1),))).read_text()
    assert "Training seeds per refiner: auto4d 2, 3dal 1, labelformer 2" in text
    row_3dal = next(line for line in text.splitlines() if line.startswith("| 3dal |"))
    assert "±" not in row_3dal


def test_gain_verdicts_against_the_seed_noise():
    from workflows.study_refiners import gain_verdicts

    init = 0.60
    two_seeds = {"none": [0.60], "auto4d": [0.62, 0.63], "3dal": [0.64, 0.66], "labelformer": [0.65, 0.67]}
    assert gain_verdicts(init, two_seeds) == (
        "LabelFormer +6.00, best baseline (3dal) +5.00, ratio 1.20x; "
        "above auto4d beyond the seed noise, within the seed noise of 3dal"
    )
    behind = {"auto4d": [0.66, 0.67], "labelformer": [0.62, 0.63]}
    assert gain_verdicts(init, behind).endswith("ratio 0.38x; below auto4d beyond the seed noise")
    harmed = {"auto4d": [0.59], "labelformer": [0.55]}
    assert gain_verdicts(init, harmed) == (
        "LabelFormer -5.00, best baseline (auto4d) -1.00, no ratio (no baseline gains) (one seed: no noise estimate)"
    )
    one_seed = {"auto4d": [0.62], "labelformer": [0.64]}
    assert gain_verdicts(init, one_seed).endswith("ratio 2.00x (one seed: no noise estimate)")


def test_check_claims_against_the_seed_noise():
    from workflows.study_ablations import check_claims

    mean_iou = {"M1": 60.0, "M2": 63.5, "M9": 63.0, "M4": 61.0, "M5": 62.0, "ABS": 55.0}
    lines = check_claims(mean_iou, noise=0.6)
    assert lines == [
        "- box features help (box+points beats points only): M9 - M2 = -0.50: within the seed noise",
        "- point features help (box+points beats box only): M9 - M1 = +3.00: holds",
        "- accuracy grows with more attention blocks (1 < 3 < 6): M5 - M4 = +1.00: holds; M9 - M5 = +1.00: holds",
        "- ALiBi beats absolute positional encoding: M9 - ABS = +8.00: holds",
    ]  # claims whose rows did not run (M3, windows, MLP) are left out
    assert check_claims({"M2": 63.5, "M9": 63.0}, noise=None)[0].endswith("-0.50: fails")


def test_the_ablation_keeps_the_base_configs_motion_frames_unless_set():
    from labelformer_core.config import load_config
    from workflows.train_refiner import model_config

    def frames(*overrides: str) -> list[int]:
        return model_config(load_config(TrainRefinerConfig, None, list(overrides)))["motion_frames"]

    assert frames() == [2, 5, 10, 20]  # the cpu config's
    assert frames("model=paper") == []  # the paper's model: the box parameters alone
    assert frames("ablation.motion_frames=[]") == []
    assert frames("ablation.motion_frames=[3]", "model=paper") == [3]
    assert frames("ablation.n_blocks=3") == [2, 5, 10, 20]  # another ablation leaves it as it was
    assert frames("ablation.window=5") == []  # a windowed model's frames would see past their window
    with pytest.raises(ValueError, match="window 5"):
        frames("ablation.window=5", "ablation.motion_frames=[2]")
    with pytest.raises(ValueError, match="motion_frames must be >= 1"):
        frames("ablation.motion_frames=[0]")
