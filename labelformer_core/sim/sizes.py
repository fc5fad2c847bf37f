"""Actor size statistics measured on real AV2 annotations, and sampling from them.

``av2_sizes.json`` beside this file was made by ``python -m labelformer_core.sim.sizes
../shared/data/av2_sample`` (one median size per track, then mean / std / min / max per category).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from labelformer_core.io.av2 import AV2Log, list_logs

SIZES_FILE = Path(__file__).with_name("av2_sizes.json")


def measure_sizes(root_url: str) -> dict:
    per_cat: dict[str, list[np.ndarray]] = {}
    for log_id in list_logs(root_url):
        cub = AV2Log.open(root_url, log_id).annotations()
        uuids = cub.track_uuid.astype(str)
        for u in np.unique(uuids):
            m = uuids == u
            per_cat.setdefault(str(cub.category[m][0]), []).append(np.median(cub.ego_boxes[m, 3:6], axis=0))
    out = {}
    for cat in sorted(per_cat):
        v = np.array(per_cat[cat])
        out[cat] = {
            "num_tracks": len(v),
            "mean_lwh_m": np.round(v.mean(0), 4).tolist(),
            "std_lwh_m": np.round(v.std(0), 4).tolist(),
            "min_lwh_m": np.round(v.min(0), 4).tolist(),
            "max_lwh_m": np.round(v.max(0), 4).tolist(),
        }
    return out


def load_sizes() -> dict:
    return json.loads(SIZES_FILE.read_text())


def sample_size(rng: np.random.Generator, stats: dict, category: str) -> np.ndarray:
    """(l, w, h) drawn from a normal fitted to the category, clipped to 0.8x min .. 1.2x max seen.
    Categories seen only once get a 5 % spread around that size."""
    s = stats[category]
    mean, std = np.array(s["mean_lwh_m"]), np.array(s["std_lwh_m"])
    std = np.where(std > 0, std, 0.05 * mean)
    return np.clip(rng.normal(mean, std), 0.8 * np.array(s["min_lwh_m"]), 1.2 * np.array(s["max_lwh_m"]))


if __name__ == "__main__":
    SIZES_FILE.write_text(json.dumps(measure_sizes(sys.argv[1]), indent=1) + "\n")
