"""The installable project: every package is listed, and a built wheel carries what a job needs
(the shipped checkpoints, the job configs, the simulator's size table) and finds them when installed."""

import os
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from labelformer_core.assets import shipped_configs_dir, shipped_models_dir

REPO = Path(__file__).resolve().parents[1]
MAPPED = {"labelformer_models": "models", "labelformer_configs": "configs"}


def _pyproject() -> dict:
    return tomllib.loads((REPO / "pyproject.toml").read_text())


def test_every_package_of_the_tree_is_listed():
    listed = set(_pyproject()["tool"]["setuptools"]["packages"])
    on_disk = {
        ".".join(p.parent.relative_to(REPO).parts)
        for top in ("labelformer_core", "workflows", "jobs")
        for p in (REPO / top).rglob("__init__.py")
    }
    assert listed == on_disk | set(MAPPED)
    assert _pyproject()["tool"]["setuptools"]["package-dir"] == MAPPED


def test_the_source_tree_finds_its_models_and_configs():
    assert (shipped_models_dir() / "detector_urban.pt").is_file()
    assert (shipped_configs_dir() / "autolabel.yaml").is_file()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            str(REPO),
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(out),
        ],
        check=True,
        capture_output=True,
    )
    (path,) = out.glob("*.whl")
    return path


def test_the_wheel_carries_models_configs_and_the_size_table(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for pt in [*(REPO / "models").glob("*.pt"), *(REPO / "models").glob("*.json")]:
        assert f"labelformer_models/{pt.name}" in names
        assert f"labelformer_models/{pt.stem}.md" in names  # the card travels with it
    for yaml in (REPO / "configs").glob("*.yaml"):
        assert f"labelformer_configs/{yaml.name}" in names
    assert "labelformer_core/sim/av2_sizes.json" in names
    assert not any(n.startswith(("tests/", "benchmarks/")) for n in names)


def test_an_installed_wheel_runs_a_job_away_from_the_source_tree(wheel, tmp_path):
    site = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
        check=True,
        capture_output=True,
    )
    env = {**os.environ, "PYTHONPATH": str(site)}
    probe = (
        "from labelformer_core.assets import shipped_models_dir, shipped_configs_dir;"
        "print(shipped_models_dir()); print(shipped_configs_dir());"
        "from jobs._entry import CONFIG_DIR; print(CONFIG_DIR)"
    )
    run = subprocess.run(
        [sys.executable, "-c", probe], cwd=tmp_path, env=env, capture_output=True, text=True, check=True
    )
    models, configs, job_configs = map(Path, run.stdout.split())
    assert models == site / "labelformer_models" and (models / "labelformer_urban.pt").is_file()
    assert configs == job_configs == site / "labelformer_configs"
    shown = subprocess.run(
        [sys.executable, "-m", "jobs.autolabel", "--show-config", "input=x", "output=y"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert shown.returncode == 0, shown.stderr
    assert "refiner:" in shown.stdout


@pytest.mark.slow
def test_the_installed_wheel_autolabels_a_snippet_from_another_directory(wheel, tmp_path):
    from labelformer_core.sim import simulate_snippet

    site, work = tmp_path / "site", tmp_path / "elsewhere"
    work.mkdir()
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(site), str(wheel)],
        check=True,
        capture_output=True,
    )
    simulate_snippet(str(tmp_path / "logs"), "urban", 3, duration_s=1.0)
    env = {**os.environ, "PYTHONPATH": str(site)}
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "jobs.autolabel",
            f"input={tmp_path / 'logs'}",
            f"output={tmp_path / 'labels'}",
        ],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert (tmp_path / "labels" / "_SUCCESS").is_file()
    assert f"detector {site / 'labelformer_models'}" in run.stderr  # the wheel's checkpoints
