"""Shared fixtures. The real AV2 sample is found through LABELFORMER_AV2_SAMPLE
(default ``../shared/data/av2_sample`` beside the repo); tests that need it skip without it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
AV2_SAMPLE = Path(os.environ.get("LABELFORMER_AV2_SAMPLE", REPO.parent / "shared" / "data" / "av2_sample"))

# Ray Train's controller checks its workers every 2 s, and a run's start and end each wait for a check:
# the tests' trainings last a few steps, so that wait is most of their time (set before any ray.init;
# the jobs' subprocesses inherit it).
os.environ.setdefault("RAY_TRAIN_HEALTH_CHECK_INTERVAL_S", "0.2")


@pytest.fixture(scope="session")
def av2_sample() -> Path:
    if not AV2_SAMPLE.is_dir():
        pytest.skip(
            f"real AV2 sample not found at {AV2_SAMPLE}; set LABELFORMER_AV2_SAMPLE to a folder of AV2 logs"
        )
    return AV2_SAMPLE
