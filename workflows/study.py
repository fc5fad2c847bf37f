"""``labelformer study``: do the auto-labels make a better detector? (paper §4, Table 4)

Every step is one of the project's own jobs, run in order, each on the previous one's output:

    data         a labelled train set, a held-back labelled validation set, an unlabelled set: each a
                 folder / URL of AV2 logs (your own) or simulated here
    train        the first-stage detector, then every refiner, on the labelled train set only
    label        the unlabelled set: the first stage once (detect + track + group, as `labelformer
                 autolabel` does), then each labeller refines its track rows ("none": the first
                 stage's boxes). Annotations of the unlabelled set (the simulator always writes them) are
                 never read to label it; where they exist they only score the labels
    downstream   the same detector architecture and schedule, for each seed, on the labelled set
                 alone and on the labelled set + each labeller's auto-labelled set
    evaluate     each downstream detector on the validation set: AP at BEV IoU 0.5 / 0.7 / 0.8, mean
    report       ``report`` (markdown, Table 4's layout, mean +- std over seeds) and a JSON beside it
                 with every per-seed number and the exact config

Each finished step leaves ``<out>/steps/<step>.json`` with the settings it ran with (its upstream
steps' settings included); a rerun reuses every step whose settings are unchanged, so a study cut
short resumes at its first unfinished step and changing one labeller redoes only what depends on it.
"""

from __future__ import annotations

import dataclasses
import logging
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar, Literal

from labelformer_core.config import to_dict
from labelformer_core.detection.infer import DetectorChoice, load_detector
from labelformer_core.detection.train import DetectorTrainConfig
from labelformer_core.evaluation.evaluate import EvalConfig, evaluate, evaluate_detector
from labelformer_core.io.av2 import AV2Log, list_logs
from labelformer_core.provenance import file_digest, listing_digest
from labelformer_core.refinement.refine import RefinerChoice
from labelformer_core.refinement.train import RefinerTrainConfig
from workflows.first_stage import FirstStageConfig, run_first_stage
from workflows.ray_env import RayConfig, absolute_url
from workflows.ray_train import TrainerResources
from workflows.refine import RefineConfig, run_refine
from workflows.simulate import SimulateConfig, run_simulate
from workflows.study_report import LABELLED_ONLY, TRUTH, write_report
from workflows.study_results import store_report, stored_report, stored_seconds
from workflows.train_detector import AutoLabelled, DetectorSetup, TrainDetectorConfig, run_train_detector
from workflows.train_refiner import TrainRefinerConfig, run_train_refiner

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class StudyData:
    """The study's three sets, each a folder or fsspec URL of AV2 logs (your own data: the labelled
    ones with ``annotations.feather``) or a number of snippets to simulate (``preset`` scenes,
    ``duration_s`` each; seeds never shared between sets)."""

    labelled_train: int | str = 20
    labelled_val: int | str = 6
    unlabelled: int | str = 60  # the paper: 150 labelled, 500 auto-labelled
    preset: Literal["urban", "highway"] = "urban"  # simulated sets only
    duration_s: float = 15.0  # simulated sets only
    seed: int = 0  # simulated sets: train seed.., validation seed + 10000.., unlabelled seed + 20000..
    # a folder of labelled AV2 logs (e.g. ../shared/data/av2_sample): the simulator's replay of them
    # (their layouts, trajectories and maps; the project's LiDAR) evaluates every downstream
    # detector a second time, on real scene layouts; "" for none
    replay_from: str = ""

    def __post_init__(self) -> None:
        for name in ("labelled_train", "labelled_val", "unlabelled"):
            value = getattr(self, name)
            if isinstance(value, int) and value < 1:
                raise ValueError(
                    f"{name} must be a folder of AV2 logs or a number of snippets >= 1, got {value}"
                )
            if isinstance(value, str) and not value:
                raise ValueError(f"{name} must be a folder of AV2 logs or a number of snippets >= 1")


@dataclass(frozen=True)
class Labeller:
    """One way to label the unlabelled set: ``none`` (the first stage) or a refiner trained here."""

    method: Literal["none", "auto4d", "3dal", "labelformer"] = "labelformer"
    max_steps: int = 0  # the refiner's training steps (the same training time for every refiner)
    dynamic_only: bool = False  # 3dal: the dynamic branch alone (the paper's highway setting)


@dataclass(frozen=True)
class StudyConfig:
    """The downstream study: auto-label an unlabelled set with each labeller, train the detector on
    labelled + auto-labelled data, and compare detection AP on held-back labelled data."""

    output: str = "out/study"
    moved_keys: ClassVar[dict[str, str]] = {"out": "output", "first_stage_checkpoint": "detector.checkpoint"}
    report: str = "reports/downstream.md"
    data: StudyData = field(default_factory=StudyData)
    # detector.config: the first-stage and the downstream detector's config; detector.checkpoint: a
    # first-stage detector of that config to use instead of training one on the labelled train set
    detector: DetectorSetup = field(default_factory=DetectorSetup)
    first_stage_train: DetectorTrainConfig = field(
        default_factory=lambda: DetectorTrainConfig(max_steps=1000)
    )
    labellers: tuple[Labeller, ...] = (
        Labeller("none"),
        Labeller("auto4d", 1000),
        Labeller("3dal", 500),
        Labeller("labelformer", 1000),
    )
    refiner_model: Literal["cpu", "paper"] = "cpu"
    refiner_train: RefinerTrainConfig = field(default_factory=lambda: RefinerTrainConfig(lr=5e-4))
    downstream_train: DetectorTrainConfig = field(
        default_factory=lambda: DetectorTrainConfig(max_steps=1000, epochs=1000)
    )  # max_steps, not epochs, ends every run: the same schedule whatever the data size
    seeds: tuple[int, ...] = (0, 1, 2)
    eval: EvalConfig = field(
        default_factory=lambda: EvalConfig(roi_x_m=(-60.0, 80.0), roi_y_m=(-40.0, 40.0))
    )  # the detector's region: the study compares detectors, not their range
    eval_frame_stride: int = 1  # the downstream detectors' AP on every n-th validation sweep
    # the ceiling: a detector on the labelled set + the unlabelled set with its own ground truth
    # (what perfect auto-labels would give), when the unlabelled set has annotations
    truth_row: bool = True
    # the learning curve: labelled-only detectors (the first seed) trained for these shorter
    # schedules beside downstream_train.max_steps, to show whether that schedule has converged
    curve_steps: tuple[int, ...] = ()
    resources: TrainerResources = field(default_factory=TrainerResources)
    ray: RayConfig = field(default_factory=RayConfig)

    def __post_init__(self) -> None:
        if not self.seeds:
            raise ValueError("study needs at least one seed")
        if self.eval_frame_stride < 1:
            raise ValueError(f"eval_frame_stride must be >= 1, got {self.eval_frame_stride}")
        end = self.downstream_train.max_steps
        if list(self.curve_steps) != sorted(set(self.curve_steps)) or any(
            not 0 < n < end for n in self.curve_steps
        ):
            raise ValueError(
                f"curve_steps must increase, each in 1..{end - 1} (downstream_train.max_steps "
                f"ends the curve), got {list(self.curve_steps)}"
            )
        methods = [lab.method for lab in self.labellers]
        if len(set(methods)) != len(methods):
            raise ValueError(f"each labeller once: got {methods}")
        for lab in self.labellers:
            RefinerChoice(lab.method)  # an unknown method fails here
            if lab.method != "none" and lab.max_steps <= 0:
                raise ValueError(f"labeller {lab.method} needs max_steps > 0")


@dataclass(frozen=True)
class Artifact:
    """What a study step made and what it depends on. ``settings`` are the settings of the step that
    made it (its upstream steps' included); a later step's settings embed them, so a change upstream
    redoes everything downstream of it."""

    path: str  # a folder of AV2 logs, of track rows or labels, or a checkpoint file
    settings: dict
    digest: str = ""  # a checkpoint's content digest (what later steps' settings name it by)
    has_truth: bool = False  # a data set: its logs hold annotations
    quality: dict | None = None  # auto-labels: ``evaluate`` against the set's truth (None: no truth)


class Study:
    """The steps of one study, in order; each reuses its stored result when its settings match."""

    def __init__(self, cfg: StudyConfig) -> None:
        self.cfg = cfg
        self.out = Path(cfg.output).resolve()
        self.steps = self.out / "steps"
        self.seconds: dict[str, float | None] = {}  # step -> its wall time (when it ran, or before)

    def _once(self, name: str, settings: dict, make: Callable[[], dict]) -> dict:
        marker = self.steps / f"{name}.json"
        done = stored_report(marker, settings)
        if done is not None:
            logger.info("study: %s done before, reusing it", name)
            self.seconds[name] = stored_seconds(marker)
            return done
        logger.info("study: %s", name)
        t0 = time.perf_counter()
        result = make()
        self.seconds[name] = time.perf_counter() - t0
        store_report(marker, settings, result, self.seconds[name])
        logger.info("study: %s took %.0f s", name, self.seconds[name])
        return result

    def data_set(self, name: str, spec: int | str, *, seed: int, labelled: bool) -> Artifact:
        """One of the study's sets: ``spec`` a folder / URL of AV2 logs (used as it is) or a number of
        snippets to simulate."""
        return self.simulate(name, spec, seed) if isinstance(spec, int) else folder_set(spec, name, labelled)

    def simulate(self, name: str, count: int, seed: int) -> Artifact:
        d = self.cfg.data
        path = self.out / "data" / name
        settings = {"preset": d.preset, "duration_s": d.duration_s, "count": count, "seed": seed}

        def make() -> dict:
            shutil.rmtree(path, ignore_errors=True)
            cfg = SimulateConfig(
                output=str(path),
                preset=d.preset,
                num_snippets=count,
                seed=seed,
                duration_s=d.duration_s,
                ray=self.cfg.ray,
            )
            run_simulate(cfg)
            return {"path": str(path)}

        made = self._once(f"simulate-{name}", settings, make)
        return Artifact(made["path"], settings, has_truth=True)

    def replay(self, source: str) -> Artifact:
        """The simulator's replay of the labelled AV2 logs of ``source`` (``labelformer simulate
        replay_from=<source>``): an evaluation set on real scene layouts."""
        logs = folder_set(source, "replay-from", labelled=True)
        path = self.out / "data" / "replay"
        settings = {"replay_from": logs.settings, "duration_s": self.cfg.data.duration_s}

        def make() -> dict:
            shutil.rmtree(path, ignore_errors=True)
            cfg = SimulateConfig(
                output=str(path), replay_from=logs.path, duration_s=self.cfg.data.duration_s, ray=self.cfg.ray
            )
            run_simulate(cfg)
            return {"path": str(path)}

        made = self._once("simulate-replay", settings, make)
        return Artifact(made["path"], settings, has_truth=True)

    def train_detector(
        self, name: str, settings: dict, *, train: DetectorTrainConfig, auto: tuple = (), extra: tuple = ()
    ) -> Artifact:
        """A detector on the labelled train set (+ ``auto``: AutoLabelled sets; + ``extra``: more
        folders of labelled logs), exported to models/."""
        path = self.out / "models" / f"{name}.pt"
        settings = {**settings, "detector": self.cfg.detector.preset, "train": to_dict(train)}

        def make() -> dict:
            shutil.rmtree(
                self.out / "runs" / name, ignore_errors=True
            )  # never resume another run's checkpoint
            run_train_detector(
                TrainDetectorConfig(
                    train_data=(settings["train_set"]["path"], *extra),
                    auto_labelled=auto,
                    detector=DetectorSetup(self.cfg.detector.preset),
                    output=str(path),
                    name=name,
                    storage=str(self.out / "runs"),
                    resources=self.cfg.resources,
                    train=train,
                    ray=self.cfg.ray,
                )
            )
            return {"path": str(path), "digest": file_digest(path)}

        made = self._once(f"train-{name}", settings, make)
        return Artifact(made["path"], settings, digest=made["digest"])

    def first_stage(self, name: str, data: Artifact, *, detector: Artifact, labelled: bool) -> Artifact:
        """Track rows of ``data`` (with their associated ground truth when ``labelled``)."""
        path = self.out / "first_stage" / name
        settings = {"data": data.settings, "detector": detector.digest, "labelled": labelled}

        def make() -> dict:
            shutil.rmtree(path, ignore_errors=True)
            run_first_stage(
                FirstStageConfig(
                    input=data.path,
                    output=str(path),
                    detector=DetectorChoice(checkpoint=detector.path),
                    track_rows=True,
                    associate=labelled,
                    ray=self.cfg.ray,
                )
            )
            return {"path": str(path)}

        return Artifact(self._once(f"first-stage-{name}", settings, make)["path"], settings)

    def train_refiner(self, lab: Labeller, tracks: Artifact) -> Artifact:
        path = self.out / "models" / f"{lab.method}.pt"
        train = dataclasses.replace(self.cfg.refiner_train, max_steps=lab.max_steps)
        settings = {
            "tracks": tracks.settings,
            "labeller": to_dict(lab),
            "model": self.cfg.refiner_model,
            "train": to_dict(train),
        }

        def make() -> dict:
            shutil.rmtree(self.out / "runs" / f"refiner-{lab.method}", ignore_errors=True)
            run_train_refiner(
                TrainRefinerConfig(
                    train_data=(tracks.path,),
                    method=lab.method,
                    model=self.cfg.refiner_model,
                    dynamic_only=lab.dynamic_only,
                    output=str(path),
                    name=f"refiner-{lab.method}",
                    storage=str(self.out / "runs"),
                    resources=self.cfg.resources,
                    train=train,
                    ray=self.cfg.ray,
                )
            )
            return {"path": str(path), "digest": file_digest(path)}

        made = self._once(f"train-refiner-{lab.method}", settings, make)
        return Artifact(made["path"], settings, digest=made["digest"])

    def label(
        self, lab: Labeller, *, tracks: Artifact, refiner: Artifact | None, unlabelled: Artifact
    ) -> Artifact:
        """The unlabelled set's auto-labels by ``lab``, and their quality against its truth (when it has one)."""
        path = self.out / "labels" / lab.method
        settings = {"tracks": tracks.settings, "refiner": None if refiner is None else refiner.digest}

        def make() -> dict:
            shutil.rmtree(path, ignore_errors=True)
            checkpoint = "" if refiner is None else refiner.path
            choice = RefinerChoice(lab.method, checkpoint=checkpoint, confidence="none")  # boxes compared
            run_refine(RefineConfig(input=tracks.path, output=str(path), refiner=choice, ray=self.cfg.ray))
            return {"path": str(path)}

        labels = Artifact(self._once(f"label-{lab.method}", settings, make)["path"], settings)
        quality_settings = {"labels": settings, "eval": to_dict(self.cfg.eval)}
        if not unlabelled.has_truth:  # a user's unlabelled logs: nothing to score the labels against
            return labels
        quality = self._once(
            f"quality-{lab.method}",
            quality_settings,
            lambda: evaluate(str(path), unlabelled.path, self.cfg.eval),
        )
        return dataclasses.replace(labels, quality=quality)

    def downstream(
        self,
        variant: str,
        seed: int,
        *,
        base: dict,
        labels: Artifact | None,
        unlabelled: Artifact,
        evals: dict[str, Artifact],
        train: DetectorTrainConfig | None = None,
    ) -> dict[str, dict]:
        """One downstream detector and its AP on each of ``evals`` ({name: labelled set}). Trained on
        the labelled set + ``labels`` (auto-labels of the unlabelled set); on the labelled set alone
        when None; variant ``TRUTH``: + the unlabelled set with its own annotations. ``train``:
        another schedule than ``downstream_train`` (the learning curve)."""
        train = dataclasses.replace(train or self.cfg.downstream_train, seed=seed)
        steps = "" if train.max_steps == self.cfg.downstream_train.max_steps else f"-steps{train.max_steps}"
        name = f"downstream-{variant.replace(' ', '-')}{steps}-seed{seed}"
        auto = () if labels is None else (AutoLabelled(logs=unlabelled.path, labels=labels.path),)
        extra = (unlabelled.path,) if variant == TRUTH else ()
        if variant == TRUTH:  # the unlabelled set's own annotations
            labels_settings = {"truth_of": unlabelled.settings}
        else:
            labels_settings = None if labels is None else labels.settings
        settings = {**base, "labels": labels_settings, "seed": seed}
        model = self.train_detector(name, settings, train=train, auto=auto, extra=extra)
        stride = self.cfg.eval_frame_stride
        results = {}
        for set_name, data in evals.items():
            ap_settings = {
                "model": model.digest,
                "val": data.settings,
                "eval": to_dict(self.cfg.eval),
                "frame_stride": stride,
            }
            step = f"evaluate-{name}" + ("" if set_name == "val" else f"-{set_name}")
            results[set_name] = self._once(
                step,
                ap_settings,
                lambda data=data: evaluate_detector(
                    load_detector(model.path), data.path, self.cfg.eval, stride
                ),
            )
        return results


def folder_set(url: str, name: str, labelled: bool) -> Artifact:
    """A set given as a folder or URL of AV2 logs; its settings (what later steps depend on) are its
    location, log ids and a digest of its files' sizes and times. Labelled sets must hold ground truth."""
    path = absolute_url(url)
    logs = list_logs(path)
    if not logs:
        raise ValueError(f"data.{name.replace('-', '_')}={url}: no AV2 logs there")
    missing = [log_id for log_id in logs if not AV2Log.open(path, log_id).has_annotations]
    if labelled:
        if missing:
            raise ValueError(
                f"data.{name.replace('-', '_')}={url}: a labelled set, but {len(missing)} of its {len(logs)} logs "
                f"have no annotations.feather (e.g. {missing[0]})"
            )
    settings = {"folder": path, "logs": logs, "files": listing_digest(path)}
    return Artifact(path, settings, has_truth=not missing)


def run_study(cfg: StudyConfig) -> Path:
    """The whole study; returns the report's path."""
    study, d = Study(cfg), cfg.data
    train_set = study.data_set("labelled-train", d.labelled_train, seed=d.seed, labelled=True)
    val = study.data_set("labelled-val", d.labelled_val, seed=d.seed + 10_000, labelled=True)
    unlabelled = study.data_set("unlabelled", d.unlabelled, seed=d.seed + 20_000, labelled=False)
    evals = {"val": val} | ({"replay": study.replay(d.replay_from)} if d.replay_from else {})
    base = {"train_set": {"path": train_set.path, **train_set.settings}}
    if cfg.detector.checkpoint:  # absolute: Ray workers run in another directory
        path = absolute_url(cfg.detector.checkpoint)
        detector = Artifact(path, {}, digest=file_digest(path))
    else:
        detector = study.train_detector("first-stage-detector", base, train=cfg.first_stage_train)
    train_tracks = study.first_stage("labelled-train", train_set, detector=detector, labelled=True)
    unlabelled_tracks = study.first_stage("unlabelled", unlabelled, detector=detector, labelled=False)
    labels = {}
    for lab in cfg.labellers:
        refiner = None if lab.method == "none" else study.train_refiner(lab, train_tracks)
        labels[lab.method] = study.label(
            lab, tracks=unlabelled_tracks, refiner=refiner, unlabelled=unlabelled
        )
    if cfg.truth_row and not unlabelled.has_truth:
        logger.info("study: the unlabelled set has no annotations, so no ground-truth (ceiling) row")
    ceiling = {TRUTH: None} if cfg.truth_row and unlabelled.has_truth else {}
    sets = dict(base=base, unlabelled=unlabelled, evals=evals)
    results: dict[str, dict[str, list[dict]]] = {name: {} for name in evals}
    for seed in cfg.seeds:
        for variant, lab in {LABELLED_ONLY: None, **labels, **ceiling}.items():
            for name, ap in study.downstream(variant, seed, labels=lab, **sets).items():
                results[name].setdefault(variant, []).append(ap)
    curve = {}
    for steps in cfg.curve_steps:
        train = dataclasses.replace(cfg.downstream_train, max_steps=steps)
        curve[steps] = study.downstream(LABELLED_ONLY, cfg.seeds[0], labels=None, train=train, **sets)
    curve[cfg.downstream_train.max_steps] = {name: r[LABELLED_ONLY][0] for name, r in results.items()}
    quality = {m: lab.quality for m, lab in labels.items()}
    return write_report(cfg, results, quality, study.seconds, curve=curve if cfg.curve_steps else {})
