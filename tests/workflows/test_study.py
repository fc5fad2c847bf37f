"""labelformer study end to end on a tiny config: every step runs, the report has every row, a rerun
reuses every step, and a changed setting redoes only the steps that depend on it."""

import dataclasses
import json

import pytest

from labelformer_core.detection.train import DetectorTrainConfig
from labelformer_core.refinement.train import RefinerTrainConfig
from labelformer_core.sim import simulate_snippet
from tests.workflows.autolabel_inputs import DETECTOR
from workflows.ray_train import TrainerResources
from workflows.study import Labeller, StudyConfig, StudyData, run_study
from workflows.train_detector import DetectorSetup


def _tiny(tmp_path, **changes) -> StudyConfig:
    steps = DetectorTrainConfig(max_steps=2, epochs=1000, batch_size=1, warmup_steps=1, frame_stride=3)
    settings = dict(
        output=str(tmp_path / "study"),
        report=str(tmp_path / "reports" / "downstream.md"),
        data=StudyData(duration_s=1.0, labelled_train=1, labelled_val=1, unlabelled=3, seed=7),
        detector=DetectorSetup(
            checkpoint=str(DETECTOR)
        ),  # a trained detector: the tiny first stage finds tracks
        labellers=(Labeller("none"), Labeller("labelformer", 2)),
        refiner_train=RefinerTrainConfig(max_steps=2, warmup_steps=1, batch_size=4),
        downstream_train=steps,
        seeds=(0,),  # the report over several seeds: test_study_report.py
        resources=TrainerResources(threads=1),
    )
    return StudyConfig(**{**settings, **changes})


def _mtimes(tmp_path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (tmp_path / "study" / "steps").iterdir()}


def test_tiny_study_end_to_end_and_rerun(local_ray, tmp_path):
    data = dataclasses.replace(_tiny(tmp_path).data, replay_from=_folder(tmp_path, "real", range(37, 38)))
    cfg = _tiny(tmp_path, data=data, curve_steps=(1,))
    report = run_study(cfg)
    text = report.read_text()
    rows = ("labelled only", "labelled + init (no refinement)", "labelled + ground truth (the ceiling)")
    for row in rows:
        assert text.count(f"| {row} |") == 4  # AP and LabelFormer-minus tables, validation and replay
    assert text.count("| labelled + LabelFormer |") == 2
    assert "## AP on the replay of real AV2 logs" in text and "| 1 | " in text and "| 2 | " in text
    data = json.loads(report.with_suffix(".json").read_text())
    assert set(data["results"]) == {"val", "replay"}
    variants = {"labelled only", "none", "labelformer", "truth"}
    assert set(data["results"]["val"]) == set(data["results"]["replay"]) == variants
    for runs in data["results"]["val"].values():
        assert len(runs) == 1 and all(0.0 <= r["ap@0.5"] <= 1.0 and r["n_frames"] == 10 for r in runs)
    assert all(r["n_frames"] == 10 for runs in data["results"]["replay"].values() for r in runs)
    assert (
        set(data["curve"]) == {"1", "2"}
        and data["curve"]["2"]["val"] == data["results"]["val"]["labelled only"][0]
    )
    assert data["config"]["seeds"] == [0] and set(data["label_quality"]) == {"none", "labelformer"}
    assert data["label_quality"]["labelformer"]["overall"]["n_tracks"] > 0  # the labels were scored
    mtimes = _mtimes(tmp_path)
    # simulate (3 sets + the replay), first stages, refiner, labels and their quality, then 4 downstream
    # detectors and the learning curve's shorter one, each trained and evaluated on 2 sets
    assert len(mtimes) == 4 + 2 + 1 + 2 * 2 + (4 + 1) * 3
    assert set(data["seconds"]) == {p.removesuffix(".json") for p in mtimes}  # every step timed
    assert all(s > 0 for s in data["seconds"].values()) and "## Wall time per step" in text

    assert run_study(cfg).read_text() == text  # everything reused: the same report
    assert _mtimes(tmp_path) == mtimes

    # another evaluation region: only the evaluations are redone, no training, no labelling
    wider = dataclasses.replace(cfg.eval, roi_x_m=(-50.0, 70.0))
    run_study(dataclasses.replace(cfg, eval=wider))
    changed = {name for name, t in _mtimes(tmp_path).items() if t != mtimes[name]}
    detectors = ("labelled-only", "none", "labelformer", "truth", "labelled-only-steps1")
    evaluations = {f"evaluate-downstream-{v}-seed0{s}.json" for v in detectors for s in ("", "-replay")}
    assert changed == {"quality-none.json", "quality-labelformer.json"} | evaluations


def test_bad_study_configs_are_clear_errors():
    with pytest.raises(ValueError, match="at least one seed"):
        StudyConfig(seeds=())
    with pytest.raises(ValueError, match="each labeller once"):
        StudyConfig(labellers=(Labeller("none"), Labeller("none")))
    with pytest.raises(ValueError, match="needs max_steps"):
        StudyConfig(labellers=(Labeller("labelformer", 0),))
    with pytest.raises(ValueError, match="method"):
        StudyConfig(labellers=(Labeller("pointrcnn", 5),))
    with pytest.raises(ValueError, match=r"curve_steps must increase, each in 1..999"):
        StudyConfig(curve_steps=(500, 1000))
    with pytest.raises(ValueError, match="curve_steps must increase"):
        StudyConfig(curve_steps=(600, 300))


def _folder(tmp_path, name: str, seeds: range, labelled: bool = True) -> str:
    root = tmp_path / name
    for seed in seeds:
        simulate_snippet(str(root), f"{name}-{seed}", seed, duration_s=1.0)
        if not labelled:
            (root / f"{name}-{seed}" / "annotations.feather").unlink()
    return str(root)


def test_study_on_folders_of_av2_logs_simulates_nothing(local_ray, tmp_path):
    data = StudyData(
        labelled_train=_folder(tmp_path, "train", range(7, 8)),
        labelled_val=_folder(tmp_path, "val", range(17, 18)),
        unlabelled=_folder(tmp_path, "pool", range(27, 29), labelled=False),
    )
    cfg = _tiny(tmp_path, data=data, labellers=(Labeller("none"),), seeds=(0,))
    report = run_study(cfg)
    steps = {p.stem for p in (tmp_path / "study" / "steps").iterdir()}
    assert not any(s.startswith("simulate") for s in steps)
    assert not (tmp_path / "study" / "data").exists()
    text = report.read_text()
    assert f"the unlabelled AV2 logs of `{data.unlabelled}`" in text and "| labelled + init" in text
    result = json.loads(report.with_suffix(".json").read_text())
    assert result["label_quality"] == {"none": None} and "holds no ground truth" in text
    assert set(result["results"]) == {"val"} and "truth" not in result["results"]["val"]  # no ceiling


def test_a_labelled_set_without_annotations_is_refused_naming_it(local_ray, tmp_path):
    data = StudyData(labelled_train=_folder(tmp_path, "train", range(7, 8), labelled=False))
    with pytest.raises(ValueError, match=r"data.labelled_train=.*no annotations.feather"):
        run_study(_tiny(tmp_path, data=data))
