"""The refiners by name: ``labelformer``, ``auto4d``, ``3dal`` (and ``none``, the initialisation),
their ``cpu`` and ``paper`` configs, and how a checkpoint names its model.

A checkpoint's ``config`` is ``{"method": name, **fields}`` as plain data, so it loads with
``torch.load(weights_only=True)`` and rebuilds the right model.
"""

from __future__ import annotations

from torch import nn

from labelformer_core.config import from_dict, to_dict
from labelformer_core.refinement.auto4d import Auto4D, Auto4DConfig
from labelformer_core.refinement.labelformer import CPU, PAPER, LabelFormer, LabelFormerConfig
from labelformer_core.refinement.point_encoder import PointEncoderConfig
from labelformer_core.refinement.threedal import ThreeDAL, ThreeDALConfig

METHODS = ("none", "labelformer", "auto4d", "3dal")
_MODELS = {
    "labelformer": (LabelFormer, LabelFormerConfig),
    "auto4d": (Auto4D, Auto4DConfig),
    "3dal": (ThreeDAL, ThreeDALConfig),
}


def check_method(method: str) -> str:
    if method not in METHODS:
        raise ValueError(f"unknown refiner method '{method}' ({', '.join(METHODS)})")
    return method


def refiner_config(method: str, size: str = "cpu"):
    """The named config of a learned refiner: ``size`` is ``cpu`` or ``paper``."""
    if check_method(method) == "none":
        raise ValueError("refiner method 'none' has no model")
    if size not in ("cpu", "paper"):
        raise ValueError(f"unknown refiner size '{size}' (cpu, paper)")
    if method == "labelformer":
        return CPU if size == "cpu" else PAPER
    points = CPU.points if size == "cpu" else PointEncoderConfig()
    d = CPU.d_model if size == "cpu" else PAPER.d_model
    cls = _MODELS[method][1]
    if method == "auto4d":  # cpu: the motion branch's window copies of dense frames capped (auto4d.py)
        return cls(d_model=d, points=points, max_points_per_frame=1024 if size == "cpu" else 0)
    if method == "3dal":
        return cls(d_model=d, points=points, even_points=True)
    return cls(d_model=d, points=points)


def method_of(model: nn.Module) -> str:
    core = getattr(model, "module", model)
    for name, (cls, _) in _MODELS.items():
        if isinstance(core, cls):
            return name
    raise TypeError(f"not a refiner: {type(core).__name__}")


def model_config_dict(model: nn.Module) -> dict:
    core = getattr(model, "module", model)
    return {"method": method_of(core), **to_dict(core.cfg)}


def build_refiner(config: dict) -> nn.Module:
    """A refiner from ``{"method": ..., **config fields}``; a config without ``method`` is LabelFormer's."""
    fields = dict(config)
    method = check_method(fields.pop("method", "labelformer"))
    if method == "none":
        raise ValueError("refiner method 'none' has no model")
    cls, cfg_cls = _MODELS[method]
    return cls(from_dict(cfg_cls, fields, f"{method} checkpoint config"))
