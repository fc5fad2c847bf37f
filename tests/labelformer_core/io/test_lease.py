"""One writer per output: a second lease on the same folder is refused, from this process or
another; a dead holder's lease is taken over with a warning naming it; on a lock-less file system
the lease expires when its holder stops renewing it."""

import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import fsspec
import pytest

from labelformer_core.io.lease import LeaseHolder, OutputInUseError, OutputLease
from labelformer_core.io.schemas import LEASE_FILE

ROOT = Path(__file__).resolve().parents[3]
HOLD = (
    "import sys, time; from labelformer_core.io.lease import OutputLease; "
    "lease = OutputLease.acquire(sys.argv[1], job='holder'); print('held', flush=True); time.sleep(600)"
)


def test_a_second_lease_on_the_same_output_is_refused_until_the_first_is_released(tmp_path):
    lease = OutputLease.acquire(str(tmp_path / "out"), job="autolabel")
    holder = LeaseHolder.parse((tmp_path / "out" / LEASE_FILE).read_bytes())
    assert holder is not None and holder.pid == os.getpid() and holder.job == "autolabel"
    with pytest.raises(OutputInUseError, match=rf"in use by autolabel \(pid {os.getpid()} on "):
        OutputLease.acquire(str(tmp_path / "out"), job="autolabel")
    assert lease.held()
    lease.release()
    assert not (tmp_path / "out" / LEASE_FILE).exists()
    with OutputLease.acquire(str(tmp_path / "out"), job="autolabel") as again:
        assert again.held()


def test_another_process_holding_the_lease_refuses_us_and_its_death_frees_it(tmp_path, caplog):
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(out)], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    try:
        assert proc.stdout.readline().strip() == "held"
        with pytest.raises(OutputInUseError, match=rf"holder \(pid {proc.pid} on "):
            OutputLease.acquire(str(out), job="autolabel")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert (out / LEASE_FILE).exists()  # a SIGKILLed holder cannot remove its lease ...
    with caplog.at_level(logging.WARNING), OutputLease.acquire(str(out), job="autolabel") as lease:
        assert lease.held()  # ... but its lock died with it
    assert f"took over the lease of holder (pid {proc.pid} on" in caplog.text


def test_on_a_lockless_file_system_the_lease_expires_unless_renewed(caplog):
    url = f"memory://lease-test-{time.time_ns()}"
    fs, root = fsspec.core.url_to_fs(url)
    lease = OutputLease.acquire(url, job="autolabel", expire_s=60.0, renew_s=0.05)
    with pytest.raises(OutputInUseError):
        OutputLease.acquire(url, job="autolabel", expire_s=60.0)
    first = json.loads(fs.cat_file(f"{root}/{LEASE_FILE}"))["renewed_at"]
    time.sleep(0.3)
    assert json.loads(fs.cat_file(f"{root}/{LEASE_FILE}"))["renewed_at"] > first  # renewed
    lease._stop.set()  # the holder hangs or dies: no more renewals
    lease._renewer.join()
    time.sleep(0.1)
    with caplog.at_level(logging.WARNING):
        taken = OutputLease.acquire(url, job="autolabel", expire_s=0.05)
    assert "took over the lease" in caplog.text and taken.held() and not lease.held()
    taken.release()
    assert not fs.exists(f"{root}/{LEASE_FILE}")
