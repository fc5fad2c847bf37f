"""Shared fixtures. The real AV2 sample is found through LABELFORMER_AV2_SAMPLE
(default ``../shared/data/av2_sample`` beside the repo); tests that need it skip without it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
AV2_SAMPLE = Path(os.environ.get("LABELFORMER_AV2_SAMPLE", REPO.parent / "shared" / "data" / "av2_sample"))


@pytest.fixture(scope="session")
def av2_sample() -> Path:
    if not AV2_SAMPLE.is_dir():
        pytest.skip(
            f"real AV2 sample not found at {AV2_SAMPLE}; set LABELFORMER_AV2_SAMPLE to a folder of AV2 logs"
        )
    return AV2_SAMPLE
