"""Refiners by name: configs, checkpoint round trip (weights_only) for every method, clear errors."""

import numpy as np
import pytest
import torch

from labelformer_core.refinement.batch import collate
from labelformer_core.refinement.methods import build_refiner, model_config_dict, refiner_config
from labelformer_core.refinement.refine import load_refiner
from tests.labelformer_core.refinement.test_labelformer import synthetic_track


@pytest.mark.parametrize("method", ["labelformer", "auto4d", "3dal"])
def test_every_method_round_trips_through_a_weights_only_checkpoint(method, tmp_path):
    model = build_refiner({"method": method, **model_config_dict(build_refiner({"method": method}))})
    assert model_config_dict(model)["method"] == method
    path = tmp_path / f"{method}.pt"
    torch.save({"model": model.state_dict(), "config": model_config_dict(model), "step": 0}, path)
    again = load_refiner(path)
    assert type(again) is type(model) and again.cfg == model.cfg
    init, pts, _ = synthetic_track(4, np.random.default_rng(0))
    with torch.no_grad():
        torch.testing.assert_close(
            model.eval()(collate([init], [pts])).boxes, again(collate([init], [pts])).boxes
        )


def test_named_configs_and_errors(tmp_path):
    assert (
        refiner_config("labelformer", "paper").d_model == 256 and refiner_config("auto4d", "cpu").window == 10
    )
    assert refiner_config("3dal").box_window == 101 and refiner_config("3dal").point_window == 11
    with pytest.raises(ValueError, match="unknown refiner method 'icp'"):
        refiner_config("icp")
    with pytest.raises(ValueError, match="no model"):
        build_refiner({"method": "none"})
    bad = tmp_path / "bad.pt"
    torch.save({"model": {}, "config": {"method": "auto4d", "windw": 3}}, bad)
    with pytest.raises(ValueError, match="bad.pt: not a refiner checkpoint.*windw"):
        load_refiner(bad)
