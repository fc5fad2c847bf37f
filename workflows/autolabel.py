"""``labelformer autolabel``: raw snippets -> an auto-labelled dataset, as a Ray Data pipeline.

    one row per snippet
      -> DetectAndGroup actors  (detector loaded once per actor; sweeps streamed per snippet):
                                 detect, track, per-object track rows with their cropped points
      -> RefineAndCommit actors (refiner loaded once per actor; tracks batched by length):
                                 refine, commit <output>/<log_id>/ all or nothing
      -> the driver writes <output>/manifest.parquet (one row per input snippet), then _SUCCESS

A snippet that fails (a broken file, a crash in a stage) is recorded in the manifest as ``failed``
with its error and nothing of it is written; the other snippets go on. Rerunning on the same output
skips every snippet whose commit record matches its input fingerprint and the labelling config
(detector and refiner checkpoint digests, method, tracker, batching) and redoes the rest. The core stages are
``labelformer_core/autolabel.py``; ``autolabel_in_process`` runs them without Ray.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import ray
import torch

from labelformer_core.autolabel import (
    code_version,
    commit_auto_labels,
    config_hash,
    detect_and_group,
    file_digest,
    input_fingerprint,
    read_commit_record,
    refined_cuboids,
    rows_from_ipc,
    rows_to_ipc,
)
from labelformer_core.config import to_dict
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.io.fs import join, remove_stale_temps, resolve, temp_sibling
from labelformer_core.refinement.refine import RefinerChoice
from labelformer_core.tracking.tracker import TrackerConfig
from workflows import faults
from workflows.faults import FaultPlan
from workflows.ray_env import RayConfig, absolute_url, init_ray, tolerate_actor_init_failures
from workflows.train_detector import load_detector

logger = logging.getLogger(__name__)

MANIFEST_FILE = "manifest.parquet"
SUCCESS_FILE = "_SUCCESS"
DOMAINS = ("urban", "highway")
MANIFEST_SCHEMA = pa.schema(
    [
        ("log_id", pa.string()),
        ("status", pa.string()),  # ok | failed
        ("error", pa.string()),
        ("n_tracks", pa.int64()),
        ("n_boxes", pa.int64()),
        ("input_fingerprint", pa.string()),
        ("config_hash", pa.string()),
        ("code_version", pa.string()),
        ("seconds_detect", pa.float64()),
        ("seconds_refine", pa.float64()),
        ("seconds_write", pa.float64()),
    ]
)


@dataclass(frozen=True)
class DetectorChoice:
    checkpoint: str = ""  # "": the shipped <models_dir>/detector_<domain>.pt
    models_dir: str = "models"

    def path(self, domain: str) -> str:
        return self.checkpoint or join(self.models_dir, f"detector_{domain}.pt")


@dataclass(frozen=True)
class StageResources:
    """One actor pool: its size and each actor's share of a node."""

    num_actors: int = 1
    cpus_per_actor: float = 0.5  # fractional: two pools and Ray Data's own tasks fit on 2 cores
    gpus_per_actor: float = 0.0  # > 0 on a GPU cluster (the refiner)
    threads_per_actor: int = 1


@dataclass(frozen=True)
class AutolabelConfig:
    """Auto-label AV2-layout snippets (labelled or not): detect, track, refine, write."""

    input: str = ""
    output: str = ""
    domain: str = "urban"  # urban | highway: picks the shipped checkpoints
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


def _device(stage: StageResources) -> str:
    return "cuda" if stage.gpus_per_actor > 0 and torch.cuda.is_available() else "cpu"


def _failure(err: BaseException) -> str:
    return f"{type(err).__name__}: {err}"


class DetectAndGroup:
    """Ray Data UDF: the detector is loaded once; one snippet per call -> its track rows (IPC bytes)."""

    def __init__(self, cfg: AutolabelConfig, fault_plan: FaultPlan | None = None) -> None:
        faults.on_detect_init(fault_plan)
        torch.set_num_threads(cfg.detect.threads_per_actor)
        self.cfg = cfg
        self.detector = load_detector(cfg.detector.path(cfg.domain))

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out: dict[str, list] = {
            k: [] for k in ("log_id", "status", "error", "fingerprint", "rows", "n_tracks", "seconds_detect")
        }
        for log_id in batch["log_id"]:
            t0 = time.perf_counter()
            status, error, fingerprint, data, n = "ok", "", "", b"", 0
            try:
                log = AV2Log.open(self.cfg.input, str(log_id))
                fingerprint = input_fingerprint(log)
                rows = detect_and_group(self.detector, log, self.cfg.tracker)
                data, n = rows_to_ipc(rows), len(rows)
            except Exception as err:  # recorded in the manifest; the other snippets go on
                status, error = "failed", f"detect: {_failure(err)}"
                logger.warning("snippet %s failed in detect + track: %s", log_id, error)
            for k, v in zip(
                out, (str(log_id), status, error, fingerprint, data, n, time.perf_counter() - t0)
            ):
                out[k].append(v)
        return {k: np.asarray(v, dtype=object if k in ("rows",) else None) for k, v in out.items()}


class RefineAndCommit:
    """Ray Data UDF: the refiner is loaded once; one snippet per call -> refined, committed, a manifest row."""

    def __init__(self, cfg: AutolabelConfig, label_hash: str, fault_plan: FaultPlan | None = None) -> None:
        torch.set_num_threads(cfg.refine.threads_per_actor)
        self.cfg, self.fault_plan = cfg, fault_plan
        self.device = _device(cfg.refine)
        self.refiner = cfg.refiner.load(cfg.domain, self.device)
        self.config_hash, self.code_version = label_hash, code_version()

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        rows_out = []
        for i, log_id in enumerate(batch["log_id"]):
            row = dict(
                log_id=str(log_id), status=str(batch["status"][i]), error=str(batch["error"][i]),
                n_tracks=int(batch["n_tracks"][i]), n_boxes=0, input_fingerprint=str(batch["fingerprint"][i]),
                config_hash=self.config_hash, code_version=self.code_version,
                seconds_detect=float(batch["seconds_detect"][i]), seconds_refine=0.0, seconds_write=0.0,
            )  # fmt: skip
            if row["status"] == "ok":
                try:
                    self._refine_and_commit(row, rows_from_ipc(batch["rows"][i]))
                except Exception as err:
                    row.update(status="failed", error=f"refine: {_failure(err)}", n_boxes=0)
                    logger.warning("snippet %s failed in refine + write: %s", log_id, row["error"])
            rows_out.append(row)
        return {name: np.asarray([r[name] for r in rows_out]) for name in MANIFEST_SCHEMA.names}

    def _refine_and_commit(self, row: dict, track_rows: list) -> None:
        """Refine ``track_rows``, commit (with the manifest ``row`` as the commit record), and fill in
        ``row``'s counts and times."""
        log = AV2Log.open(self.cfg.input, row["log_id"])
        t0 = time.perf_counter()
        cuboids = refined_cuboids(
            self.refiner,
            track_rows,
            log,
            self.cfg.refiner.method,
            self.cfg.batch_size,
            self.cfg.max_frames_per_batch,
        )
        t1 = time.perf_counter()
        row.update(n_boxes=len(cuboids), seconds_refine=t1 - t0)
        # a resumed run reports the write as unknown: it is measured only after the record is written
        if self.cfg.initial_output:  # before the labels: a committed snippet has both
            commit_auto_labels(self.cfg.initial_output, log, refined_cuboids(None, track_rows, log, "none"))
        commit_auto_labels(
            self.cfg.output,
            log,
            cuboids,
            {**row, "seconds_write": None},
            on_written=lambda: faults.on_written(self.fault_plan, row["log_id"]),
        )
        faults.on_committed(self.fault_plan, row["log_id"])
        row["seconds_write"] = time.perf_counter() - t1


def _check(cfg: AutolabelConfig) -> list[str]:
    if not cfg.input or not cfg.output:
        raise ValueError("autolabel needs input=<folder or URL of AV2 logs> and output=<folder or URL>")
    logs = list_logs(cfg.input)
    if not logs:
        raise ValueError(f"no AV2 logs in {cfg.input}")
    load_detector(cfg.detector.path(cfg.domain))  # fail here, clearly, rather than in every actor
    cfg.refiner.load(cfg.domain)
    return logs


def label_config_hash(cfg: AutolabelConfig) -> str:
    """What defines the labels (not where or how fast they are made): checkpoint digests, method,
    domain, tracker and refiner batching."""
    refiner = None if cfg.refiner.method == "none" else file_digest(cfg.refiner.path(cfg.domain))
    return config_hash(
        {
            "detector": file_digest(cfg.detector.path(cfg.domain)),
            "refiner": [cfg.refiner.method, refiner],
            "tracker": to_dict(cfg.tracker),
            "batching": [cfg.batch_size, cfg.max_frames_per_batch],
            "initial_output": bool(cfg.initial_output),
        }
    )


def done_snippets(cfg: AutolabelConfig, logs: list[str], label_hash: str) -> dict[str, dict]:
    """log id -> its commit record, for the snippets already committed with this input and config."""
    done = {}
    for log_id in logs:
        record = read_commit_record(cfg.output, log_id)
        if record is None or record.get("config_hash") != label_hash:
            continue
        try:
            fingerprint = input_fingerprint(AV2Log.open(cfg.input, log_id))
        except Exception:  # a broken input is redone, and fails with its message
            continue
        if record.get("input_fingerprint") == fingerprint:
            done[log_id] = {k: record.get(k) for k in MANIFEST_SCHEMA.names}
    return done


def _absolute(cfg: AutolabelConfig) -> AutolabelConfig:
    """Local paths made absolute: Ray workers (and `ray job submit`) run in another directory."""
    return dataclasses.replace(
        cfg,
        input=absolute_url(cfg.input),
        output=absolute_url(cfg.output),
        initial_output=absolute_url(cfg.initial_output) if cfg.initial_output else "",
        detector=dataclasses.replace(cfg.detector, checkpoint=absolute_url(cfg.detector.path(cfg.domain))),
        refiner=dataclasses.replace(cfg.refiner, checkpoint=absolute_url(cfg.refiner.path(cfg.domain)))
        if cfg.refiner.method != "none"
        else cfg.refiner,
    )


def _prepare(cfg: AutolabelConfig) -> tuple[AutolabelConfig, str, dict[str, dict], list[str]]:
    """Checked config (absolute paths), its label hash, the snippets already done and those to do."""
    cfg = _absolute(cfg)
    logs = _check(cfg)
    label_hash = label_config_hash(cfg)
    _start_output(cfg.output)
    done = done_snippets(cfg, logs, label_hash)
    todo = [lid for lid in logs if lid not in done]
    logger.info(
        "autolabel: %d snippets, %d already committed (skipped), %d to do", len(logs), len(done), len(todo)
    )
    return cfg, label_hash, done, todo


def _actor_pool(
    ds: ray.data.Dataset, udf: type, kwargs: dict, stage: StageResources, n: int
) -> ray.data.Dataset:
    return ds.map_batches(
        udf,
        fn_constructor_kwargs=kwargs,
        batch_size=1,
        compute=ray.data.ActorPoolStrategy(size=max(1, min(stage.num_actors, n))),
        num_cpus=stage.cpus_per_actor,
        num_gpus=stage.gpus_per_actor,
    )


def run_autolabel(cfg: AutolabelConfig) -> list[dict]:
    """The Ray Data pipeline; returns the manifest rows (sorted by log id)."""
    cfg, label_hash, done, todo = _prepare(cfg)
    plan = FaultPlan.from_env()  # None unless a fault-injection test set it
    plan = dataclasses.replace(plan, driver_pid=os.getpid()) if plan is not None else None
    t0 = time.perf_counter()
    rows = []
    if todo:
        init_ray(cfg.ray)
        tolerate_actor_init_failures()
        ds = ray.data.from_items([{"log_id": lid} for lid in todo], override_num_blocks=len(todo))
        ds = _actor_pool(ds, DetectAndGroup, {"cfg": cfg, "fault_plan": plan}, cfg.detect, len(todo))
        refine_kwargs = {"cfg": cfg, "label_hash": label_hash, "fault_plan": plan}
        ds = _actor_pool(ds, RefineAndCommit, refine_kwargs, cfg.refine, len(todo))
        rows = ds.take_all()
    manifest = sorted(rows + list(done.values()), key=lambda r: r["log_id"])
    _finish_output(cfg.output, manifest, time.perf_counter() - t0)
    return manifest


def autolabel_in_process(cfg: AutolabelConfig) -> list[dict]:
    """The same stages in this process, one snippet after the other, no Ray (the reference run)."""
    cfg, label_hash, done, todo = _prepare(cfg)
    t0 = time.perf_counter()
    rows = []
    if todo:
        detect, refine = DetectAndGroup(cfg), RefineAndCommit(cfg, label_hash)
        for log_id in todo:
            out = refine(detect({"log_id": np.asarray([log_id])}))
            rows.append({k: v[0].item() if hasattr(v[0], "item") else v[0] for k, v in out.items()})
    manifest = sorted(rows + list(done.values()), key=lambda r: r["log_id"])
    _finish_output(cfg.output, manifest, time.perf_counter() - t0)
    return manifest


def _mean(values: list) -> float:
    finite = [float(v) for v in values if v is not None and np.isfinite(v)]
    return float(np.mean(finite)) if finite else float("nan")


def _start_output(out_url: str) -> None:
    """A run in progress has no _SUCCESS (an older run's is removed first), nor the uncommitted
    leftovers of a run that crashed."""
    fs, root = resolve(out_url)
    fs.makedirs(root, exist_ok=True)
    if fs.exists(join(root, SUCCESS_FILE)):
        fs.rm(join(root, SUCCESS_FILE))
    _remove_stale_temps(fs, root)


def _remove_stale_temps(fs, root: str) -> None:
    for name in remove_stale_temps(fs, root):
        logger.info("removed %s: the uncommitted output of a writer that crashed", name)


def _finish_output(out_url: str, manifest: list[dict], seconds: float) -> None:
    fs, root = resolve(out_url)
    _remove_stale_temps(fs, root)  # an actor killed mid-commit in this run (its snippet was redone)
    table = pa.Table.from_pylist(
        [{k: r[k] for k in MANIFEST_SCHEMA.names} for r in manifest], schema=MANIFEST_SCHEMA
    )
    path = join(root, MANIFEST_FILE)
    tmp = temp_sibling(path)
    with fs.open(tmp, "wb") as f:
        pq.write_table(table, f)
    fs.mv(tmp, path)
    with fs.open(join(root, SUCCESS_FILE), "wb") as f:
        f.write(b"")
    ok = [r for r in manifest if r["status"] == "ok"]
    logger.info(
        "autolabel: %d snippets (%d failed), %d tracks, %d boxes in %.1f s; per snippet: detect %.1f s, "
        "refine %.1f s, write %.2f s",
        len(manifest), len(manifest) - len(ok), sum(r["n_tracks"] for r in ok), sum(r["n_boxes"] for r in ok), seconds,
        *(_mean([r[k] for r in ok]) for k in ("seconds_detect", "seconds_refine", "seconds_write")),
    )  # fmt: skip
    for r in manifest:
        if r["status"] != "ok":
            logger.warning("failed snippet %s: %s", r["log_id"], r["error"])
