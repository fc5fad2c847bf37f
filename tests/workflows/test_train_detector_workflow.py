"""train-detector under Ray Train on a local Ray: export, weights-only loading, resume."""

import dataclasses

import torch

from labelformer_core.detection.infer import load_detector
from labelformer_core.detection.train import DetectorTrainConfig
from labelformer_core.sim import simulate_snippet
from workflows.train_detector import TrainDetectorConfig, run_train_detector


def test_train_export_and_resume(local_ray, tmp_path):
    data = tmp_path / "data"
    simulate_snippet(str(data), "tiny", 1, duration_s=0.4)
    cfg = TrainDetectorConfig(
        data=(str(data),),
        out=str(tmp_path / "det.pt"),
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
