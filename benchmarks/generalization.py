"""Generalization of one detector checkpoint: simulated urban, the simulator's replay of the real AV2
sample, and the real sweeps themselves, in one table.

    python benchmarks/generalization.py [--detector models/detector_urban.pt] [--sample AV2_FOLDER]
        [--procedural DIR] [--replay DIR] [--work DIR] [--columns procedural replay real real-replay]
        [--frame-stride 1] [--map-roi-m 5] [--map-roi-keep-unmapped] [--no-tracks] [--threads 1] [--json PATH]

Columns (scoring: ``labelformer_core/evaluation/generalization.py``, the detector's region, ego frame):
- ``procedural``: ``procedural val``, simulated urban snippets in ``--procedural`` (made when absent with
  ``labelformer simulate output=DIR preset=urban num_snippets=2 seed=900``, validation seeds).
- ``replay``: ``sample replay``, the simulator's replay of the real sample logs in ``--replay`` (made when
  absent with ``labelformer simulate output=DIR replay_from=SAMPLE``; logs ``replay-<log_id>``).
- ``real``: ``real sweeps``, the 1-2 real LiDAR sweeps of each sample log (``--sample``, default
  ``$LABELFORMER_AV2_SAMPLE`` else ``../shared/data/av2_sample``); the multi-frame input holds only them.
- ``real-replay``: ``same sweeps replayed``, the replay logs restricted to the real sweeps' timestamps,
  so the detector sees the same (missing) context as on the real sweeps.

Rows: recall of >= 20-point vehicles by range, AP@0.5 / AP@0.7, false positives per sweep, the median
offset of the matched boxes along the line of sight within 30 m (positive: too far), the first
stage's track mean IoU and RC@0.7 (``procedural`` and ``replay`` only: detect every sweep, track,
``evaluate``; labels under ``<work>/<column>-labels``) and real / replay AP@0.5. ``--frame-stride``
scores every n-th sweep of ``procedural`` / ``replay``; with tracks every sweep is still detected
(tracking needs them), so it saves detector time only with ``--no-tracks``. Every column scores the
detections the first stage keeps: where a log has its AV2 map (the real logs, their replays), those
within ``--map-roi-m`` of its drivable area (``tracker.map_roi_m``; 0 scores them all;
``--map-roi-keep-unmapped``: also those off the map's extent).

The simulated folders are reused when present; a simulated folder carries ``_generalization_sim.json``
(a digest of ``labelformer_core/sim`` and ``io`` sources), and a warning says when the simulator has
changed since: delete the folder to re-simulate. Default folders under ``out/generalization/``.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import logging
import math
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

import labelformer_core
from labelformer_core.detection.infer import detect_frames, load_detector
from labelformer_core.detection.pointpillars import PointPillars
from labelformer_core.evaluation.evaluate import evaluate
from labelformer_core.evaluation.generalization import GeneralizationResult, score_frame, summarize
from labelformer_core.first_stage import map_region, sweep_poses, tracks_to_cuboids, write_auto_labels
from labelformer_core.geometry.transforms import transform_boxes
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.tracking.tracker import FrameDetections, TrackerConfig, track_objects

REPO = Path(__file__).resolve().parents[1]
DEFAULT_SAMPLE = os.environ.get("LABELFORMER_AV2_SAMPLE", str(REPO.parent / "shared/data/av2_sample"))
COLUMNS = {
    "procedural": "procedural val",
    "replay": "sample replay",
    "real": "real sweeps",
    "real-replay": "same sweeps replayed",
}
TRACK_COLUMNS = ("procedural", "replay")
SIM_STAMP = "_generalization_sim.json"  # beside the logs: the simulator that made them
logger = logging.getLogger("benchmarks.generalization")


@dataclass(frozen=True)
class ColumnResult:
    key: str
    metrics: GeneralizationResult
    num_logs: int
    tracks: dict | None  # evaluate()'s "overall" split, or None
    seconds: float


def sha256_prefix(path: Path, n: int = 12) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()[:n]


def sim_digest() -> str:
    """sha256 prefix of the simulator's sources (``labelformer_core/sim``, ``labelformer_core/io``)."""
    root = Path(labelformer_core.__file__).resolve().parent
    digest = hashlib.sha256()
    for path in sorted(
        p for sub in ("sim", "io") for p in (root / sub).rglob("*") if p.suffix in (".py", ".json")
    ):
        digest.update(path.relative_to(root).as_posix().encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def ensure_simulated(out: Path, args: list[str]) -> str | None:
    """``labelformer simulate output=OUT ARGS`` when ``out`` does not exist: into ``OUT.partial``, renamed
    to ``out`` when it succeeded (an interrupted run leaves no half folder behind), with a stamp of the
    simulator's sources. Returns the stamp's digest (None for a folder made otherwise); warns when the
    simulator changed since."""
    now = sim_digest()
    if out.exists():
        stamp = out / SIM_STAMP
        made_by = json.loads(stamp.read_text())["sim_digest"] if stamp.is_file() else None
        if made_by != now:
            was = f"simulator {made_by}" if made_by else "an unknown simulator (no stamp)"
            print(
                f"warning: {out} was made by {was}, the simulator is now {now}: delete it to re-simulate",
                file=sys.stderr,
            )
        return made_by
    partial = out.with_name(out.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    # this interpreter's own job, so that it runs from a venv that is not activated
    cmd = [sys.executable, "-m", "jobs.simulate", f"output={partial}", *args]
    print(f"simulating: {' '.join(cmd)}", file=sys.stderr, flush=True)
    subprocess.run(cmd, check=True, cwd=REPO)
    (partial / SIM_STAMP).write_text(json.dumps({"command": cmd, "sim_digest": now}))
    partial.rename(out)
    return now


def sweep_subset(log: AV2Log, timestamps_ns: np.ndarray) -> AV2Log:
    """A view of ``log`` that lists only the sweeps at ``timestamps_ns`` (files and poses shared)."""
    stamps = np.unique(np.asarray(timestamps_ns, dtype=np.int64))
    missing = np.setdiff1d(stamps, log.lidar_timestamps_ns)
    if len(missing):
        raise ValueError(f"{log.url} has no sweeps at {missing[:5].tolist()}")
    view = copy.copy(log)
    view.lidar_timestamps_ns = stamps
    return view


def detect_and_track(
    model: PointPillars, log: AV2Log, frame_stride: int, track: bool, tracker: TrackerConfig
) -> tuple[list[tuple[int, np.ndarray, np.ndarray]], list]:
    """(timestamp_ns, ego boxes (D, 7), scores (D,)) of every ``frame_stride``-th sweep, within the
    log map's region of interest as the first stage keeps them (``tracker.map_roi_m``), and the tracks
    (``track_objects`` on the same detections: detect every sweep once) when ``track``."""
    roi = map_region(log, tracker.map_roi_m, tracker.map_roi_keep_unmapped)
    frames = []
    for ts, b, s in detect_frames(model, log, frame_stride=1 if track else frame_stride):
        city = transform_boxes(log.poses.city_SE3_ego(ts), b) if len(b) else np.zeros((0, 7))
        keep = roi.contains(city[:, :2]) if roi is not None else np.ones(len(b), dtype=bool)
        frames.append((ts, b[keep], s[keep], city[keep]))
    scored = [(ts, b, s) for ts, b, s, _ in frames]
    if not track:
        return scored, []
    city = [FrameDetections(ts, c, s) for ts, _, s, c in frames]
    return scored[::frame_stride], track_objects(city, tracker)


def run_column(
    key: str,
    model: PointPillars,
    logs: list[AV2Log],
    truth_root: str,
    work: Path,
    stride: int,
    track: bool,
    tracker: TrackerConfig,
) -> ColumnResult:
    t0 = time.perf_counter()
    labels = work / f"{key}-labels"
    if track:
        shutil.rmtree(labels, ignore_errors=True)
    scores = []
    for log in logs:
        truth = log.annotations()
        frames, tracks = detect_and_track(model, log, stride, track, tracker)
        scores += [score_frame(b, s, truth.at(ts)) for ts, b, s in frames]
        if track:
            write_auto_labels(str(labels), log.log_id, sweep_poses(log), tracks_to_cuboids(tracks, log.poses))
        logger.info("%s: %s, %d sweeps scored, %d tracks", key, log.log_id, len(frames), len(tracks))
    overall = evaluate(str(labels), truth_root)["overall"] if track else None
    return ColumnResult(key, summarize(scores), len(logs), overall, time.perf_counter() - t0)


def column_logs(key: str, args: argparse.Namespace) -> tuple[list[AV2Log], str]:
    """The logs of a column (views for ``real-replay``) and the truth root."""
    if key == "procedural":
        root = str(args.procedural)
        return [AV2Log.open(root, lid) for lid in list_logs(root)], root
    if key == "replay":
        root = str(args.replay)
        return [AV2Log.open(root, lid) for lid in list_logs(root) if lid.startswith("replay-")], root
    real = [AV2Log.open(args.sample, lid) for lid in list_logs(args.sample)]
    if key == "real":
        return real, args.sample
    root = str(args.replay)
    views = [sweep_subset(AV2Log.open(root, f"replay-{r.log_id}"), r.lidar_timestamps_ns) for r in real]
    return views, root


def fmt(v: float | None, digits: int = 2, scale: float = 1.0) -> str:
    return "-" if v is None or math.isnan(v) else f"{scale * v:.{digits}f}"


def table(results: dict[str, ColumnResult]) -> tuple[str, float]:
    keys = list(results)
    lines = ["| | " + " | ".join(COLUMNS[k] for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]

    def row(name: str, cells: list[str]) -> None:
        lines.append(f"| {name} | " + " | ".join(cells) + " |")

    bins = next(iter(results.values())).metrics.recall_by_range
    for b, rb in enumerate(bins):
        cells = []
        for k in keys:
            r = results[k].metrics.recall_by_range[b]
            cells.append(f"{fmt(r.recall)} ({r.count})")
        row(f"recall {rb.lo_m:.0f}-{rb.hi_m:.0f} m (n)", cells)
    for thr in (0.5, 0.7):
        row(f"AP@{thr}", [fmt(results[k].metrics.ap_at(thr)) for k in keys])
    row("FP per sweep", [fmt(results[k].metrics.false_positives_per_sweep) for k in keys])
    row(
        "box offset along the line of sight, 0-30 m (m)",
        [fmt(results[k].metrics.line_of_sight_offset_m) for k in keys],
    )
    tracks = {k: results[k].tracks for k in keys}
    row("track mean IoU (%)", [fmt(t["mean_iou"], 1, 100) if t else "-" for t in tracks.values()])
    row("track RC@0.7 (%)", [fmt(t["rc@0.7"], 1, 100) if t else "-" for t in tracks.values()])
    ratio = float("nan")
    if "real" in results and "real-replay" in results:
        ratio = results["real"].metrics.ap_at(0.5) / results["real-replay"].metrics.ap_at(0.5)
    row("real / replay AP@0.5 ratio", [fmt(ratio) if k == "real" else "-" for k in keys])
    return "\n".join(lines) + "\n", ratio


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--detector", type=Path, default=REPO / "models/detector_urban.pt")
    ap.add_argument("--sample", default=DEFAULT_SAMPLE)
    ap.add_argument("--procedural", type=Path, default=REPO / "out/generalization/procedural-urban-val")
    ap.add_argument("--replay", type=Path, default=REPO / "out/generalization/sample-replay")
    ap.add_argument("--work", type=Path, default=REPO / "out/generalization/work")
    ap.add_argument("--columns", nargs="+", choices=list(COLUMNS), default=list(COLUMNS))
    ap.add_argument("--frame-stride", type=int, default=1)
    ap.add_argument(
        "--map-roi-m",
        type=float,
        default=TrackerConfig().map_roi_m,
        help="the first stage's map region of interest (tracker.map_roi_m; 0: keep every detection)",
    )
    ap.add_argument(
        "--map-roi-keep-unmapped",
        action="store_true",
        help="keep the detections off the map's extent (tracker.map_roi_keep_unmapped=true)",
    )
    ap.add_argument("--no-tracks", action="store_true", help="skip the track rows (first stage + evaluate)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--json", type=Path, default=None)
    return ap


def _payload(args, results: dict, made_by: dict, ratio: float, wall_s: float, t_sim: float) -> dict:
    """The ``--json`` file: every column's metrics, with what made the data and the detector."""
    return {
        "detector": {"path": str(args.detector), "sha256_prefix": sha256_prefix(args.detector)},
        "frame_stride": args.frame_stride,
        "map_roi_m": args.map_roi_m,
        "map_roi_keep_unmapped": args.map_roi_keep_unmapped,
        "sim_digest": {"now": sim_digest(), **{f"{k}_data": v for k, v in made_by.items()}},
        "columns": {
            k: {
                "name": COLUMNS[k],
                "num_logs": r.num_logs,
                "seconds": r.seconds,
                **r.metrics.to_dict(),
                "tracks": r.tracks,
            }
            for k, r in results.items()
        },
        "real_replay_ap50_ratio": None if math.isnan(ratio) else ratio,
        "wall_s": wall_s,
        "simulation_s": t_sim,
    }


def main() -> int:
    ap = _parser()
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if args.frame_stride < 1:
        ap.error("--frame-stride must be >= 1")
    columns = [k for k in COLUMNS if k in args.columns]  # table order
    if any(k != "procedural" for k in columns) and not Path(args.sample).is_dir():
        print(f"no AV2 logs at {args.sample}: pass --sample or set LABELFORMER_AV2_SAMPLE", file=sys.stderr)
        return 2
    args.procedural, args.replay, args.work = (p.resolve() for p in (args.procedural, args.replay, args.work))
    args.sample = str(Path(args.sample).resolve())
    torch.set_num_threads(args.threads)
    t_start = time.perf_counter()
    made_by = {}
    if "procedural" in columns:
        made_by["procedural"] = ensure_simulated(
            args.procedural, ["preset=urban", "num_snippets=2", "seed=900"]
        )
    if {"replay", "real-replay"} & set(columns):
        made_by["replay"] = ensure_simulated(args.replay, [f"replay_from={args.sample}"])
    t_sim = time.perf_counter() - t_start

    model = load_detector(args.detector)
    tracker = TrackerConfig(map_roi_m=args.map_roi_m, map_roi_keep_unmapped=args.map_roi_keep_unmapped)
    results = {}
    for key in columns:
        logs, truth_root = column_logs(key, args)
        stride = args.frame_stride if key in TRACK_COLUMNS else 1
        track = key in TRACK_COLUMNS and not args.no_tracks
        results[key] = run_column(key, model, logs, truth_root, args.work, stride, track, tracker)
        print(f"{key}: {results[key].seconds:.0f} s", file=sys.stderr, flush=True)
    text, ratio = table(results)
    wall_s = time.perf_counter() - t_start

    sha = sha256_prefix(args.detector)
    print(
        f"detector {args.detector} (sha256 {sha}), frame stride {args.frame_stride}, map region of interest "
        f"{args.map_roi_m:g} m ({'keeping' if args.map_roi_keep_unmapped else 'dropping'} what lies off the map), "
        f"{args.threads} threads"
    )
    for k, r in results.items():
        m = r.metrics
        print(
            f"- {COLUMNS[k]}: {r.num_logs} logs, {m.num_sweeps} sweeps, {m.num_vehicles} GT vehicles in the "
            f"region ({m.num_ap_gt} with >= 5 points), {r.seconds:.0f} s"
        )
    sims = ", ".join(f"{k} data by {v or 'unknown (no stamp)'}" for k, v in made_by.items())
    print(f"- simulator now {sim_digest()}" + (f"; {sims}" if sims else ""))
    print(f"- wall {wall_s:.0f} s (simulation {t_sim:.0f} s)\n")
    print(text, end="")
    if args.json:
        out = _payload(args, results, made_by, ratio, wall_s, t_sim)
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2, allow_nan=False, default=float))
        print(f"\nwritten: {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
