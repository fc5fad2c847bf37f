"""train-detector under Ray Train on a local Ray: export, weights-only loading, resume."""

import dataclasses

import pytest
import torch

from labelformer_core.detection.infer import load_detector
from labelformer_core.detection.train import DetectorTrainConfig
from labelformer_core.sim import simulate_snippet
from workflows.train_detector import DetectorSetup, TrainDetectorConfig, run_train_detector


def test_train_export_and_resume(local_ray, tmp_path):
    data = tmp_path / "data"
    simulate_snippet(str(data), "tiny", 1, duration_s=0.4)
    cfg = TrainDetectorConfig(
        train_data=(str(data),),
        output=str(tmp_path / "det.pt"),
        name="tiny",
        storage=str(tmp_path / "runs"),
        train=DetectorTrainConfig(
            max_steps=2, batch_size=1, frame_stride=1, checkpoint_every_steps=1, warmup_steps=1
        ),
    )
    out = run_train_detector(cfg)
    state = torch.load(out, weights_only=True)
    assert state["step"] == 2 and set(state) == {"model", "config", "step"}
    model = load_detector(out)
    assert not model.training
    # the same name and storage: resumes from step 2 instead of starting again
    cfg2 = dataclasses.replace(cfg, train=dataclasses.replace(cfg.train, max_steps=3))
    assert torch.load(run_train_detector(cfg2), weights_only=True)["step"] == 3


def test_fine_tune_starts_a_new_run_from_exported_weights(local_ray, tmp_path):
    data = tmp_path / "data"
    simulate_snippet(str(data), "tiny", 1, duration_s=0.4)
    train = DetectorTrainConfig(max_steps=1, batch_size=1, frame_stride=1, warmup_steps=1, lr=0.0)
    cfg = TrainDetectorConfig(
        train_data=(str(data),),
        output=str(tmp_path / "a.pt"),
        name="a",
        storage=str(tmp_path / "runs"),
        train=train,
    )
    first = torch.load(run_train_detector(cfg), weights_only=True)
    other_seed = dataclasses.replace(train, seed=1)  # its own initialisation would differ
    tuned = dataclasses.replace(
        cfg,
        detector=DetectorSetup(checkpoint=cfg.output),
        output=str(tmp_path / "b.pt"),
        name="b",
        train=other_seed,
    )
    second = torch.load(run_train_detector(tuned), weights_only=True)
    assert second["step"] == 1  # a new run, not a resume of "a"
    # lr 0: the weights are those it started from (BatchNorm statistics aside)
    for key, value in first["model"].items():
        if "running" not in key and "num_batches" not in key:
            torch.testing.assert_close(second["model"][key], value)
    with pytest.raises(ValueError, match="another detector config"):
        run_train_detector(dataclasses.replace(tuned, detector=DetectorSetup("strong", cfg.output), name="c"))
    # the same weights, now reading the ego frame's heights as they are
    absolute = dataclasses.replace(
        tuned,
        detector=DetectorSetup(checkpoint=cfg.output, ground_window_m=0.0),
        output=str(tmp_path / "d.pt"),
        name="d",
    )
    third = torch.load(run_train_detector(absolute), weights_only=True)
    assert first["config"]["ground_window_m"] == 8.5 and third["config"]["ground_window_m"] == 0.0
    torch.testing.assert_close(third["model"]["heatmap.weight"], first["model"]["heatmap.weight"])
