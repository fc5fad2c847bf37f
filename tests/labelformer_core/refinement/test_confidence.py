"""The per-box confidence: features by hand, the fit on synthetic boxes, the isotonic map, files."""

import dataclasses

import numpy as np
import pytest

from labelformer_core.evaluation.metrics import expected_calibration_error
from labelformer_core.refinement.confidence import (
    FEATURES,
    ConfidenceModel,
    box_features,
    fit_confidence,
    isotonic,
    load_confidence,
    save_confidence,
)
from tests.labelformer_core.refinement.test_augment_and_refine import make_row


def test_box_features_by_hand():
    initial = make_row(5)  # centres x = -2..2, 5 points a frame, tracker score 0.9, detections 0.8
    initial = dataclasses.replace(initial, detection_scores=np.array([0.8, 0.0, 0.6, 0.8, 0.0]))
    boxes = initial.traj_boxes.copy()
    boxes[2, :2] += (3.0, 4.0)  # refinement moves the middle box 5 m
    boxes[4, 6] = np.pi  # and turns the last one around: the same axis, no heading change
    boxes[0, 3] += 0.5  # and makes the first one 0.5 m longer
    refined = dataclasses.replace(initial, traj_boxes=boxes)
    f = dict(zip(FEATURES, box_features(initial, refined).T))
    assert len(f) == len(FEATURES) == 19
    np.testing.assert_allclose(f["track score"], 0.9)
    np.testing.assert_allclose(f["detection score"], [0.8, 0, 0.6, 0.8, 0])  # 0: coasted
    np.testing.assert_allclose(f["mean detection score"], (0.8 + 0.6 + 0.8) / 3)  # over detected frames
    np.testing.assert_allclose(f["share of frames without a detection"], 0.4)
    np.testing.assert_allclose(f["log points"], np.log(6.0))
    np.testing.assert_allclose(f["log track length"], np.log(5.0))
    np.testing.assert_allclose(f["refinement shift m"], [0, 0, 5, 0, 0])
    np.testing.assert_allclose(f["refinement heading change rad"], 0.0, atol=1e-12)
    np.testing.assert_allclose(f["refinement size change m"], [0.5, 0, 0, 0, 0])
    np.testing.assert_allclose(f["initial jitter m"], 0.0)  # the initial centres lie on a line
    np.testing.assert_allclose(f["track end"], [1, 0.5, 0, 0.5, 1])
    np.testing.assert_allclose(f["log refined length"], np.log([4.5, 4, 4, 4, 4]))
    np.testing.assert_allclose(f["log refined width"], np.log(2.0))
    np.testing.assert_allclose(f["log median points"], np.log(6.0))
    # refined centres (-2, 0), (-1, 0), (3, 4), (1, 0), (2, 0): frame 1 lies hypot(1.5, 2) from the
    # mean of its neighbours (0.5, 2), frame 2 5 m from (0, 0), frame 3 2.5 m from (2.5, 2)
    np.testing.assert_allclose(f["refined jitter m"], [0, 2.5, 5, 2.5, 0])
    np.testing.assert_allclose(f["track speed m/s"], 4.0 / 0.4)  # first to last centre, 0.4 s
    np.testing.assert_allclose(f["lowest detection score within 2 frames"], 0.0)  # a coasted frame near each
    np.testing.assert_allclose(f["log frames to the nearest detection"], np.log1p([0, 1, 0, 0, 1]))


def test_detection_features_over_the_neighbouring_frames():
    row = dataclasses.replace(make_row(7), detection_scores=np.array([0.9, 0.5, 0.9, 0.9, 0.9, 0.9, 0.0]))
    f = dict(zip(FEATURES, box_features(row, row).T))
    np.testing.assert_allclose(f["lowest detection score within 2 frames"], [0.5, 0.5, 0.5, 0.5, 0, 0, 0])
    np.testing.assert_allclose(f["log frames to the nearest detection"], np.log1p([0, 0, 0, 0, 0, 0, 1]))
    never = dataclasses.replace(row, detection_scores=np.zeros(7))
    g = dict(zip(FEATURES, box_features(never, never).T))
    np.testing.assert_allclose(g["log frames to the nearest detection"], np.log1p(7))


def test_a_track_never_detected_has_detection_features_of_zero():
    row = dataclasses.replace(make_row(3), detection_scores=np.zeros(3))
    f = dict(zip(FEATURES, box_features(row, row).T))
    np.testing.assert_allclose(f["mean detection score"], 0.0)
    np.testing.assert_allclose(f["share of frames without a detection"], 1.0)


def test_one_frame_track():
    row = make_row(1)
    f = box_features(row, row)
    assert f.shape == (1, len(FEATURES)) and np.isfinite(f).all() and f[0, FEATURES.index("track end")] == 0.0


def test_fit_recovers_a_calibrated_score():
    # boxes whose IoU falls with the refinement shift: the fit must score them by it, calibrated
    rng = np.random.default_rng(0)
    x = rng.normal(size=(4000, len(FEATURES)))
    shift = FEATURES.index("refinement shift m")
    x[:, shift] = rng.uniform(0, 3, 4000)
    iou = np.clip(0.9 - 0.3 * x[:, shift] + rng.normal(0, 0.05, 4000), 0, 1)
    model = fit_confidence(x[:2000], iou[:2000])
    held_out = model.predict(x[2000:])
    assert expected_calibration_error(held_out, iou[2000:]) < 0.03
    assert np.corrcoef(held_out, iou[2000:])[0, 1] > 0.9
    assert expected_calibration_error(np.full(2000, 0.9), iou[2000:]) > 0.3  # a constant score is not


def test_fit_ranks_by_the_bar_and_predicts_the_iou():
    # IoU 0.6 or 0.8 by one feature, plus noise another feature explains: ranked by the odds of
    # IoU >= 0.7 the boxes split by the first feature; the score is still the mean IoU of each side
    rng = np.random.default_rng(3)
    x = rng.normal(size=(3000, len(FEATURES)))
    good = x[:, 0] > 0
    iou = np.where(good, 0.8, 0.6) + 0.05 * np.tanh(x[:, 1])
    model = fit_confidence(x, iou)
    s = model.predict(x)
    top = np.argsort(-s)[: good.sum()]
    assert good[top].mean() > 0.97  # ranked by the bar: the good boxes first
    np.testing.assert_allclose([s[good].mean(), s[~good].mean()], [0.8, 0.6], atol=0.02)
    soft = fit_confidence(x, iou, good_iou=None)  # the soft fit also uses the noise feature
    assert abs(soft.weights[1]) > abs(model.weights[1])
    all_bad = fit_confidence(x, np.full(3000, 0.5) + 0.1 * np.tanh(x[:, 2]))  # nobody over the bar
    assert np.isfinite(all_bad.weights).all() and np.corrcoef(all_bad.predict(x), x[:, 2])[0, 1] > 0.9


def test_isotonic_is_the_monotone_fit():
    kx, ky = isotonic(np.array([0.1, 0.2, 0.3, 0.4]), np.array([0.2, 0.6, 0.4, 0.8]))
    np.testing.assert_allclose(kx, [0.1, 0.25, 0.4])
    np.testing.assert_allclose(ky, [0.2, 0.5, 0.8])


def test_save_and_load(tmp_path):
    rng = np.random.default_rng(1)
    x = rng.normal(size=(100, len(FEATURES)))
    model = fit_confidence(x, rng.uniform(0, 1, 100))
    save_confidence(model, tmp_path / "c.json", {"command": "test"})
    np.testing.assert_allclose(load_confidence(tmp_path / "c.json").predict(x), model.predict(x))


def test_bad_inputs_are_refused(tmp_path):
    with pytest.raises(ValueError, match="features"):
        fit_confidence(np.zeros((100, 3)), np.zeros(100))
    x = np.zeros((100, len(FEATURES)))
    x[0, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        fit_confidence(x, np.zeros(100))
    (tmp_path / "bad.json").write_text('{"features": ["track score"]}')
    with pytest.raises(ValueError, match="bad.json: not a confidence model"):
        load_confidence(tmp_path / "bad.json")
    f = len(FEATURES)
    with pytest.raises(ValueError, match="increasing"):
        ConfidenceModel(np.zeros(f), np.ones(f), np.zeros(f), 0.0, np.array([0.5, 0.1]), np.array([0.1, 0.5]))


def test_refined_cuboids_carry_the_predicted_iou_as_score():
    from types import SimpleNamespace

    from labelformer_core.autolabel import refined_cuboids
    from labelformer_core.io.av2 import EgoPoses

    rows = [make_row(5, seed=0), make_row(3, seed=1)]
    poses = EgoPoses(
        np.arange(5, dtype=np.int64) * 100_000_000, np.tile([1.0, 0, 0, 0], (5, 1)), np.zeros((5, 3))
    )
    log = SimpleNamespace(poses=poses)
    rng = np.random.default_rng(2)
    model = fit_confidence(rng.normal(size=(200, len(FEATURES))), rng.uniform(0, 1, 200))
    plain = refined_cuboids(None, rows, log, method="none")
    scored = refined_cuboids(None, rows, log, method="none", confidence=model)
    np.testing.assert_allclose(plain.score, 0.9)  # the tracker's
    expected = {r.track_id: model.predict(box_features(r, r)) for r in rows}
    for k in range(len(scored)):
        i = int(np.searchsorted(rows[0].timestamps_ns, scored.timestamp_ns[k]))
        track = int(str(scored.track_uuid[k]).split("-")[1])
        assert scored.score[k] == pytest.approx(expected[track][i])
    np.testing.assert_allclose(scored.ego_boxes, plain.ego_boxes)


def test_which_confidence_a_job_uses(tmp_path):
    from labelformer_core.assets import shipped_models_dir
    from labelformer_core.refinement.refine import RefinerChoice

    shipped = shipped_models_dir() / "labelformer_urban_confidence.json"
    assert RefinerChoice().confidence_path("urban") == (str(shipped) if shipped.is_file() else None)
    assert RefinerChoice().confidence_path("highway") is None  # none fitted for it
    assert RefinerChoice(confidence="none").confidence_path("urban") is None
    assert RefinerChoice(checkpoint=str(tmp_path / "mine.pt")).confidence_path("urban") is None
    mine = str(tmp_path / "mine.json")
    assert (
        RefinerChoice(checkpoint=str(tmp_path / "mine.pt"), confidence=mine).confidence_path("urban") == mine
    )
    with pytest.raises(ValueError, match="mine.json: not a confidence model"):
        RefinerChoice(confidence=mine).load_confidence("urban")
