"""labelformer autolabel: the Ray pipeline equals the same stages in one process; manifest, _SUCCESS,
a broken snippet recorded as failed while the others are written."""

import dataclasses
import shutil

import numpy as np
import pyarrow.parquet as pq
import pytest

from labelformer_core.detection.infer import DetectorChoice
from labelformer_core.io import AV2Log
from labelformer_core.io.schemas import MANIFEST as MANIFEST_SCHEMA
from labelformer_core.provenance import Fingerprint
from labelformer_core.refinement.refine import RefinerChoice
from labelformer_core.sim import simulate_snippet
from tests.workflows.autolabel_inputs import DETECTOR, simulated_inputs, tiny_config
from workflows.autolabel import AutolabelConfig, DetectedSnippet, autolabel_in_process, run_autolabel
from workflows.first_stage import FirstStageConfig, run_first_stage


@pytest.fixture(scope="module")
def snippets(tmp_path_factory):
    return simulated_inputs(tmp_path_factory.mktemp("raw"), ("s0", "s1"), 10)


def test_ray_pipeline_equals_the_in_process_run(local_ray, snippets, tmp_path):
    root, refiner = snippets
    ray_manifest = run_autolabel(tiny_config(root, refiner, tmp_path / "ray"))
    ref_manifest = autolabel_in_process(tiny_config(root, refiner, tmp_path / "ref"))
    assert [r.log_id for r in ray_manifest] == ["s0", "s1"] == [r.log_id for r in ref_manifest]
    assert all(r.ok for r in ray_manifest + ref_manifest)
    for log_id in ("s0", "s1"):
        a = AV2Log.open(str(tmp_path / "ray"), log_id).annotations()
        b = AV2Log.open(str(tmp_path / "ref"), log_id).annotations()
        assert len(a) > 0 and np.array_equal(a.timestamp_ns, b.timestamp_ns)
        assert list(a.track_uuid) == list(b.track_uuid) and set(a.refiner) == {"labelformer"}
        np.testing.assert_allclose(a.ego_boxes, b.ego_boxes, atol=1e-6)
    table = pq.read_table(tmp_path / "ray" / "manifest.parquet")
    assert table.schema.equals(MANIFEST_SCHEMA) and (tmp_path / "ray" / "_SUCCESS").is_file()
    row = table.to_pylist()[0]
    assert row["n_boxes"] == len(AV2Log.open(str(tmp_path / "ray"), "s0").annotations())
    assert row["seconds_detect"] > 0 and len(row["input_fingerprint"]) == 16 and "+" in row["code_version"]


def test_a_broken_snippet_is_recorded_and_the_others_written(local_ray, snippets, tmp_path):
    root, refiner = snippets
    broken = tmp_path / "raw"
    broken.mkdir()
    for log_id in ("s0", "s1"):
        (broken / log_id).symlink_to(root / log_id, target_is_directory=True)
    bad = tmp_path / "raw" / "s2"
    simulate_snippet(str(broken), "s2", 3, duration_s=1.0)
    sweep = sorted((bad / "sensors" / "lidar").iterdir())[2]
    sweep.write_bytes(sweep.read_bytes()[:100])  # truncated mid-file
    manifest = run_autolabel(tiny_config(broken, refiner, tmp_path / "out"))
    status = {r.log_id: (r.status, r.error) for r in manifest}
    assert status["s0"][0] == status["s1"][0] == "ok"
    assert status["s2"][0] == "failed" and sweep.name in status["s2"][1]
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == [
        "_SUCCESS",
        "manifest.parquet",
        "s0",
        "s1",
    ]


def test_no_refiner_keeps_the_first_stage_and_initial_output_writes_it_beside(local_ray, snippets, tmp_path):
    root, refiner = snippets
    cfg = AutolabelConfig(
        input=str(root),
        output=str(tmp_path / "none"),
        detector=DetectorChoice(checkpoint=str(DETECTOR)),
        refiner=RefinerChoice(method="none"),
    )
    run_autolabel(cfg)
    none = AV2Log.open(str(tmp_path / "none"), "s0").annotations()
    assert set(none.refiner) == {"none"}
    autolabel_in_process(
        dataclasses.replace(
            tiny_config(root, refiner, tmp_path / "refined"), initial_output=str(tmp_path / "initial")
        )
    )
    initial = AV2Log.open(str(tmp_path / "initial"), "s0").annotations()
    np.testing.assert_allclose(initial.ego_boxes, none.ego_boxes, atol=1e-9)


def test_first_stage_labels_are_autolabels_initial_output_with_point_counts(local_ray, snippets, tmp_path):
    root, refiner = snippets
    run_first_stage(
        FirstStageConfig(
            input=str(root), output=str(tmp_path / "fs"), detector=DetectorChoice(checkpoint=str(DETECTOR))
        )
    )
    autolabel_in_process(
        dataclasses.replace(
            tiny_config(root, refiner, tmp_path / "refined"), initial_output=str(tmp_path / "initial")
        )
    )
    first = AV2Log.open(str(tmp_path / "fs"), "s0").annotations()
    initial = AV2Log.open(str(tmp_path / "initial"), "s0").annotations()
    assert len(first) > 0 and list(first.track_uuid) == list(initial.track_uuid)
    np.testing.assert_allclose(first.ego_boxes, initial.ego_boxes, atol=1e-9)
    np.testing.assert_array_equal(first.num_interior_pts, initial.num_interior_pts)
    assert (first.num_interior_pts > 0).mean() > 0.5  # detected boxes hold points


def test_bad_input_is_a_clear_error(tmp_path):
    with pytest.raises(ValueError, match="no AV2 logs"):
        run_autolabel(AutolabelConfig(input=str(tmp_path), output=str(tmp_path / "o")))
    with pytest.raises(ValueError, match="domain must be one of"):
        AutolabelConfig(domain="rural")


def test_demo_end_to_end_small(local_ray, snippets, tmp_path):
    from workflows.demo import DemoConfig, run_demo
    from workflows.ray_env import StageResources

    _, refiner = snippets
    text = run_demo(
        DemoConfig(
            output=str(tmp_path / "demo"),
            num_snippets=1,
            duration_s=1.0,
            refiner=RefinerChoice(checkpoint=str(refiner)),
            detect=StageResources(num_actors=1),
            plots=1,
        )
    )
    assert "| initial (first stage) | overall |" in text and "| refined (labelformer) | overall |" in text
    pngs = sorted((tmp_path / "demo" / "plots").iterdir())
    assert [p.name.endswith("_scene.png") for p in pngs] == [False, True]  # close-ups, whole scene
    assert all(p.stat().st_size > 10_000 for p in pngs)
    report = (tmp_path / "demo" / "report.md").read_text()
    assert all(f"](plots/{p.name})" in report for p in pngs)  # shown inline, relative to the report


def test_rerun_skips_committed_snippets_and_redoes_the_rest(local_ray, snippets, tmp_path):
    root, refiner = snippets
    out = tmp_path / "out"
    first = run_autolabel(tiny_config(root, refiner, out))
    kept = (out / "s0" / "annotations.feather").stat().st_mtime_ns
    reference = AV2Log.open(str(out), "s1").annotations()
    shutil.rmtree(out / "s1")  # as if the run had died before committing s1
    again = run_autolabel(tiny_config(root, refiner, out))
    assert (out / "s0" / "annotations.feather").stat().st_mtime_ns == kept  # skipped, not rewritten
    redone = AV2Log.open(str(out), "s1").annotations()
    np.testing.assert_allclose(redone.ego_boxes, reference.ego_boxes, atol=1e-9)
    assert [r.log_id for r in again] == ["s0", "s1"] and again[0].n_boxes == first[0].n_boxes
    assert again[0].seconds_write is None or np.isnan(again[0].seconds_write)  # from the commit record
    # another labelling config: nothing is skipped
    run_autolabel(dataclasses.replace(tiny_config(root, refiner, out), refiner=RefinerChoice(method="none")))
    assert (out / "s0" / "annotations.feather").stat().st_mtime_ns != kept
    assert set(AV2Log.open(str(out), "s0").annotations().refiner) == {"none"}


def test_the_files_auto_picks_are_pinned_before_the_run(tmp_path):
    # Ray workers get absolute paths; the confidence model auto picks must survive the refiner's
    # checkpoint being pinned (a refiner checkpoint of one's own turns ``auto`` off)
    from labelformer_core.assets import shipped_models_dir
    from workflows.autolabel import AutolabelConfig, _absolute

    shipped = shipped_models_dir() / "labelformer_urban_confidence.json"
    pinned = _absolute(AutolabelConfig(input=str(tmp_path / "in"), output=str(tmp_path / "out")))
    assert pinned.refiner.checkpoint == str(shipped_models_dir() / "labelformer_urban.pt")
    assert pinned.refiner.confidence == (str(shipped) if shipped.is_file() else "none")
    assert pinned.refiner.confidence_path("urban") == (str(shipped) if shipped.is_file() else None)
    off = AutolabelConfig(input="in", output="out", refiner=RefinerChoice(confidence="none"))
    assert _absolute(off).refiner.confidence_path("urban") is None


def test_the_detect_stage_output_survives_the_trip_as_a_ray_data_batch():
    fingerprint = Fingerprint("0123456789abcdef", {"a.feather": [10, 1.5, "ff"]}, 1700000000.0)
    items = [
        DetectedSnippet("s0", fingerprint=fingerprint, rows_ipc=b"\x00rows", n_tracks=2, seconds_detect=1.5),
        DetectedSnippet("s1", "failed", "detect: OSError: truncated", seconds_detect=0.1),
    ]
    batch = DetectedSnippet.to_batch(items)
    assert all(isinstance(v, np.ndarray) and len(v) == 2 for v in batch.values())  # what Ray Data carries
    assert DetectedSnippet.from_batch(batch) == items
