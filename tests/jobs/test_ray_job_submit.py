"""The cluster path of the README: `ray start --head`, then
`ray job submit --working-dir . -- python -m jobs.autolabel ... ray.address=auto` (slow: starts a
Ray head with its dashboard and job server, uploads the working tree)."""

import os
import shutil
import socket
import subprocess
import sys
import uuid
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from labelformer_core.io import AV2Log
from labelformer_core.sim import simulate_snippet

ROOT = Path(__file__).resolve().parents[2]
RAY = Path(sys.executable).with_name("ray")

pytestmark = pytest.mark.slow


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _ray(*args: str, env: dict, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(RAY), *args], env=env, cwd=ROOT, capture_output=True, text=True, timeout=timeout
    )


@pytest.fixture
def ray_head(tmp_path):
    """A local head node (2 CPUs, dashboard + job server on free ports); stopped afterwards."""
    if not RAY.exists():
        pytest.skip(f"no ray CLI beside {sys.executable}")
    pytest.importorskip("aiohttp", reason="the Ray job server needs ray[default]")
    temp_dir = Path("/tmp") / f"lf-ray-{uuid.uuid4().hex[:8]}"  # Ray's socket paths must stay short
    # token authentication, as the README sets it up, with a token of this test's own
    env = {
        **os.environ,
        "RAY_USAGE_STATS_ENABLED": "0",
        "RAY_AUTH_MODE": "token",
        "RAY_AUTH_TOKEN": uuid.uuid4().hex * 2,
    }
    port, dashboard = _free_port(), _free_port()
    started = _ray(
        "start",
        "--head",
        f"--port={port}",
        "--num-cpus=2",
        "--object-store-memory=300000000",
        "--include-dashboard=true",
        "--dashboard-host=127.0.0.1",
        f"--dashboard-port={dashboard}",
        f"--temp-dir={temp_dir}",
        "--disable-usage-stats",
        env=env,
        timeout=180,
    )
    if started.returncode != 0:
        pytest.fail(f"ray start failed:\n{started.stdout}\n{started.stderr}")
    try:
        yield f"http://127.0.0.1:{dashboard}", env
    finally:
        _ray("stop", "--force", env=env, timeout=120)
        shutil.rmtree(temp_dir, ignore_errors=True)


def test_autolabel_submitted_as_a_ray_job(ray_head, tmp_path):
    address, env = ray_head
    raw, out = tmp_path / "raw", tmp_path / "labels"
    simulate_snippet(str(raw), "s0", 7, duration_s=1.0)
    submitted = _ray(
        "job",
        "submit",
        f"--address={address}",
        "--working-dir",
        ".",
        "--",
        "python",
        "-m",
        "jobs.autolabel",
        f"input={raw}",
        f"output={out}",
        "ray.address=auto",
        "detect.num_actors=1",
        env=env,
        timeout=600,
    )
    assert submitted.returncode == 0, f"{submitted.stdout[-4000:]}\n{submitted.stderr[-4000:]}"
    assert "succeeded" in submitted.stdout.lower()
    assert (out / "_SUCCESS").is_file()
    manifest = pq.read_table(out / "manifest.parquet").to_pylist()
    assert [(r["log_id"], r["status"]) for r in manifest] == [("s0", "ok")]
    labels = AV2Log.open(str(out), "s0").annotations()
    assert len(labels) == manifest[0]["n_boxes"] > 0 and set(labels.refiner) == {"labelformer"}
