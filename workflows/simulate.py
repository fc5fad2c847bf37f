"""``labelformer simulate``: one Ray Data row per snippet, simulated in parallel by an actor pool.

Each actor builds the sensor rig and compiles the ray caster once (``__init__``) and simulates
one snippet per call. Seeds are derived per snippet from ``seed`` and the snippet index, so the
output is byte-identical for the same config whatever the number of workers.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np

from labelformer_core.io.av2 import list_logs
from labelformer_core.sim import simulate_snippet
from workflows.ray_env import RayConfig, StageResources, map_rows_with_actors

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SimulateConfig:
    """Simulate labelled AV2-layout snippets (procedural scenes or AV2 replay)."""

    output: str = "out/sim"
    moved_keys: ClassVar[dict[str, str]] = {"out": "output"}
    preset: Literal["urban", "highway"] = "urban"
    sensor: Literal["av2", "highway128"] | None = (
        None  # default: av2 for urban/replay, highway128 for highway
    )
    num_snippets: int = 4
    seed: int = 0
    duration_s: float = 15.0
    replay_from: str | None = None  # a folder of AV2 logs: re-sense each of them instead
    simulate: StageResources = field(default_factory=lambda: StageResources(num_actors=2))
    ray: RayConfig = field(default_factory=RayConfig)


def snippet_rows(cfg: SimulateConfig) -> list[dict]:
    if cfg.replay_from is not None:
        logs = list_logs(cfg.replay_from)
        return [
            {"log_id": f"replay-{lid}", "source_log": lid, "seed": cfg.seed * 100_003 + i}
            for i, lid in enumerate(logs)
        ]
    return [
        {"log_id": f"{cfg.preset}-{cfg.seed:04d}-{i:05d}", "source_log": "", "seed": cfg.seed * 100_003 + i}
        for i in range(cfg.num_snippets)
    ]


class SimulateSnippets:
    """Ray Data UDF: one core ``simulate_snippet`` call per row."""

    def __init__(self, cfg: SimulateConfig) -> None:
        self.cfg = cfg

    def __call__(self, batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = {"log_id": [], "num_sweeps": [], "num_points": [], "num_actors": []}
        for log_id, source, seed in zip(batch["log_id"], batch["source_log"], batch["seed"]):
            res = simulate_snippet(
                self.cfg.output,
                str(log_id),
                int(seed),
                preset=self.cfg.preset,
                sensor=self.cfg.sensor,
                duration_s=self.cfg.duration_s,
                replay_root=self.cfg.replay_from,
                replay_log_id=str(source) or None,
            )
            out["log_id"].append(res.log_id)
            out["num_sweeps"].append(res.num_sweeps)
            out["num_points"].append(res.num_points)
            out["num_actors"].append(res.num_actors)
        return {k: np.asarray(v) for k, v in out.items()}


def run_simulate(cfg: SimulateConfig) -> list[dict]:
    """Simulate every snippet of ``cfg``; returns one summary row per snippet, sorted by log id."""
    rows = snippet_rows(cfg)
    if not rows:
        raise ValueError(
            f"nothing to simulate (num_snippets={cfg.num_snippets}, replay_from={cfg.replay_from})"
        )
    results = map_rows_with_actors(rows, SimulateSnippets, {"cfg": cfg}, cfg.ray, cfg.simulate)
    logger.info(
        "simulated %d snippets, %d sweeps, %d points into %s",
        len(results),
        sum(int(r["num_sweeps"]) for r in results),
        sum(int(r["num_points"]) for r in results),
        cfg.output,
    )
    return results
