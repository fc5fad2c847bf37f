"""labelformer autolabel under injected faults (``workflows/faults.py``): a refine actor SIGKILLed
between writing a snippet and committing it, a detect actor failing in ``__init__``, the driver
SIGKILLed mid-run and the command rerun. Each ends with every snippet present exactly once, the
labels byte-identical to a clean run, and no partial or temporary file left for readers."""

import json
import os
import re
import signal
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from labelformer_core.io.schemas import COMMIT_RECORD_FILE
from tests.workflows.autolabel_inputs import DETECTOR, simulated_inputs, tiny_config
from workflows.autolabel import run_autolabel
from workflows.faults import ENV

ROOT = Path(__file__).resolve().parents[2]
LOGS = ("s0", "s1", "s2")
LABEL_FILES = ("annotations.feather", "city_SE3_egovehicle.feather")


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    return simulated_inputs(tmp_path_factory.mktemp("raw"), LOGS, 20)


@pytest.fixture(scope="module")
def clean(local_ray, inputs, tmp_path_factory):
    root, refiner = inputs
    out = tmp_path_factory.mktemp("clean")
    assert all(r.ok for r in run_autolabel(tiny_config(root, refiner, out)))
    return out


def _assert_same_as_clean(out: Path, clean: Path) -> None:
    assert sorted(p.name for p in out.iterdir()) == sorted([*LOGS, "_SUCCESS", "manifest.parquet"])
    manifest = pq.read_table(out / "manifest.parquet").to_pylist()
    assert [(r["log_id"], r["status"]) for r in manifest] == [(lid, "ok") for lid in LOGS]
    for log_id in LOGS:
        for name in LABEL_FILES:
            assert (out / log_id / name).read_bytes() == (clean / log_id / name).read_bytes(), (log_id, name)


def test_a_refine_actor_killed_before_its_commit_is_replaced_and_the_snippet_redone(
    inputs, clean, tmp_path, monkeypatch
):
    root, refiner = inputs
    monkeypatch.setenv(ENV, json.dumps({"dir": str(tmp_path / "faults"), "refine_sigkill_on": "s1"}))
    run_autolabel(tiny_config(root, refiner, tmp_path / "out"))
    assert (tmp_path / "faults" / "refine_kill_s1").exists()  # the fault fired
    _assert_same_as_clean(tmp_path / "out", clean)  # its temporary folder is gone too


def test_a_detect_actor_failing_in_init_once_is_replaced(inputs, clean, tmp_path, monkeypatch):
    root, refiner = inputs
    monkeypatch.setenv(ENV, json.dumps({"dir": str(tmp_path / "faults"), "detect_init_fail_once": True}))
    run_autolabel(tiny_config(root, refiner, tmp_path / "out"))
    assert (tmp_path / "faults" / "detect_init").exists()
    _assert_same_as_clean(tmp_path / "out", clean)


def test_the_driver_killed_mid_run_then_rerun_ends_as_a_clean_run(inputs, clean, tmp_path):
    root, refiner = inputs
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "jobs.autolabel",
        f"input={root}",
        f"output={out}",
        f"detector.checkpoint={DETECTOR}",
        f"refiner.checkpoint={refiner}",
    ]
    plan = {"dir": str(tmp_path / "faults"), "driver_sigkill_after": "s0"}
    killed = subprocess.run(
        command, cwd=ROOT, env={**os.environ, ENV: json.dumps(plan)}, capture_output=True, timeout=600
    )
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-3000:]
    assert not (out / "_SUCCESS").exists() and not (out / "manifest.parquet").exists()
    record = (out / "s0" / COMMIT_RECORD_FILE).read_bytes()  # s0 was committed before the kill

    env = {k: v for k, v in os.environ.items() if k != ENV}
    rerun = subprocess.run(command, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    # s0, and any snippet the dying pipeline still committed after the kill, is skipped
    skipped = re.search(r"(\d+) already committed \(skipped\)", rerun.stderr)
    assert skipped is not None and int(skipped.group(1)) >= 1, rerun.stderr[-3000:]
    assert (out / "s0" / COMMIT_RECORD_FILE).read_bytes() == record  # not redone
    _assert_same_as_clean(out, clean)
