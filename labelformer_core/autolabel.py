"""The auto-labelling stages of one snippet as core functions (no Ray): detect + track + group,
refine, commit. ``workflows/autolabel.py`` runs them in Ray Data actor pools; ``autolabel_in_process``
there calls the same functions one after the other (the equivalence test compares the two).

A snippet's auto-labels are committed all or nothing: written into a hidden sibling folder, then
moved into place; a reader never sees a half-written log. The commit carries its record
(``autolabel_commit.json``: the input's content fingerprint with its per-file digests, config hash,
counts, timings), so a rerun can tell a snippet that is done from one that must be redone
(``provenance.py``). The dataset-level rules (manifest, ``_SUCCESS``, what a folder may hold) are
``io/labelled_dataset.py``.
"""

from __future__ import annotations

import dataclasses
import io
import json
from collections.abc import Callable, Sequence

import pyarrow as pa
import torch

from labelformer_core.detection.inputs import SweepCache
from labelformer_core.detection.pointpillars import PointPillars
from labelformer_core.first_stage import (
    first_stage_tracks,
    sweep_poses,
    track_rows_to_cuboids,
    write_auto_labels,
)
from labelformer_core.io.av2 import AV2Log, Cuboids
from labelformer_core.io.fs import committed_dir, join, resolve
from labelformer_core.io.schemas import COMMIT_RECORD_FILE
from labelformer_core.refinement.confidence import ConfidenceModel, box_features
from labelformer_core.refinement.refine import refine_or_keep
from labelformer_core.tracking.tracker import TrackerConfig
from labelformer_core.tracks import TrackRow, build_track_rows, rows_to_table, table_to_rows


def detect_and_group(detector: PointPillars, log: AV2Log, tracker: TrackerConfig) -> list[TrackRow]:
    """Detect every sweep, track, and group the tracks into per-object rows with their cropped
    points. Annotations, if the log has them, are ignored."""
    tracks = first_stage_tracks(detector, log, tracker, SweepCache(log))
    return build_track_rows(log, tracks, SweepCache(log))


def refined_cuboids(
    refiner: torch.nn.Module | None,
    rows: Sequence[TrackRow],
    log: AV2Log,
    *,
    method: str,
    confidence: ConfidenceModel | None = None,
    min_track_frames: int = 0,
    static_max_travel_m: float = 0.0,
    mirror_average: bool = False,
    batch_size: int = 16,
    max_frames_per_batch: int = 1200,
) -> Cuboids:
    """Refine the rows (``None``: keep the first stage's boxes; so do tracks of fewer than
    ``min_track_frames`` frames) -> AV2 cuboids in the ego frame, each box's ``score`` its predicted
    IoU where a ``confidence`` model is given, else the tracker's."""
    refined = refine_or_keep(
        refiner,
        rows,
        min_track_frames=min_track_frames,
        static_max_travel_m=static_max_travel_m,
        mirror_average=mirror_average,
        batch_size=batch_size,
        max_frames_per_batch=max_frames_per_batch,
    )
    if confidence is not None:
        refined = [
            dataclasses.replace(r, scores=confidence.predict(box_features(a, r)))
            for a, r in zip(rows, refined)
        ]
    return track_rows_to_cuboids(refined, log.poses, method)


def commit_auto_labels(
    out_url: str,
    log: AV2Log,
    cuboids: Cuboids,
    record: dict | None = None,
    on_written: Callable[[], None] | None = None,
) -> None:
    """``<out_url>/<log_id>/`` (annotations + sweep poses, and ``record`` as its commit record),
    replacing an older one, all or nothing. ``on_written`` runs when the hidden temporary folder is
    complete, just before it is moved into place (the fault-injection tests crash there)."""
    fs, root = resolve(out_url)
    with committed_dir(out_url, log.log_id) as tmp:
        write_auto_labels(out_url, tmp, sweep_poses(log), cuboids)
        if record is not None:
            with fs.open(join(root, tmp, COMMIT_RECORD_FILE), "w") as f:
                json.dump(record, f, sort_keys=True)
        if on_written is not None:
            on_written()


def read_commit_record(out_url: str, log_id: str) -> dict | None:
    """The commit record of ``<out_url>/<log_id>``; None when the snippet has no (readable) commit."""
    fs, root = resolve(out_url)
    path = join(root, log_id, COMMIT_RECORD_FILE)
    try:
        with fs.open(path, "r") as f:
            record = json.load(f)
    except (FileNotFoundError, json.JSONDecodeError, OSError):
        return None
    return record if isinstance(record, dict) else None


def rows_to_ipc(rows: Sequence[TrackRow]) -> bytes:
    """Track rows as Arrow IPC stream bytes (how they travel between the pipeline's stages)."""
    table = rows_to_table(list(rows))
    sink = io.BytesIO()
    with pa.ipc.new_stream(sink, table.schema) as writer:
        writer.write_table(table)
    return sink.getvalue()


def rows_from_ipc(data: bytes) -> list[TrackRow]:
    return table_to_rows(pa.ipc.open_stream(data).read_all())
