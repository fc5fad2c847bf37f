"""``labelformer autolabel``: raw snippets -> an auto-labelled dataset, as a Ray Data pipeline.

    one row per snippet
      -> DetectAndGroup actors  (detector loaded once per actor; sweeps streamed per snippet):
                                 detect, track, per-object track rows with their cropped points
      -> RefineAndCommit actors (refiner loaded once per actor; tracks batched by length):
                                 refine, commit <output>/<log_id>/ all or nothing
      -> the driver writes <output>/manifest.parquet (one row per input snippet), then _SUCCESS

Before any work the run refuses, with one line naming the key or path: an output that is the input,
inside it or around it, or holds files the job did not write; an output it cannot write; a bad
checkpoint; an unreachable ``ray.address``; another run holding the output's lease (one writer per
output). A snippet that fails (a broken file, a crash in a stage) is a ``failed`` manifest row with
its error and has no folder (earlier labels of it are removed), nor has an input log that is gone;
the other snippets go on. Rerunning on the same output skips every snippet whose commit record
matches its input's content fingerprint and the labelling config (detector and refiner checkpoint
digests, method, tracker, batching) and redoes the rest. The core stages are
``labelformer_core/autolabel.py``, the output's rules ``labelformer_core/io/labelled_dataset.py``;
``autolabel_in_process`` runs the stages without Ray.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import ray
import torch

from labelformer_core.autolabel import (
    commit_auto_labels,
    detect_and_group,
    read_commit_record,
    refined_cuboids,
    rows_from_ipc,
    rows_to_ipc,
)
from labelformer_core.config import require_at_least, to_dict
from labelformer_core.detection.infer import DetectorChoice, load_detector
from labelformer_core.io.av2 import AV2Log, LogListing, discover_logs
from labelformer_core.io.labelled_dataset import (
    ManifestRow,
    check_output_is_own,
    check_output_location,
    check_outputs_apart,
    check_writable,
    finish_output,
    start_output,
)
from labelformer_core.io.lease import OutputLease
from labelformer_core.io.schemas import MANIFEST as MANIFEST_SCHEMA
from labelformer_core.io.schemas import POSES_FILE
from labelformer_core.provenance import (
    Fingerprint,
    code_version,
    config_hash,
    file_digest,
    fingerprint_from_record,
    input_fingerprint,
    to_record,
)
from labelformer_core.refinement.refine import RefinerChoice
from labelformer_core.tracking.tracker import TrackerConfig
from workflows import faults
from workflows.faults import FaultPlan
from workflows.ray_env import (
    RayConfig,
    StageResources,
    absolute_url,
    actor_pool,
    check_ray_address,
    init_ray,
    tolerate_actor_init_failures,
)
from workflows.refine import refine_log

logger = logging.getLogger(__name__)

DOMAINS = ("urban", "highway")


@dataclass(frozen=True)
class AutolabelConfig:
    """Auto-label AV2-layout snippets (labelled or not): detect, track, refine, write."""

    input: str = ""
    output: str = ""
    domain: Literal["urban", "highway"] = "urban"  # picks the shipped checkpoints
    detector: DetectorChoice = field(default_factory=DetectorChoice)
    refiner: RefinerChoice = field(default_factory=RefinerChoice)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    # two detect actors and one refine actor: the detect stage is ~2x the refine stage's work per
    # snippet, so on 2 cores this keeps both cores busy (benchmarks/autolabel_throughput.py)
    detect: StageResources = field(default_factory=lambda: StageResources(num_actors=2))
    refine: StageResources = field(default_factory=StageResources)
    initial_output: str = ""  # also commit the unrefined first-stage labels here (for comparison)
    batch_size: int = 16  # tracks per refiner batch
    max_frames_per_batch: int = 1200  # padded frames per refiner batch
    ray: RayConfig = field(default_factory=RayConfig)

    def __post_init__(self) -> None:
        if self.domain not in DOMAINS:
            raise ValueError(f"domain must be one of {DOMAINS}, got '{self.domain}'")
        require_at_least(self, {"batch_size": 1, "max_frames_per_batch": 1})

    def outputs(self) -> list[str]:
        return [self.output] + ([self.initial_output] if self.initial_output else [])


def _device(stage: StageResources) -> str:
    return "cuda" if stage.gpus_per_actor > 0 and torch.cuda.is_available() else "cpu"


def _failure(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


@dataclass(frozen=True)
class DetectedSnippet:
    """What the detect stage hands the refine stage for one snippet (a Ray Data row: the track rows
    travel as Arrow IPC bytes, the fingerprint as JSON; ``to_batch`` / ``from_batch`` convert)."""

    log_id: str
    status: Literal["ok", "failed"] = "ok"
    error: str = ""  # which stage failed and why
    fingerprint: Fingerprint | None = None  # the input's, taken before its sweeps were read
    rows_ipc: bytes = b""  # ``rows_to_ipc`` of the snippet's track rows
    n_tracks: int = 0
    seconds_detect: float = 0.0

    @staticmethod
    def to_batch(items: list[DetectedSnippet]) -> dict[str, np.ndarray]:
        cols = {f.name: [getattr(d, f.name) for d in items] for f in dataclasses.fields(DetectedSnippet)}
        cols["fingerprint"] = [json.dumps(to_record(f)) if f is not None else "" for f in cols["fingerprint"]]
        return {k: np.asarray(v, dtype=object if k == "rows_ipc" else None) for k, v in cols.items()}

    @staticmethod
    def from_batch(batch: dict[str, np.ndarray]) -> list[DetectedSnippet]:
        items = []
        for i in range(len(batch["log_id"])):
            fingerprint = str(batch["fingerprint"][i])
            items.append(
                DetectedSnippet(
                    log_id=str(batch["log_id"][i]),
                    status=str(batch["status"][i]),
                    error=str(batch["error"][i]),
                    fingerprint=fingerprint_from_record(json.loads(fingerprint)) if fingerprint else None,
                    rows_ipc=bytes(batch["rows_ipc"][i]),
                    n_tracks=int(batch["n_tracks"][i]),
                    seconds_detect=float(batch["seconds_detect"][i]),
                )
            )
        return items


class DetectAndGroup:
    """Ray Data UDF: the detector is loaded once; one snippet per call -> its track rows (IPC bytes)."""

    def __init__(self, cfg: AutolabelConfig, fault_plan: FaultPlan | None = None) -> None:
        faults.on_detect_init(fault_plan)
        torch.set_num_threads(cfg.detect.threads_per_actor)
        self.cfg = cfg
        self.detector = load_detector(cfg.detector.path(cfg.domain))

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        return DetectedSnippet.to_batch([self.detect(str(log_id)) for log_id in batch["log_id"]])

    def detect(self, log_id: str) -> DetectedSnippet:
        t0 = time.perf_counter()
        fingerprint = None
        try:
            log = AV2Log.open(self.cfg.input, log_id)
            fingerprint = input_fingerprint(log)  # before the sweeps are read
            rows = detect_and_group(self.detector, log, self.cfg.tracker)
            return DetectedSnippet(
                log_id,
                fingerprint=fingerprint,
                rows_ipc=rows_to_ipc(rows),
                n_tracks=len(rows),
                seconds_detect=time.perf_counter() - t0,
            )
        except Exception as err:  # recorded in the manifest; the other snippets go on
            error = f"detect: {_failure(err)}"
            logger.warning("snippet %s failed in detect + track: %s", log_id, error)
            return DetectedSnippet(
                log_id, "failed", error, fingerprint, seconds_detect=time.perf_counter() - t0
            )


class RefineAndCommit:
    """Ray Data UDF: the refiner is loaded once; one snippet per call -> refined, committed, a manifest row."""

    def __init__(self, cfg: AutolabelConfig, label_hash: str, fault_plan: FaultPlan | None = None) -> None:
        torch.set_num_threads(cfg.refine.threads_per_actor)
        self.cfg, self.fault_plan = cfg, fault_plan
        self.device = _device(cfg.refine)
        self.refiner = cfg.refiner.load(cfg.domain, self.device)
        self.confidence = cfg.refiner.load_confidence(cfg.domain)
        self.config_hash, self.code_version = label_hash, code_version()

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        rows = [self.refine_and_commit(d) for d in DetectedSnippet.from_batch(batch)]
        return {name: np.asarray([getattr(r, name) for r in rows]) for name in MANIFEST_SCHEMA.names}

    def refine_and_commit(self, detected: DetectedSnippet) -> ManifestRow:
        row = ManifestRow(
            log_id=detected.log_id,
            status=detected.status,
            error=detected.error,
            n_tracks=detected.n_tracks,
            input_fingerprint=detected.fingerprint.digest if detected.fingerprint else "",
            config_hash=self.config_hash,
            code_version=self.code_version,
            seconds_detect=detected.seconds_detect,
            seconds_refine=0.0,
            seconds_write=0.0,
        )
        if not row.ok:
            return row
        try:
            return self._refine_and_commit(row, rows_from_ipc(detected.rows_ipc), detected.fingerprint)
        except Exception as err:
            row = dataclasses.replace(row, status="failed", error=f"refine: {_failure(err)}", n_boxes=0)
            logger.warning("snippet %s failed in refine + write: %s", row.log_id, row.error)
            return row

    def _refine_and_commit(self, row: ManifestRow, track_rows: list, fingerprint: Fingerprint) -> ManifestRow:
        """Refine ``track_rows`` and commit them (with the manifest ``row`` and the input's
        ``fingerprint`` as the commit record) -> ``row`` with its counts and times."""
        log = AV2Log.open(self.cfg.input, row.log_id)
        t0 = time.perf_counter()
        cuboids = refine_log(self.cfg, self.refiner, self.confidence, track_rows, log)
        t1 = time.perf_counter()
        row = dataclasses.replace(row, n_boxes=len(cuboids), seconds_refine=t1 - t0)
        # a resumed run reports the write as unknown: it is measured only after the record is written
        record = {**row.to_record(), **to_record(fingerprint), "seconds_write": None}
        if self.cfg.initial_output:  # before the labels: a committed snippet has both
            initial = refined_cuboids(None, track_rows, log, method="none")
            commit_auto_labels(self.cfg.initial_output, log, initial, {**record, "n_boxes": len(initial)})
        commit_auto_labels(
            self.cfg.output,
            log,
            cuboids,
            record,
            on_written=lambda: faults.on_written(self.fault_plan, row.log_id),
        )
        faults.on_committed(self.fault_plan, row.log_id)
        return dataclasses.replace(row, seconds_write=time.perf_counter() - t1)


def _warn_if_fitted_for_others(confidence: str, detector: str, refiner: str) -> None:
    """A confidence model predicts the IoU of one detector + refiner's boxes: say where it meets others."""
    fitted = json.loads(Path(confidence).read_text()).get("provenance", {})
    for name, path in (("detector", detector), ("refiner", refiner)):
        if fitted.get(name) and fitted[name] != file_digest(path):
            logger.warning(
                "autolabel: %s was fitted for another %s than %s: its scores are less well calibrated "
                "(labelformer train-confidence fits one for this pair)",
                confidence,
                name,
                path,
            )


def label_config_hash(cfg: AutolabelConfig) -> str:
    """What defines the labels (not where or how fast they are made): checkpoint digests, method,
    domain, tracker and refiner batching."""
    refiner = None if cfg.refiner.method == "none" else file_digest(cfg.refiner.path(cfg.domain))
    confidence = cfg.refiner.confidence_path(cfg.domain)
    return config_hash(
        {
            "detector": file_digest(cfg.detector.path(cfg.domain)),
            "refiner": [
                cfg.refiner.method,
                refiner,
                cfg.refiner.min_track_frames,
                cfg.refiner.static_max_travel_m,
                *(["mirror_average"] if cfg.refiner.mirror_average else []),
            ],
            "confidence": None if confidence is None else file_digest(confidence),
            "tracker": to_dict(cfg.tracker),
            "batching": [cfg.batch_size, cfg.max_frames_per_batch],
            "initial_output": bool(cfg.initial_output),
        }
    )


def done_snippets(cfg: AutolabelConfig, logs: list[str], label_hash: str) -> dict[str, ManifestRow]:
    """log id -> its commit record, for the snippets already committed (in every output) with this
    config and the same input content (files unchanged since they were hashed are not re-read)."""
    done = {}
    for log_id in logs:
        records = [read_commit_record(out, log_id) for out in cfg.outputs()]
        record = records[0]
        if any(r is None or r.get("config_hash") != label_hash for r in records):
            continue
        cached = fingerprint_from_record(record)
        try:
            fingerprint = input_fingerprint(AV2Log.open(cfg.input, log_id), cached)
        except Exception:  # a broken input is redone, and fails with its message
            continue
        if all(r.get("input_fingerprint") == fingerprint.digest for r in records):
            done[log_id] = ManifestRow.from_record(record)
    return done


def _absolute(cfg: AutolabelConfig) -> AutolabelConfig:
    """Local paths made absolute: Ray workers (and `ray job submit`) run in another directory. The
    files ``auto`` picks are pinned first (the confidence model before the refiner's checkpoint,
    which decides it)."""
    confidence = cfg.refiner.confidence_path(cfg.domain)
    refiner = dataclasses.replace(cfg.refiner, confidence=absolute_url(confidence) if confidence else "none")
    if cfg.refiner.method != "none":
        refiner = dataclasses.replace(refiner, checkpoint=absolute_url(cfg.refiner.path(cfg.domain)))
    return dataclasses.replace(
        cfg,
        input=absolute_url(cfg.input),
        output=absolute_url(cfg.output),
        initial_output=absolute_url(cfg.initial_output) if cfg.initial_output else "",
        detector=dataclasses.replace(cfg.detector, checkpoint=absolute_url(cfg.detector.path(cfg.domain))),
        refiner=refiner,
    )


def preflight(cfg: AutolabelConfig, uses_ray: bool) -> tuple[AutolabelConfig, LogListing]:
    """Every check that can refuse the run, before it changes anything but creating the outputs:
    the inputs, where the outputs are, the checkpoints, the cluster, that the outputs are writable."""
    if not cfg.input or not cfg.output:
        raise ValueError("autolabel needs input=<folder or URL of AV2 logs> and output=<folder or URL>")
    cfg = _absolute(cfg)
    listing = discover_logs(cfg.input)
    if not listing.logs and not listing.rejected:
        raise ValueError(f"no AV2 logs in {cfg.input} (a log is a folder with {POSES_FILE})")
    keys = ["output"] + (["initial_output"] if cfg.initial_output else [])
    every_log = listing.logs + list(listing.rejected)
    for key, out in zip(keys, cfg.outputs()):
        check_output_location(out, cfg.input, every_log, key)
        check_output_is_own(out, key)
    if cfg.initial_output:
        check_outputs_apart(cfg.output, cfg.initial_output, "output", "initial_output")
    load_detector(cfg.detector.path(cfg.domain))  # fail here, clearly, rather than in every actor
    cfg.refiner.load(cfg.domain)
    cfg.refiner.load_confidence(cfg.domain)
    if uses_ray:
        check_ray_address(cfg.ray)
    for key, out in zip(keys, cfg.outputs()):
        check_writable(out, key)
    return cfg, listing


Execute = Callable[[AutolabelConfig, str, list[str]], list[ManifestRow]]


def _labelling_run(cfg: AutolabelConfig, execute: Execute, uses_ray: bool) -> list[ManifestRow]:
    """Pre-flight, lease the outputs, skip what is done, ``execute`` the rest, then make each output
    tell the truth (``finish_output``); returns the manifest rows (sorted by log id)."""
    cfg, listing = preflight(cfg, uses_ray)
    with contextlib.ExitStack() as leases:
        for out in cfg.outputs():
            leases.enter_context(OutputLease.acquire(out, job="autolabel"))
        label_hash = label_config_hash(cfg)
        refiner = cfg.refiner.path(cfg.domain) if cfg.refiner.method != "none" else "first stage kept"
        detector = cfg.detector.path(cfg.domain)
        logger.info("autolabel: detector %s, refiner %s (%s)", detector, cfg.refiner.method, refiner)
        confidence = cfg.refiner.confidence_path(cfg.domain)
        logger.info("autolabel: box scores %s", confidence or "the tracker's (no confidence model)")
        if confidence:
            _warn_if_fitted_for_others(confidence, detector, cfg.refiner.path(cfg.domain))
        for out in cfg.outputs():
            start_output(out)
        done = done_snippets(cfg, listing.logs, label_hash)
        todo = [lid for lid in listing.logs if lid not in done]
        logger.info(
            "autolabel: %d snippets, %d already committed (skipped), %d to do, %d not readable as logs",
            len(listing.logs),
            len(done),
            len(todo),
            len(listing.rejected),
        )
        t0 = time.perf_counter()
        rows = execute(cfg, label_hash, todo) if todo else []
        rejected = [
            ManifestRow(lid, "failed", f"open: {why}", config_hash=label_hash)
            for lid, why in listing.rejected.items()
        ]
        manifest = sorted(rows + list(done.values()) + rejected, key=lambda r: r.log_id)
        for out in cfg.outputs():
            finish_output(out, manifest)
    _log_summary(manifest, time.perf_counter() - t0)
    return manifest


def _on_ray(cfg: AutolabelConfig, label_hash: str, todo: list[str]) -> list[ManifestRow]:
    plan = FaultPlan.from_env()  # None unless a fault-injection test set it
    plan = dataclasses.replace(plan, driver_pid=os.getpid()) if plan is not None else None
    init_ray(cfg.ray)
    tolerate_actor_init_failures()
    ds = ray.data.from_items([{"log_id": lid} for lid in todo], override_num_blocks=len(todo))
    ds = actor_pool(ds, DetectAndGroup, {"cfg": cfg, "fault_plan": plan}, cfg.detect, len(todo))
    refine_kwargs = {"cfg": cfg, "label_hash": label_hash, "fault_plan": plan}
    ds = actor_pool(ds, RefineAndCommit, refine_kwargs, cfg.refine, len(todo))
    return [ManifestRow.from_record(r) for r in ds.take_all()]


def _in_process(cfg: AutolabelConfig, label_hash: str, todo: list[str]) -> list[ManifestRow]:
    detect, refine = DetectAndGroup(cfg), RefineAndCommit(cfg, label_hash)
    return [refine.refine_and_commit(detect.detect(log_id)) for log_id in todo]


def run_autolabel(cfg: AutolabelConfig) -> list[ManifestRow]:
    """The Ray Data pipeline; returns the manifest rows (sorted by log id)."""
    return _labelling_run(cfg, _on_ray, uses_ray=True)


def autolabel_in_process(cfg: AutolabelConfig) -> list[ManifestRow]:
    """The same stages in this process, one snippet after the other, no Ray (the reference run)."""
    return _labelling_run(cfg, _in_process, uses_ray=False)


def _mean(values: list) -> float:
    finite = [float(v) for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def _log_summary(manifest: list[ManifestRow], seconds: float) -> None:
    ok = [r for r in manifest if r.ok]
    logger.info(
        "autolabel: %d snippets (%d failed), %d tracks, %d boxes in %.1f s; per snippet: detect %.1f s, "
        "refine %.1f s, write %.2f s",
        len(manifest),
        len(manifest) - len(ok),
        sum(r.n_tracks for r in ok),
        sum(r.n_boxes for r in ok),
        seconds,
        *(_mean([getattr(r, k) for r in ok]) for k in ("seconds_detect", "seconds_refine", "seconds_write")),
    )
    for r in manifest:
        if not r.ok:
            logger.warning("failed snippet %s: %s", r.log_id, r.error)
