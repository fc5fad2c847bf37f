"""labelformer autolabel as a hostile but realistic user drives it: the job never destroys its input,
never mixes two runs, never leaves stale labels, and refuses what it cannot do before any work, with
one line naming the key or path and exit status 2."""

import dataclasses
import json
import os
import shutil
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pyarrow.parquet as pq
import pytest

from jobs import autolabel as autolabel_job
from jobs import evaluate as evaluate_job
from labelformer_core.io.labelled_dataset import ManifestRow, labelled_logs
from labelformer_core.io.lease import OutputLease
from labelformer_core.io.schemas import COMMIT_RECORD_FILE
from tests.workflows.autolabel_inputs import DETECTOR, simulated_inputs, tiny_config
from workflows.autolabel import autolabel_in_process

LOGS = ("s0", "s1", "s2")


@pytest.fixture(scope="module")
def labelled(tmp_path_factory):
    """Three 1 s snippets and their auto-labels (one in-process run)."""
    root, refiner = simulated_inputs(tmp_path_factory.mktemp("inputs") / "raw", LOGS, 40)
    out = root.parent / "out"
    assert all(r.ok for r in autolabel_in_process(tiny_config(root, refiner, out)))
    return root, refiner, out


def _copy(labelled, tmp_path) -> tuple[Path, Path, Path]:
    root, refiner, out = labelled
    shutil.copytree(root, tmp_path / "raw", symlinks=True)
    shutil.copytree(out, tmp_path / "out")
    return tmp_path / "raw", refiner, tmp_path / "out"


def _rerun(raw: Path, refiner: Path, out: Path) -> dict[str, ManifestRow]:
    return {r.log_id: r for r in autolabel_in_process(tiny_config(raw, refiner, out))}


def _job(capsys, *args: str) -> tuple[int, str]:
    """The autolabel job's exit status and its stderr."""
    try:
        status = autolabel_job.main(list(args))
    except SystemExit as exit_:  # argparse's usage errors
        status = exit_.code
    return status, capsys.readouterr().err


def _listing(root: Path) -> dict[str, int]:
    return {str(p.relative_to(root)): p.stat().st_mtime_ns for p in sorted(root.rglob("*"))}


def _assert_refused(status: int, err: str, *names: str) -> None:
    assert status == 2, err
    assert "Traceback" not in err
    line = err.strip().splitlines()[-1]
    for name in names:
        assert name in line, (name, err)


def test_output_equal_to_or_inside_the_input_or_a_log_is_refused_and_the_input_untouched(
    labelled, tmp_path, capsys
):
    raw, refiner, _ = _copy(labelled, tmp_path)
    before = _listing(raw)
    for output in (raw, raw / "s1", raw / "s1" / "labels", tmp_path):
        common = [f"detector.checkpoint={DETECTOR}", f"refiner.checkpoint={refiner}"]
        status, err = _job(capsys, f"input={raw}", f"output={output}", *common)
        _assert_refused(status, err, f"output={output}")
    assert _listing(raw) == before  # not a file written, removed or touched


def test_a_second_run_on_an_output_in_use_refuses_to_start(labelled, tmp_path, capsys):
    raw, refiner, out = _copy(labelled, tmp_path)
    before = _listing(out)
    with OutputLease.acquire(str(out), job="autolabel"):  # the first run, still going
        status, err = _job(
            capsys,
            f"input={raw}",
            f"output={out}",
            f"detector.checkpoint={DETECTOR}",
            f"refiner.checkpoint={refiner}",
            "refiner.method=labelformer",
        )
    _assert_refused(status, err, f"output {out} is in use by autolabel (pid", "_LEASE")
    assert {k: v for k, v in _listing(out).items() if k != "_LEASE"} == before


def test_a_snippet_that_fails_on_a_rerun_loses_its_earlier_labels(labelled, tmp_path):
    raw, refiner, out = _copy(labelled, tmp_path)
    sweep = sorted((raw / "s1" / "sensors" / "lidar").iterdir())[2]
    sweep.write_bytes(sweep.read_bytes()[:300])  # truncated
    rows = _rerun(raw, refiner, out)
    assert rows["s1"].status == "failed" and sweep.name in rows["s1"].error
    assert not (out / "s1").exists()  # no stale labels for any folder-listing reader
    assert labelled_logs(str(out)).logs == ["s0", "s2"]
    assert sorted(p.name for p in out.iterdir()) == ["_SUCCESS", "manifest.parquet", "s0", "s2"]


def test_labels_of_a_deleted_input_log_are_removed_and_evaluate_reports_coverage(labelled, tmp_path, capsys):
    raw, refiner, out = _copy(labelled, tmp_path)
    shutil.rmtree(raw / "s2")
    rows = _rerun(raw, refiner, out)
    assert sorted(rows) == ["s0", "s1"] and not (out / "s2").exists()
    manifest = pq.read_table(out / "manifest.parquet").to_pylist()
    assert [r["log_id"] for r in manifest] == ["s0", "s1"]
    report = tmp_path / "report.json"
    truth = labelled[0]  # all three logs
    assert evaluate_job.main([f"labels={out}", f"truth={truth}", f"report={report}"]) == 0
    coverage = json.loads(report.read_text())["coverage"]
    assert coverage["n_truth_logs"] == 3 and coverage["unlabelled_truth_logs"] == ["s2"]
    assert "Coverage: 2 of 3 truth logs labelled; not evaluated: s2" in capsys.readouterr().out


def test_a_same_size_content_change_is_redone_and_the_rest_skipped(labelled, tmp_path):
    raw, refiner, out = _copy(labelled, tmp_path)
    records = {lid: (out / lid / COMMIT_RECORD_FILE).read_bytes() for lid in LOGS}
    sweep = sorted((raw / "s0" / "sensors" / "lidar").iterdir())[4]
    table = feather.read_table(sweep)
    x = (table["x"].to_numpy().astype(np.float32) + 30.0).astype(np.float16)  # 30 m further
    size = sweep.stat().st_size
    feather.write_feather(
        table.set_column(0, "x", pa.array(x, pa.float16())), sweep, compression="uncompressed"
    )
    assert sweep.stat().st_size == size
    _rerun(raw, refiner, out)
    assert (out / "s0" / COMMIT_RECORD_FILE).read_bytes() != records["s0"]  # redone
    redone = json.loads((out / "s0" / COMMIT_RECORD_FILE).read_text())
    assert redone["input_fingerprint"] != json.loads(records["s0"])["input_fingerprint"]
    for log_id in ("s1", "s2"):
        assert (out / log_id / COMMIT_RECORD_FILE).read_bytes() == records[log_id]  # skipped


def test_a_log_folder_without_poses_and_a_reserved_log_id_are_failed_rows(labelled, tmp_path):
    raw, refiner, out = _copy(labelled, tmp_path)
    (raw / "s1" / "city_SE3_egovehicle.feather").unlink()
    shutil.copytree(raw / "s2", raw / "manifest.parquet")
    rows = _rerun(raw, refiner, out)
    assert rows["s1"].status == "failed" and "no city_SE3_egovehicle.feather" in rows["s1"].error
    assert (
        rows["manifest.parquet"].status == "failed" and "cannot be a log id" in rows["manifest.parquet"].error
    )
    assert (out / "manifest.parquet").is_file() and (out / "_SUCCESS").is_file()
    assert sorted(p.name for p in out.iterdir()) == ["_SUCCESS", "manifest.parquet", "s0", "s2"]
    assert [r["log_id"] for r in pq.read_table(out / "manifest.parquet").to_pylist()] == [
        "manifest.parquet",
        "s0",
        "s1",
        "s2",
    ]


def test_an_output_the_job_cannot_write_is_refused_before_any_work(labelled, tmp_path, capsys):
    raw, refiner, _ = labelled
    if os.geteuid() == 0:  # root writes into any folder of its own; /sys refuses even root
        output = Path("/sys/labelformer-test-output")
    else:
        output = tmp_path / "read-only"
        output.mkdir()
        output.chmod(0o555)
    t0 = time.perf_counter()
    status, err = _job(
        capsys,
        f"input={raw}",
        f"output={output}",
        f"detector.checkpoint={DETECTOR}",
        f"refiner.checkpoint={refiner}",
    )
    _assert_refused(status, err, f"output={output}", "is not writable")
    assert time.perf_counter() - t0 < 60  # no snippet was detected first


def test_an_unreachable_ray_address_is_refused_at_once(labelled, tmp_path, capsys):
    raw, refiner, _ = labelled
    status, err = _job(
        capsys,
        f"input={raw}",
        f"output={tmp_path / 'out'}",
        f"detector.checkpoint={DETECTOR}",
        f"refiner.checkpoint={refiner}",
        "ray.address=127.0.0.1:1",
        "ray.connect_timeout_s=3",
    )
    _assert_refused(status, err, "ray.address=127.0.0.1:1", "no Ray cluster answers")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "override, key",
    [
        ("detect.num_actors=0", "detect.num_actors"),
        ("detect.num_actors=-1", "detect.num_actors"),
        ("batch_size=0", "batch_size"),
        ("detect.cpus_per_actor=-1", "detect.cpus_per_actor"),
        ("ray.num_actors=1", "detect.num_actors"),
        ("ray.cpus_per_actor=0.5", "detect.cpus_per_actor"),
        ("domain=foo", "domain"),
    ],
)
def test_invalid_resources_and_keys_are_usage_errors(tmp_path, capsys, override, key):
    status, err = _job(capsys, f"input={tmp_path}", f"output={tmp_path / 'out'}", override)
    assert status == 2 and key in err and "Traceback" not in err, err


def test_show_config_lists_no_key_autolabel_ignores(capsys):
    with pytest.raises(SystemExit):
        autolabel_job.main(["--show-config"])
    shown = capsys.readouterr().out
    assert "num_actors" in shown  # the pools' ...
    assert "ray:" in shown and "cpus_per_actor: 0.5\nray" not in shown
    ray_section = shown[shown.index("\nray:") :]
    assert "num_actors" not in ray_section and "cpus_per_actor" not in ray_section


def test_bad_checkpoints_inputs_and_labels_are_one_line_errors_naming_the_file(labelled, tmp_path, capsys):
    raw, refiner, out = labelled
    text, truncated = tmp_path / "notes.pt", tmp_path / "truncated.pt"
    text.write_text("hello\n")
    truncated.write_bytes(DETECTOR.read_bytes()[:1000])
    for checkpoint in (text, truncated):
        status, err = _job(
            capsys, f"input={raw}", f"output={tmp_path / 'o'}", f"detector.checkpoint={checkpoint}"
        )
        _assert_refused(status, err, str(checkpoint), "expected a detector checkpoint")
    status, err = _job(capsys, f"input={raw}", f"output={tmp_path / 'o'}", f"refiner.checkpoint={text}")
    _assert_refused(status, err, str(text), "expected a refiner checkpoint")
    status, err = _job(capsys, f"input={tmp_path / 'missing'}", f"output={tmp_path / 'o'}")
    _assert_refused(status, err, str(tmp_path / "missing"), "not a folder")
    status, err = _job(capsys, "input=s3://no-such-bucket/logs", f"output={tmp_path / 'o'}")
    _assert_refused(status, err, "s3://no-such-bucket/logs", "s3fs")
    status = evaluate_job.main([f"labels={raw}", f"truth={raw}", f"report={tmp_path / 'r.json'}"])
    _assert_refused(status, capsys.readouterr().err, "no 'score' column", "s0")


def test_a_failed_snippet_with_initial_output_is_removed_from_both_outputs(labelled, tmp_path):
    raw, refiner, out = _copy(labelled, tmp_path)
    cfg = dataclasses.replace(tiny_config(raw, refiner, out), initial_output=str(tmp_path / "initial"))
    autolabel_in_process(cfg)
    assert (tmp_path / "initial" / "s1" / "annotations.feather").is_file()
    sweep = sorted((raw / "s1" / "sensors" / "lidar").iterdir())[0]
    sweep.write_bytes(b"")
    autolabel_in_process(cfg)
    for root in (out, tmp_path / "initial"):
        assert sorted(p.name for p in root.iterdir()) == ["_SUCCESS", "manifest.parquet", "s0", "s2"]
