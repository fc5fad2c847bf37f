"""The evaluator end to end on hand-built logs: exact numbers computed by hand."""

import json
import subprocess
import sys

import numpy as np
import pytest

from labelformer_core.evaluation.evaluate import evaluate, format_report
from labelformer_core.io import Cuboids, EgoPoses, LogWriter

T = 5
STAMPS = np.arange(T, dtype=np.int64) * 100_000_000


def _gt_boxes():
    parked = np.array([[10.0, 5.0, 0.8, 4.0, 2.0, 1.6, 0.0]] * T)
    moving = np.array([[20.0 + 2.0 * i, -5.0, 0.8, 4.0, 2.0, 1.6, 0.0] for i in range(T)])
    return parked, moving


def _write(root, log_id, rows, score=None):
    w = LogWriter(root, log_id)
    w.write_poses(EgoPoses(STAMPS, np.tile([1.0, 0, 0, 0], (T, 1)), np.zeros((T, 3))))
    ts = np.concatenate([STAMPS for _ in rows])
    uuids = np.concatenate([[u] * T for u, _, _ in rows]).astype(object)
    cats = np.concatenate([[c] * T for _, c, _ in rows]).astype(object)
    boxes = np.concatenate([b for _, _, b in rows])
    order = np.argsort(ts, kind="stable")
    sc = None if score is None else np.concatenate([[s] * T for s in score])[order]
    w.write_annotations(
        Cuboids(ts[order], uuids[order], cats[order], boxes[order], np.full(len(ts), 50)[order], score=sc)
    )


@pytest.fixture
def logs(tmp_path):
    parked, moving = _gt_boxes()
    truth, labels = str(tmp_path / "truth"), str(tmp_path / "labels")
    _write(
        truth,
        "log",
        [
            ("P", "REGULAR_VEHICLE", parked),
            ("M", "BUS", moving),
            ("ped", "PEDESTRIAN", parked + [0, 20, 0, 0, 0, 0, 0]),
        ],
    )
    shift = np.array([1.0, 0, 0, 0, 0, 0, 0])  # 1 m along the 4 m length: IoU 6 / 10 = 0.6
    far = parked + [0, 40.0, 0, 0, 0, 0, 0]
    _write(
        labels,
        "log",
        [("t1", "VEHICLE", parked + shift), ("t2", "VEHICLE", moving), ("fp", "VEHICLE", far)],
        score=[0.9, 0.8, 0.1],
    )
    return labels, truth


def test_report_numbers_by_hand(logs):
    labels, truth = logs
    r = evaluate(labels, truth)
    assert r["overall"]["n_tracks"] == 2 and r["n_false_positive_tracks"] == 1
    assert r["overall"]["mean_iou"] == pytest.approx(0.8)  # (0.6 + 1.0) / 2
    assert (r["overall"]["rc@0.5"], r["overall"]["rc@0.7"]) == (1.0, 0.5)
    assert r["static"]["mean_iou"] == pytest.approx(0.6) and r["static"]["n_tracks"] == 1
    assert r["dynamic"]["mean_iou"] == pytest.approx(1.0)  # the bus moved 8 m
    ap = r["detection_ap"]
    assert ap["ap@0.5"] == pytest.approx(1.0)  # every GT found before the false positive (lowest score)
    # at 0.7 only the moving vehicle's boxes match: scores 0.9 (FP x5), 0.8 (TP x5), 0.1 (FP x5)
    # precision at recall 0.5 = 5 / 10 -> AP = 0.5 * 0.5 = 0.25
    assert ap["ap@0.7"] == pytest.approx(0.25)
    # each vehicle covered by one label track in every sweep; the pedestrian is not a vehicle
    assert r["identity"] == {"id_switches": 0, "fragments_per_vehicle": 1.0, "n_vehicles": 2}
    assert "mean IoU" in format_report(r) and "0 ID switches" in format_report(r)


def test_a_vehicle_handed_between_two_tracks_counts_one_switch(tmp_path):
    parked, _ = _gt_boxes()
    truth, labels = str(tmp_path / "truth"), str(tmp_path / "labels")
    _write(truth, "log", [("P", "REGULAR_VEHICLE", parked)])
    # track a covers the car in sweeps 0-2, then b (1 m off) in sweeps 3-4; a's later boxes are 30 m away
    a = parked.copy()
    a[3:, 1] += 30.0
    b = parked + [0.0, 30.0, 0, 0, 0, 0, 0]
    b[3:, 0] += 1.0
    b[3:, 1] -= 30.0
    _write(labels, "log", [("a", "VEHICLE", a), ("b", "VEHICLE", b)], score=[0.9, 0.8])
    assert evaluate(labels, truth)["identity"] == {
        "id_switches": 1,
        "fragments_per_vehicle": 2.0,
        "n_vehicles": 1,
    }


def test_job_writes_the_json_contract(logs, tmp_path):
    labels, truth = logs
    out = tmp_path / "rep" / "r.json"
    proc = subprocess.run(
        [sys.executable, "-m", "jobs.evaluate", f"labels={labels}", f"truth={truth}", f"report={out}"],
        capture_output=True,
        text=True,
        check=True,
    )
    rep = json.loads(out.read_text())
    assert set(rep) >= {"overall", "static", "dynamic", "detection_ap"}
    assert set(rep["overall"]) == {"mean_iou", "rc@0.5", "rc@0.6", "rc@0.7", "rc@0.8", "n_tracks"}
    assert set(rep["detection_ap"]) == {"ap@0.5", "ap@0.7", "ap@0.8", "mean_ap"}
    assert "| labels | overall | 2 | 80.00 |" in proc.stdout


def test_labels_without_scores_are_rejected(tmp_path):
    parked, _ = _gt_boxes()
    _write(str(tmp_path / "t"), "log", [("P", "REGULAR_VEHICLE", parked)])
    _write(str(tmp_path / "l"), "log", [("P", "VEHICLE", parked)])
    with pytest.raises(ValueError, match="no 'score' column"):
        evaluate(str(tmp_path / "l"), str(tmp_path / "t"))
