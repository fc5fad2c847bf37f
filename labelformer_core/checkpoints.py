"""Reading the project's checkpoints: ``{"model": state_dict, "config": dict}`` written by its own
training jobs, loaded with ``torch.load(weights_only=True)``. Every failure names the file and what
was expected, whatever is wrong with it (missing, a text file, truncated, another kind of model)."""

from __future__ import annotations

from pathlib import Path

import torch


class CheckpointError(ValueError):
    """A checkpoint file is missing, unreadable, or not the kind of checkpoint asked for."""


def read_checkpoint(path: str | Path, kind: str, map_location: str = "cpu") -> dict:
    """The ``{"model", "config"}`` dict of a ``kind`` checkpoint ("detector", "refiner") at ``path``."""
    expected = f"a {kind} checkpoint written by this project's `labelformer train-{kind}` job"
    if not Path(path).is_file():
        raise CheckpointError(f"{kind} checkpoint not found: {path}")
    try:
        state = torch.load(path, weights_only=True, map_location=map_location)
    except Exception as err:  # torch raises KeyError, RuntimeError, UnpicklingError, ... for bad bytes
        size = Path(path).stat().st_size
        raise CheckpointError(
            f"{path}: not a readable PyTorch checkpoint ({size} bytes; truncated or another format?): "
            f"{type(err).__name__}: {str(err)[:200]}; expected {expected}"
        ) from err
    if not isinstance(state, dict) or not {"model", "config"} <= set(state):
        have = sorted(state) if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(f"{path}: holds {have}, expected {expected} (keys 'model' and 'config')")
    return state


def build_error(path: str | Path, kind: str, err: Exception) -> CheckpointError:
    """The error for a checkpoint whose weights or config do not fit this code's ``kind`` model."""
    return CheckpointError(
        f"{path}: not a {kind} checkpoint of this code version ({type(err).__name__}: {str(err)[:300]})"
    )
