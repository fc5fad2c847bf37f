"""The downstream report's arithmetic on hand-built per-seed results: cells are mean +- sample std,
and LabelFormer is compared to each row seed by seed."""

import json

import pytest

from workflows.study import StudyConfig
from workflows.study_report import LABELLED_ONLY, TRUTH, beyond_noise, paired_differences, write_report


def _ap(ap07: float, mean_ap: float = 0.5) -> dict:
    return {"ap@0.5": 0.6, "ap@0.7": ap07, "ap@0.8": 0.2, "mean_ap": mean_ap}


RESULTS = {
    LABELLED_ONLY: [_ap(0.30), _ap(0.40), _ap(0.35)],
    "none": [_ap(0.31), _ap(0.39), _ap(0.36)],
    "labelformer": [_ap(0.33), _ap(0.43), _ap(0.38)],  # +0.03 on every seed: noise-free
    TRUTH: [_ap(0.53), _ap(0.43), _ap(0.48)],
}


def test_paired_differences_by_seed():
    assert paired_differences(RESULTS, "labelformer", LABELLED_ONLY) == pytest.approx([0.03, 0.03, 0.03])
    assert paired_differences(RESULTS, "labelformer", "none") == pytest.approx([0.02, 0.04, 0.02])
    with pytest.raises(ValueError, match="seeds"):
        paired_differences({"a": [_ap(0.1)], "b": [_ap(0.1), _ap(0.2)]}, "a", "b")


def test_report_cells_and_verdicts(tmp_path):
    cfg = StudyConfig(output=str(tmp_path / "study"), report=str(tmp_path / "downstream.md"))
    quality = {
        m: {
            "overall": {"n_tracks": 3, "mean_iou": 0.6, "rc@0.5": 0.8, "rc@0.7": 0.5, "rc@0.8": 0.1},
            "detection_ap": {"ap@0.7": 0.4},
        }
        for m in ("none", "labelformer")
    }
    replay = {k: [_ap(r["ap@0.7"] / 2) for r in v] for k, v in RESULTS.items()}
    curve = {100: {"val": _ap(0.10), "replay": _ap(0.05)}, 300: {"val": _ap(0.30), "replay": _ap(0.15)}}
    seconds = {"simulate-unlabelled": 120.0, "label-none": None}
    text = write_report(cfg, {"val": RESULTS, "replay": replay}, quality, seconds, curve=curve).read_text()
    # labelled only AP@0.7: mean 35.00, sample std 5.00 (values 30, 40, 35)
    assert "| labelled only | 60.00 +- 0.00 | 35.00 +- 5.00 |" in text
    # LabelFormer - labelled only: +3 on each seed, std 0: beyond the noise, though the cells' stds are 5
    # (AP@0.8 and mean AP: the same on every row, a difference of 0 is not beyond any noise)
    assert "| labelled only | 3.00 +- 0.00 | 0.00 +- 0.00 | 0.00 +- 0.00 | yes / no |" in text
    # LabelFormer - init: 2, 4, 2 -> mean 2.67, std 1.15: 2.67 > 2.31, beyond
    assert (
        "| labelled + init (no refinement) | 2.67 +- 1.15 | 0.00 +- 0.00 | 0.00 +- 0.00 | yes / no |" in text
    )
    # LabelFormer - truth: -20, 0, -10 -> mean -10, std 10: within the noise
    assert "| labelled + ground truth (the ceiling) | -10.00 +- 10.00 |" in text and "| no / no |" in text
    # the replay: half of every AP@0.7 -> LabelFormer - labelled only +1.5 on every seed
    assert "## AP on the replay of real AV2 logs" in text
    assert "| labelled only | 1.50 +- 0.00 | 0.00 +- 0.00 | 0.00 +- 0.00 | yes / no |" in text
    assert "| 100 | 60.00 / 10.00 / 20.00 | 60.00 / 5.00 / 20.00 |" in text
    assert "| 300 | 60.00 / 30.00 / 20.00 | 60.00 / 15.00 / 20.00 |" in text
    assert "## Wall time per step: 2.0 min in all" in text
    saved = json.loads((tmp_path / "downstream.json").read_text())
    assert saved["results"]["val"]["labelformer"][1]["ap@0.7"] == 0.43
    assert saved["curve"]["300"]["replay"]["ap@0.7"] == 0.15


def test_beyond_noise_needs_two_seeds_and_a_mean_over_twice_the_spread():
    assert beyond_noise([0.03, 0.03]) and beyond_noise([0.02, 0.04, 0.02])
    assert not beyond_noise([0.05])  # one seed: no spread to compare with
    assert not beyond_noise([0.01, 0.05, -0.01]) and not beyond_noise([0.0, 0.0])


def test_one_seed_reports_means_without_a_spread(tmp_path):
    cfg = StudyConfig(output=str(tmp_path / "study"), report=str(tmp_path / "downstream.md"), seeds=(0,))
    one = {LABELLED_ONLY: [_ap(0.30)], "labelformer": [_ap(0.33)]}
    text = write_report(cfg, {"val": one}, {}, {}).read_text()
    assert (
        "seeds [0] (one seed: no spread)" in text
        and "| labelled only | 60.00 | 30.00 | 20.00 | 50.00 |" in text
    )
    assert "| labelled only | 3.00 | 0.00 | 0.00 | no / no |" in text  # one seed is never beyond the noise
    assert "ground truth" not in text  # no labeller ran: nothing said about the labels' truth
