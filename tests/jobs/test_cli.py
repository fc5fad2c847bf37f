import subprocess
import sys

from jobs.cli import available_jobs, main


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
