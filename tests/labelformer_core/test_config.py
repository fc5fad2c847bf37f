from dataclasses import dataclass, field
from typing import Literal

import pytest

from labelformer_core.config import ConfigError, load_config, parse_override


@dataclass(frozen=True)
class Inner:
    rate: float = 0.1
    name: str = "a"


@dataclass(frozen=True)
class Outer:
    n: int = 1
    mode: Literal["x", "y"] = "x"
    path: str | None = None
    sizes: tuple[int, ...] = (1, 2)
    inner: Inner = field(default_factory=Inner)


def test_defaults_file_and_overrides(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("n: 3\ninner:\n  name: b\n")
    cfg = load_config(Outer, f, ["inner.rate=2", "mode=y", "sizes=[4,5,6]", "path=none"])
    assert cfg == Outer(n=3, mode="y", path=None, sizes=(4, 5, 6), inner=Inner(rate=2.0, name="b"))
    with pytest.raises(AttributeError):
        cfg.n = 5  # frozen


def test_none_is_null_only_where_the_field_admits_it():
    # "path: str | None" takes none as null; "inner.name: str" keeps the word (refiner.method=none)
    cfg = load_config(Outer, None, ["path=none", "inner.name=none"])
    assert cfg.path is None and cfg.inner.name == "none"
    assert load_config(Outer, None, ["path=None"]).path is None
    assert load_config(Outer, None, ["path=nonexistent.yaml"]).path == "nonexistent.yaml"


def test_unknown_keys_are_named(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("inner:\n  rat: 1\n")
    with pytest.raises(ConfigError, match=r"c\.yaml: unknown key 'inner\.rat'"):
        load_config(Outer, f)
    with pytest.raises(ConfigError, match=r"override 'inner\.nme=3': unknown key 'nme'"):
        load_config(Outer, None, ["inner.nme=3"])


def test_wrong_types_are_rejected():
    with pytest.raises(ConfigError, match="'n' = 'abc' must be an integer"):
        load_config(Outer, None, ["n=abc"])
    with pytest.raises(ConfigError, match="must be one of"):
        load_config(Outer, None, ["mode=z"])
    with pytest.raises(ConfigError, match="must look like"):
        parse_override("novalue")


def test_every_shipped_config_loads():
    from jobs._entry import CONFIG_DIR
    from jobs.evaluate import EvaluateJobConfig
    from workflows.autolabel import AutolabelConfig
    from workflows.first_stage import FirstStageConfig
    from workflows.refine import RefineConfig
    from workflows.simulate import SimulateConfig
    from workflows.study import StudyConfig
    from workflows.study_ablations import StudyAblationsConfig
    from workflows.study_refiners import StudyRefinersConfig
    from workflows.train_confidence import TrainConfidenceConfig
    from workflows.train_detector import TrainDetectorConfig
    from workflows.train_refiner import TrainRefinerConfig

    pairs = {
        "simulate": SimulateConfig,
        "train_detector": TrainDetectorConfig,
        "first_stage": FirstStageConfig,
        "evaluate": EvaluateJobConfig,
        "train_refiner": TrainRefinerConfig,
        "refine": RefineConfig,
        "study_ablations": StudyAblationsConfig,
        "study_refiners": StudyRefinersConfig,
        "autolabel": AutolabelConfig,
        "study": StudyConfig,
        "study_small": StudyConfig,
        "train_confidence": TrainConfidenceConfig,
    }
    assert {p.stem for p in CONFIG_DIR.glob("*.yaml")} == set(pairs)
    for name, cls in pairs.items():
        load_config(cls, CONFIG_DIR / f"{name}.yaml")


def test_fixed_length_tuples():
    @dataclass(frozen=True)
    class Roi:
        x: tuple[float, float] = (0.0, 1.0)

    assert load_config(Roi, None, ["x=[-5, 5.5]"]).x == (-5.0, 5.5)
    with pytest.raises(ConfigError, match="needs 2 items"):
        load_config(Roi, None, ["x=[1, 2, 3]"])


def test_exponent_floats_without_a_dot():
    @dataclass(frozen=True)
    class Opt:
        lr: float = 1.0

    assert load_config(Opt, None, ["lr=5e-4"]).lr == 5e-4
    with pytest.raises(ConfigError, match="must be a number"):
        load_config(Opt, None, ["lr=fast"])
