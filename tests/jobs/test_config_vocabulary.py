"""One config vocabulary: a key name means the same thing in every job (the same kind of value, or
the same group), so `detector.checkpoint`, `output`, `ray.address`, ... read alike everywhere."""

import dataclasses
import types
import typing
from typing import Literal, get_args, get_origin, get_type_hints

from jobs.cli import available_jobs
from jobs.evaluate import EvaluateJobConfig
from workflows.autolabel import AutolabelConfig
from workflows.demo import DemoConfig
from workflows.first_stage import FirstStageConfig
from workflows.refine import RefineConfig
from workflows.simulate import SimulateConfig
from workflows.study import StudyConfig
from workflows.study_ablations import StudyAblationsConfig
from workflows.study_refiners import StudyRefinersConfig
from workflows.train_confidence import TrainConfidenceConfig
from workflows.train_detector import TrainDetectorConfig
from workflows.train_refiner import TrainRefinerConfig

JOBS = {
    "autolabel": AutolabelConfig,
    "demo": DemoConfig,
    "evaluate": EvaluateJobConfig,
    "first-stage": FirstStageConfig,
    "refine": RefineConfig,
    "simulate": SimulateConfig,
    "study": StudyConfig,
    "study-ablations": StudyAblationsConfig,
    "study-refiners": StudyRefinersConfig,
    "train-confidence": TrainConfidenceConfig,
    "train-detector": TrainDetectorConfig,
    "train-refiner": TrainRefinerConfig,
}


def _kind(tp) -> str:
    """What kind of value a key takes: Literal choices count as their base type."""
    origin = get_origin(tp)
    if origin is Literal:
        return type(get_args(tp)[0]).__name__
    if origin in (typing.Union, types.UnionType):
        return " | ".join(sorted(_kind(a) for a in get_args(tp)))
    if origin is tuple:
        return "list of " + _kind(get_args(tp)[0])
    return getattr(tp, "__name__", str(tp))


def keys_of(cls, prefix: str = ""):
    hints = get_type_hints(cls)
    for f in dataclasses.fields(cls):
        tp, key = hints[f.name], prefix + f.name
        inner = get_args(tp)[0] if get_origin(tp) is tuple and get_args(tp) else None
        if dataclasses.is_dataclass(tp):
            yield key, "group"
            yield from keys_of(tp, key + ".")
        elif inner is not None and dataclasses.is_dataclass(inner):
            yield key, "list of groups"
            yield from keys_of(inner, key + "[].")
        else:
            yield key, _kind(tp)


def test_every_job_is_listed():
    assert set(JOBS) == set(available_jobs())


def test_a_key_name_has_one_kind_of_value_in_every_job():
    kinds: dict[str, dict[str, str]] = {}
    for job, cls in JOBS.items():
        for key, kind in keys_of(cls):
            kinds.setdefault(key, {})[job] = kind
    clashes = {key: by_job for key, by_job in kinds.items() if len(set(by_job.values())) > 1}
    assert not clashes


def test_shared_spellings():
    for job, cls in JOBS.items():
        keys = dict(keys_of(cls))
        assert "out" not in keys, job  # where a job writes is `output`
        if "detector" in keys:
            assert keys["detector"] == "group" and keys.get("detector.checkpoint") == "str", job


def test_the_usage_line_of_every_job_names_only_keys_it_has():
    import importlib
    import re

    for job, cls in JOBS.items():
        usage = importlib.import_module(f"jobs.{job.replace('-', '_')}").__doc__
        keys = {key.replace("[].", ".") for key, _ in keys_of(cls)}
        named = set(re.findall(r"([a-z_][a-z_.0-9]*)=", usage))
        assert named and named <= keys, (job, named - keys)
