"""The auto-labelled dataset's rules on hand-made folders: where an output may be, what it may hold,
what finishing a run leaves, and what a reader is given."""

import dataclasses

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from labelformer_core.io.av2 import discover_logs
from labelformer_core.io.errors import AV2FormatError
from labelformer_core.io.labelled_dataset import (
    ManifestRow,
    OutputError,
    check_output_is_own,
    check_output_location,
    check_outputs_apart,
    check_writable,
    finish_output,
    labelled_logs,
    read_manifest,
    start_output,
)
from labelformer_core.io.schemas import COMMIT_RECORD_FILE, LEASE_FILE, MANIFEST, POSES_FILE


def _row(log_id: str, status: str = "ok") -> ManifestRow:
    return ManifestRow(log_id, status)


def _committed(root, log_id: str) -> None:
    (root / log_id).mkdir(parents=True)
    (root / log_id / COMMIT_RECORD_FILE).write_text("{}")
    (root / log_id / POSES_FILE).write_bytes(b"")


def test_an_output_that_is_inside_or_around_the_input_or_one_of_its_logs_is_refused(tmp_path):
    raw, elsewhere = tmp_path / "raw", tmp_path / "elsewhere" / "log-b"
    (raw / "log-a").mkdir(parents=True)
    elsewhere.mkdir(parents=True)
    (raw / "log-b").symlink_to(elsewhere, target_is_directory=True)
    logs = ["log-a", "log-b"]
    for out, text in [
        (raw, "is the input folder"),
        (raw / "out", "is inside the input"),
        (tmp_path, "contains the input"),
        (elsewhere / "labels", "is inside the input log log-b"),  # a symlinked log, outside the root
        (tmp_path / "elsewhere", "is around the input log log-b"),
    ]:
        with pytest.raises(OutputError, match=text):
            check_output_location(str(out), str(raw), logs)
    check_output_location(str(tmp_path / "labels"), str(raw), logs)  # a sibling is fine
    with pytest.raises(OutputError, match="overlap"):
        check_outputs_apart(
            str(tmp_path / "labels"), str(tmp_path / "labels" / "initial"), "output", "initial_output"
        )


def test_an_output_holding_files_the_job_did_not_write_is_refused(tmp_path):
    out = tmp_path / "out"
    check_output_is_own(str(out))  # new: fine
    _committed(out, "log-a")
    (out / "manifest.parquet").write_bytes(b"")
    (out / LEASE_FILE).write_bytes(b"")
    check_output_is_own(str(out))  # all its own
    (out / "raw-log").mkdir()
    (out / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match=r"holds files this job did not write \(notes.txt, raw-log\)"):
        check_output_is_own(str(out))


def test_an_output_under_a_file_is_not_writable(tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match="output=.*is not writable: NotADirectoryError"):
        check_writable(str(tmp_path / "file" / "out"))
    check_writable(str(tmp_path / "out"))
    assert list((tmp_path / "out").iterdir()) == []  # the probe is gone


def test_finishing_keeps_exactly_the_ok_logs_and_readers_see_only_them(tmp_path):
    out = tmp_path / "out"
    for log_id in ("ok-1", "failed-now", "input-gone"):
        _committed(out, log_id)
    start_output(str(out))
    with pytest.raises(AV2FormatError, match="incomplete auto-labels.*did not end"):
        labelled_logs(str(out))  # committed folders, no manifest: a run that died
    manifest = [_row("ok-1"), _row("failed-now", "failed")]
    finish_output(str(out), manifest)
    assert sorted(p.name for p in out.iterdir()) == ["_SUCCESS", "manifest.parquet", "ok-1"]
    assert pq.read_table(out / "manifest.parquet").schema.equals(MANIFEST)
    got = labelled_logs(str(out))
    assert got.logs == ["ok-1"] and list(got.failed) == ["failed-now"]
    assert read_manifest(str(out)) == manifest  # the rows as written, field for field
    start_output(str(out))  # the next run starts: readers are refused until it ends
    with pytest.raises(AV2FormatError, match="no _SUCCESS"):
        labelled_logs(str(out))


def test_a_manifest_row_is_the_manifest_schema_field_for_field():
    assert [f.name for f in dataclasses.fields(ManifestRow)] == MANIFEST.names
    row = ManifestRow.from_record({**ManifestRow("s0", "ok", n_boxes=3).to_record(), "extra": 1})
    assert row == ManifestRow("s0", "ok", n_boxes=3)
    with pytest.raises(ValueError, match="s0: status must be ok or failed, got 'done'"):
        ManifestRow("s0", "done")


def test_a_manifest_with_a_bad_status_is_refused_naming_its_row(tmp_path):
    rows = [ManifestRow("s0", "ok").to_record(), {**ManifestRow("s1", "ok").to_record(), "status": "done"}]
    pq.write_table(pa.Table.from_pylist(rows, schema=MANIFEST), tmp_path / "manifest.parquet")
    with pytest.raises(AV2FormatError, match="manifest.parquet.*row 1: manifest row s1: status must be"):
        read_manifest(str(tmp_path))


def test_finishing_refuses_a_manifest_that_names_a_missing_folder(tmp_path):
    with pytest.raises(RuntimeError, match=r"labels of \['ok-1'\] were committed but are gone"):
        finish_output(str(tmp_path), [_row("ok-1")])
    assert not (tmp_path / "_SUCCESS").exists()


def test_folders_that_look_like_logs_but_are_not_are_rejected_with_the_reason(tmp_path):
    for name in ("good", "manifest.parquet", ".hidden", "no-poses"):
        (tmp_path / name / "sensors" / "lidar").mkdir(parents=True)
        if name != "no-poses":
            (tmp_path / name / POSES_FILE).write_bytes(b"")
    (tmp_path / "not-a-log").mkdir()
    listing = discover_logs(str(tmp_path))
    assert listing.logs == ["good"]
    assert sorted(listing.rejected) == [".hidden", "manifest.parquet", "no-poses"]
    assert "cannot be a log id (reserved" in listing.rejected["manifest.parquet"]
    assert f"no {POSES_FILE}" in listing.rejected["no-poses"] and "no-poses" in listing.rejected["no-poses"]
