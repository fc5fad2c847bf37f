"""Where the shipped checkpoints and job configs are.

In a source checkout (and in the working directory ``ray job submit`` uploads) they are the
repository's ``models/`` and ``configs/``; an installed wheel carries them as the packages
``labelformer_models`` and ``labelformer_configs`` (``pyproject.toml`` maps those folders), so a
cluster whose workers ``pip install`` the project finds them too.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

SOURCE_ROOT = Path(__file__).resolve().parents[1]


def _asset_dir(package: str, folder: str) -> Path:
    spec = importlib.util.find_spec(package)
    if spec is not None and spec.submodule_search_locations:
        for location in spec.submodule_search_locations:
            if Path(location).is_dir():
                return Path(location)
    return SOURCE_ROOT / folder


def shipped_models_dir() -> Path:
    """The folder of the shipped checkpoints (``detector_<domain>.pt``, ``<method>_<domain>.pt``)."""
    return _asset_dir("labelformer_models", "models")


def shipped_configs_dir() -> Path:
    """The folder of the jobs' default configs (``<job>.yaml``)."""
    return _asset_dir("labelformer_configs", "configs")
