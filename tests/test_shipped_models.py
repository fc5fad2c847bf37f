"""The checkpoints under ``models/``: small, loadable with ``weights_only=True``, each with a model card
beside it that records the command which trained it."""

from __future__ import annotations

from pathlib import Path

import pytest

from labelformer_core.detection.infer import load_detector
from labelformer_core.refinement.refine import load_refiner

MODELS = Path(__file__).resolve().parents[1] / "models"
CHECKPOINTS = sorted(MODELS.glob("*.pt"))


def test_the_defaults_are_shipped():
    names = {p.name for p in CHECKPOINTS}
    for domain in ("urban", "highway"):
        assert f"detector_{domain}.pt" in names
        assert f"labelformer_{domain}.pt" in names


@pytest.mark.parametrize("path", CHECKPOINTS, ids=lambda p: p.name)
def test_checkpoint_is_small_loads_and_has_a_card(path: Path):
    assert path.stat().st_size < 20 * 2**20, f"{path.name}: over 20 MB"
    card = path.with_suffix(".md")
    assert card.is_file(), f"{path.name}: no model card {card.name} beside it"
    text = card.read_text()
    assert "## Command" in text and "labelformer train-" in text, f"{card.name}: no training command"
    model = load_detector(path) if path.name.startswith("detector_") else load_refiner(path)
    assert sum(p.numel() for p in model.parameters()) > 0


@pytest.mark.parametrize("path", sorted(MODELS.glob("*_confidence.json")), ids=lambda p: p.name)
def test_confidence_model_loads_and_has_a_card(path: Path):
    from labelformer_core.refinement.confidence import FEATURES, load_confidence

    model = load_confidence(path)
    card = path.with_suffix(".md").read_text()
    assert "## Command" in card and "labelformer train-confidence" in card, (
        f"{path.name}: no training command"
    )
    assert 0.0 <= model.predict(model.mean[None])[0] <= 1.0 and len(model.weights) == len(FEATURES)
