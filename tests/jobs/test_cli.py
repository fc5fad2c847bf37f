import subprocess
import sys

import pytest
import yaml

from jobs.cli import available_jobs, main
from jobs.simulate import main as simulate


def test_lists_jobs_and_rejects_unknown(capsys):
    assert "simulate" in available_jobs()
    assert main(["--help"]) == 0
    assert "simulate" in capsys.readouterr().out
    assert main(["no-such-job"]) == 2


def test_bad_override_is_a_usage_error():
    proc = subprocess.run(
        [sys.executable, "-m", "jobs.simulate", "num_snipets=3"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2
    assert "unknown key 'num_snipets'" in proc.stderr


def test_show_config_prints_every_key_with_the_overrides_and_runs_nothing(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:
        simulate(["--show-config", f"output={tmp_path / 'sim'}", "num_snippets=3"])
    assert exit_.value.code == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["num_snippets"] == 3 and shown["output"] == str(tmp_path / "sim")
    assert "ray" in shown and "address" in shown["ray"]
    assert not (tmp_path / "sim").exists()


@pytest.mark.parametrize("job", ["first-stage", "refine"])
def test_jobs_that_write_beside_their_input_refuse_output_equal_to_input(tmp_path, capsys, job):
    from labelformer_core.sim import simulate_snippet
    from labelformer_core.tracks import TRACK_ROWS_FILE

    simulate_snippet(str(tmp_path), "s0", 1, duration_s=0.2)
    (tmp_path / "s0" / TRACK_ROWS_FILE).write_bytes(b"")  # refine's input: first-stage track rows
    before = sorted((p.name, p.stat().st_mtime_ns) for p in (tmp_path / "s0").rglob("*"))
    assert main([job, f"input={tmp_path}", f"output={tmp_path}"]) == 2
    err = capsys.readouterr().err
    assert f"output={tmp_path} is the input folder" in err and "Traceback" not in err
    assert sorted((p.name, p.stat().st_mtime_ns) for p in (tmp_path / "s0").rglob("*")) == before


def test_the_old_spelling_out_is_refused_naming_output():
    proc = subprocess.run(
        [sys.executable, "-m", "jobs.simulate", "out=somewhere"], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2 and "it is output" in proc.stderr


def test_a_detector_path_where_the_detector_group_is_expected_names_detector_checkpoint():
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "jobs.first_stage",
            "input=a",
            "output=b",
            "detector=models/detector_urban.pt",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and "detector.checkpoint" in proc.stderr
