"""The auto-labelled dataset that ``labelformer autolabel`` writes, and how it is read.

    <output>/<log_id>/annotations.feather, city_SE3_egovehicle.feather, autolabel_commit.json
    <output>/manifest.parquet   one row per input log: ok (its folder is there) or failed (it is not)
    <output>/_SUCCESS           the run that wrote the manifest ended

What the writer promises, and these functions enforce: the output is a folder of its own (not the
input, not inside it, not around it; nothing in it that the job did not write); while a run writes,
``_SUCCESS`` is absent; when it ends, the log folders present are exactly the manifest's ``ok`` rows
(the earlier labels of a log that failed this time, or whose input is gone, are removed).
Readers call ``labelled_logs``: the manifest's ``ok`` logs, and an error for a run not ended.
"""

from __future__ import annotations

import logging
import os
import posixpath
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Literal

import pyarrow as pa
import pyarrow.parquet as pq
from fsspec.implementations.local import LocalFileSystem

from labelformer_core.io.av2 import list_logs
from labelformer_core.io.errors import AV2FormatError
from labelformer_core.io.fs import is_temp_name, join, remove_stale_temps, resolve, temp_sibling
from labelformer_core.io.schemas import (
    COMMIT_RECORD_FILE,
    LEASE_FILE,
    MANIFEST,
    MANIFEST_FILE,
    SUCCESS_FILE,
)

logger = logging.getLogger(__name__)

OWN_FILES = (MANIFEST_FILE, SUCCESS_FILE, LEASE_FILE)


class OutputError(ValueError):
    """An output location the job must not (or cannot) write."""


@dataclass(frozen=True)
class ManifestRow:
    """One snippet's outcome in a run: a row of ``manifest.parquet`` (``schemas.MANIFEST``, field for
    field, in its order). A failed row's ``error`` says which stage failed and why; counts and times
    are None where they were never measured (a log that could not be opened, a resumed write)."""

    log_id: str
    status: Literal["ok", "failed"]
    error: str = ""
    n_tracks: int | None = 0
    n_boxes: int | None = 0
    input_fingerprint: str | None = None  # the input's content digest (``provenance.py``)
    config_hash: str | None = None  # what defines the labels (checkpoints, method, tracker)
    code_version: str | None = None
    seconds_detect: float | None = None
    seconds_refine: float | None = None
    seconds_write: float | None = None

    def __post_init__(self) -> None:
        if self.status not in ("ok", "failed"):
            raise ValueError(f"manifest row {self.log_id}: status must be ok or failed, got '{self.status}'")

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @classmethod
    def from_record(cls, record: Mapping) -> ManifestRow:
        """The row from a mapping holding (at least) every manifest column, e.g. a commit record."""
        return cls(**{f.name: record.get(f.name) for f in fields(cls)})

    def to_record(self) -> dict:
        return asdict(self)


def _location(url: str) -> str:
    """A comparable absolute location: the real path of a local folder (symlinks resolved), else the URL."""
    fs, path = resolve(url)
    if isinstance(fs, LocalFileSystem):
        return os.path.realpath(path)
    return fs.unstrip_protocol(path).rstrip("/")


def _within(inner: str, outer: str) -> bool:
    return inner == outer or inner.startswith(outer.rstrip("/") + "/")


def check_output_location(
    output_url: str, input_url: str, log_ids: Sequence[str], key: str = "output"
) -> None:
    """Refuse an output that is the input, lies inside it or one of its logs, or contains either."""
    out, root = _location(output_url), _location(input_url)
    hint = f"choose a new folder for {key}"
    if out == root:
        raise OutputError(
            f"{key}={output_url} is the input folder: the labels would replace the raw logs; {hint}"
        )
    if _within(out, root):
        raise OutputError(f"{key}={output_url} is inside the input {input_url}; {hint}")
    if _within(root, out):
        raise OutputError(f"{key}={output_url} contains the input {input_url}; {hint}")
    for log_id in log_ids:  # symlinked logs may live anywhere
        log = _location(join(input_url.rstrip("/"), log_id))
        if _within(out, log) or _within(log, out):
            where = "inside" if _within(out, log) else "around"
            raise OutputError(f"{key}={output_url} is {where} the input log {log_id} ({log}); {hint}")


def check_outputs_apart(first_url: str, second_url: str, first_key: str, second_key: str) -> None:
    """Two outputs of one run must not be the same folder or nest."""
    a, b = _location(first_url), _location(second_url)
    if _within(a, b) or _within(b, a):
        raise OutputError(
            f"{first_key}={first_url} and {second_key}={second_url} overlap; give each its own folder"
        )


def committed_logs(output_url: str) -> list[str]:
    """The log folders of ``output_url`` that hold a commit record (written by this job)."""
    fs, root = resolve(output_url)
    if not fs.isdir(root):
        return []
    out = []
    for entry in fs.ls(root, detail=True):
        name = posixpath.basename(entry["name"].rstrip("/"))
        if entry["type"] == "directory" and not is_temp_name(name):
            if fs.exists(join(root, name, COMMIT_RECORD_FILE)):
                out.append(name)
    return sorted(out)


def foreign_entries(output_url: str) -> list[str]:
    """What ``output_url`` holds that this job did not write (empty for a new or own folder)."""
    fs, root = resolve(output_url)
    if not fs.exists(root):
        return []
    if not fs.isdir(root):
        return [root]
    own = set(committed_logs(output_url)) | set(OWN_FILES)
    names = (posixpath.basename(p.rstrip("/")) for p in fs.ls(root, detail=False))
    return sorted(n for n in names if n not in own and not is_temp_name(n))


def check_output_is_own(output_url: str, key: str = "output") -> None:
    foreign = foreign_entries(output_url)
    if foreign:
        shown = ", ".join(foreign[:5]) + (f" and {len(foreign) - 5} more" if len(foreign) > 5 else "")
        raise OutputError(
            f"{key}={output_url} holds files this job did not write ({shown}): it writes only into a new "
            "folder or one it wrote before; choose another folder"
        )


def check_writable(output_url: str, key: str = "output") -> None:
    """Create the folder if needed and write (then remove) a probe file in it."""
    fs, root = resolve(output_url)
    probe = temp_sibling(join(root, "write-probe"))
    try:
        fs.makedirs(root, exist_ok=True)
        with fs.open(probe, "wb") as f:
            f.write(b"probe")
        fs.rm(probe)
    except OSError as err:
        raise OutputError(f"{key}={output_url} is not writable: {type(err).__name__}: {err}") from err


def start_output(output_url: str) -> None:
    """At the start of a run (under its lease): no ``_SUCCESS`` while it runs (an older run's is
    removed), nor the uncommitted leftovers of a writer that crashed."""
    fs, root = resolve(output_url)
    fs.makedirs(root, exist_ok=True)
    if fs.exists(join(root, SUCCESS_FILE)):
        fs.rm(join(root, SUCCESS_FILE))
    _remove_stale_temps(fs, root)


def _remove_stale_temps(fs, root: str) -> None:
    for name in remove_stale_temps(fs, root):
        logger.info("removed %s: the uncommitted output of a writer that crashed", name)


def finish_output(output_url: str, manifest: Sequence[ManifestRow]) -> None:
    """At the end of a run (under its lease): remove every committed log folder that is not an
    ``ok`` row (it failed in this run, or its input log is gone), then write the manifest, then
    ``_SUCCESS``. Raises if an ``ok`` row's folder is missing."""
    fs, root = resolve(output_url)
    _remove_stale_temps(fs, root)  # an actor killed mid-commit in this run (its snippet was redone)
    status = {r.log_id: r.status for r in manifest}
    committed = committed_logs(output_url)
    for log_id in committed:
        if status.get(log_id) != "ok":
            fs.rm(join(root, log_id), recursive=True)
            why = "it failed in this run" if log_id in status else "its input log is gone"
            logger.warning("%s: removed the earlier labels of %s: %s", output_url, log_id, why)
    missing = sorted({lid for lid, s in status.items() if s == "ok"} - set(committed))
    if missing:
        raise RuntimeError(f"{output_url}: labels of {missing[:5]} were committed but are gone")
    table = pa.Table.from_pylist([r.to_record() for r in manifest], schema=MANIFEST)
    path = join(root, MANIFEST_FILE)
    tmp = temp_sibling(path)
    with fs.open(tmp, "wb") as f:
        pq.write_table(table, f)
    fs.mv(tmp, path)
    with fs.open(join(root, SUCCESS_FILE), "wb") as f:
        f.write(b"")


def read_manifest(output_url: str) -> list[ManifestRow]:
    fs, root = resolve(output_url)
    path = join(root, MANIFEST_FILE)
    try:
        with fs.open(path, "rb") as f:
            table = pq.read_table(f)
    except (OSError, pa.ArrowInvalid) as err:
        raise AV2FormatError(fs.unstrip_protocol(path), f"not a readable manifest: {err}") from err
    missing = [c for c in MANIFEST.names if c not in table.column_names]
    if missing:
        raise AV2FormatError(fs.unstrip_protocol(path), f"manifest lacks columns {missing}")
    rows = []
    for i, record in enumerate(table.to_pylist()):
        try:
            rows.append(ManifestRow.from_record(record))
        except ValueError as err:
            raise AV2FormatError(fs.unstrip_protocol(path), f"row {i}: {err}") from err
    return rows


@dataclass(frozen=True)
class LabelledLogs:
    logs: list[str]  # the log ids whose labels a reader uses
    failed: dict[str, str]  # log id -> error, the manifest's failed rows (none without a manifest)


def labelled_logs(labels_url: str) -> LabelledLogs:
    """The logs a reader of ``labels_url`` uses: the manifest's ``ok`` rows for an auto-labelled
    dataset; every log folder for a folder without a manifest (``labelformer refine``'s output).
    An auto-labelled dataset whose run has not ended (no ``_SUCCESS``) is an error."""
    fs, root = resolve(labels_url)
    has_manifest = fs.exists(join(root, MANIFEST_FILE))
    if not has_manifest and not committed_logs(labels_url):
        return LabelledLogs(list_logs(labels_url), {})
    if not has_manifest or not fs.exists(join(root, SUCCESS_FILE)):
        state = "is being written" if fs.exists(join(root, LEASE_FILE)) else "did not end"
        raise AV2FormatError(
            labels_url,
            f"incomplete auto-labels: the run that writes them {state} (no {SUCCESS_FILE}); rerun it",
        )
    rows = read_manifest(labels_url)
    ok = sorted(r.log_id for r in rows if r.ok)
    gone = [lid for lid in ok if not fs.isdir(join(root, lid))]
    if gone:
        raise AV2FormatError(
            labels_url, f"the manifest lists {gone[:5]} as labelled, but their folders are missing"
        )
    return LabelledLogs(ok, {r.log_id: r.error for r in rows if not r.ok})
