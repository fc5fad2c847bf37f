"""``labelformer train-confidence`` end to end on a short simulated log, with the shipped models."""

import json

import numpy as np
import pytest

from labelformer_core.refinement.confidence import load_confidence
from labelformer_core.sim import simulate_snippet
from workflows.train_confidence import TrainConfidenceConfig, run_train_confidence


def test_fits_writes_and_records_what_made_it(tmp_path):
    simulate_snippet(str(tmp_path / "logs"), "c0", 5, duration_s=1.0)
    out = tmp_path / "models" / "c.json"
    provenance = run_train_confidence(
        TrainConfidenceConfig(train_data=(str(tmp_path / "logs"),), output=str(out))
    )
    model = load_confidence(out)
    stored = json.loads(out.read_text())["provenance"]
    assert stored["n_boxes"] == provenance["n_boxes"] > 10 and stored["logs"] == [f"{tmp_path / 'logs'}/c0"]
    assert len(stored["detector"]) > 8 and stored["in_sample_ece"] < 0.1
    assert np.all((model.iso_y >= 0) & (model.iso_y <= 1))


def test_bad_requests_are_refused(tmp_path):
    with pytest.raises(ValueError, match="train_data"):
        run_train_confidence(TrainConfidenceConfig(output=str(tmp_path / "c.json")))
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no labelled logs"):
        run_train_confidence(
            TrainConfidenceConfig(train_data=(str(tmp_path / "empty"),), output=str(tmp_path / "c.json"))
        )
