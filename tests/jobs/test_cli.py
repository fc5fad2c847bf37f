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
        simulate(["--show-config", f"out={tmp_path / 'sim'}", "num_snippets=3"])
    assert exit_.value.code == 0
    shown = yaml.safe_load(capsys.readouterr().out)
    assert shown["num_snippets"] == 3 and shown["out"] == str(tmp_path / "sim")
    assert "ray" in shown and "address" in shown["ray"]
    assert not (tmp_path / "sim").exists()
