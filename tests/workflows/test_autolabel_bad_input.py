"""labelformer autolabel on broken snippets: each is marked failed in the manifest with a message that
names the file and the problem (or handled, where the input is only unusual), the job finishes, and
the good snippet's output is byte-identical to a clean run."""

import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.feather as feather
import pyarrow.parquet as pq
import pytest

from jobs import autolabel as autolabel_job
from labelformer_core.io import AV2Log
from tests.workflows.autolabel_inputs import DETECTOR, simulated_inputs


def _sweeps(log: Path) -> list[Path]:
    return sorted((log / "sensors" / "lidar").iterdir())


def _rewrite(path: Path, change) -> None:
    feather.write_feather(change(feather.read_table(path)), path, compression="uncompressed")


def _set(table: pa.Table, name: str, values: pa.Array) -> pa.Table:
    return table.set_column(table.schema.get_field_index(name), name, values)


def _nan_points(t: pa.Table) -> pa.Table:
    x = t["x"].to_numpy().copy()
    x[:5] = np.nan
    return _set(t, "x", pa.array(x, pa.float16()))


def _far_points_only(t: pa.Table) -> pa.Table:  # nothing a detector can find: a few points 300 m away
    t = t.slice(0, 20)
    return _set(t, "x", pa.array(np.full(20, 300.0, np.float16)))


# name -> (corruption of the snippet folder, expected status, text the error must contain)
CASES = {
    "zero_byte": (lambda log: _sweeps(log)[3].write_bytes(b""), "failed", "empty file (0 bytes)"),
    "truncated": (
        lambda log: _sweeps(log)[3].write_bytes(_sweeps(log)[3].read_bytes()[:200]),
        "failed",
        "not a readable Feather file",
    ),
    "nan_points": (lambda log: _rewrite(_sweeps(log)[3], _nan_points), "ok", ""),
    "empty_sweep": (lambda log: _rewrite(_sweeps(log)[3], lambda t: t.slice(0, 0)), "failed", "empty sweep"),
    "no_pose": (
        lambda log: _rewrite(
            log / "city_SE3_egovehicle.feather", lambda t: t.filter(pa.array(np.arange(t.num_rows) != 4))
        ),
        "failed",
        "has no ego pose",
    ),
    "unsorted_poses": (
        lambda log: _rewrite(
            log / "city_SE3_egovehicle.feather", lambda t: t.take(list(range(t.num_rows))[::-1])
        ),
        "failed",
        "not sorted",
    ),
    "missing_column": (
        lambda log: _rewrite(_sweeps(log)[3], lambda t: t.drop(["intensity"])),
        "failed",
        "missing columns ['intensity']",
    ),
    "extra_column": (
        lambda log: _rewrite(
            _sweeps(log)[3], lambda t: t.append_column("ring", pa.array(np.zeros(t.num_rows, np.uint8)))
        ),
        "failed",
        "unexpected columns ['ring']",
    ),
    "wrong_dtype": (
        lambda log: _rewrite(
            _sweeps(log)[3], lambda t: _set(t, "x", pa.array(t["x"].to_numpy().astype(np.float32)))
        ),
        "failed",
        "column 'x' has dtype float",
    ),
    "no_detections": (lambda log: [_rewrite(p, _far_points_only) for p in _sweeps(log)], "ok", ""),
}


@pytest.fixture(scope="module")
def broken_inputs(tmp_path_factory):
    base, refiner = simulated_inputs(tmp_path_factory.mktemp("inputs") / "base", ("good",), 5)
    raw = tmp_path_factory.mktemp("raw")
    shutil.copytree(base / "good", raw / "good")
    for name, (corrupt, _, _) in CASES.items():
        shutil.copytree(base / "good", raw / name)
        corrupt(raw / name)
    return base, raw, refiner


def test_every_broken_snippet_is_reported_and_the_good_one_is_identical(local_ray, broken_inputs, tmp_path):
    base, raw, refiner = broken_inputs

    def run(root, out) -> tuple[int, list[dict]]:  # the job's exit status and its manifest
        status = autolabel_job.main(
            [
                f"input={root}",
                f"output={out}",
                f"detector.checkpoint={DETECTOR}",
                f"refiner.checkpoint={refiner}",
            ]
        )
        return status, pq.read_table(out / "manifest.parquet").to_pylist()

    status, rows = run(raw, tmp_path / "out")
    assert status == 1  # the exit status says that something failed
    manifest = {r["log_id"]: r for r in rows}
    assert set(manifest) == {"good", *CASES}
    for name, (_, status, text) in CASES.items():
        row = manifest[name]
        assert row["status"] == status, (name, row["error"])
        if status == "failed":
            assert text in row["error"] and name in row["error"], (name, row["error"])  # names the file
            assert not (tmp_path / "out" / name).exists()  # nothing of a failed snippet is written
    assert manifest["no_detections"]["n_tracks"] == 0
    assert len(AV2Log.open(str(tmp_path / "out"), "no_detections").annotations()) == 0
    assert run(base, tmp_path / "clean")[0] == 0
    for f in ("annotations.feather", "city_SE3_egovehicle.feather"):
        assert (tmp_path / "out" / "good" / f).read_bytes() == (tmp_path / "clean" / "good" / f).read_bytes()
