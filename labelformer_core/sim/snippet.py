"""One simulated snippet, procedural or replayed from a real log, written as a labelled AV2 log."""

from __future__ import annotations

from dataclasses import dataclass

from labelformer_core.io.av2 import AV2Log, check_log_id
from labelformer_core.io.av2_map import copy_log_map
from labelformer_core.io.fs import committed_dir
from labelformer_core.sim.replay import replay_scenario
from labelformer_core.sim.scenes import make_scenario
from labelformer_core.sim.sensor import rig_by_name
from labelformer_core.sim.simulate import simulate_log


@dataclass(frozen=True)
class SnippetResult:
    log_id: str
    num_sweeps: int
    num_points: int
    num_actors: int


def simulate_snippet(
    out_url: str,
    log_id: str,
    seed: int,
    *,
    preset: str = "urban",
    sensor: str | None = None,
    duration_s: float = 15.0,
    replay_root: str | None = None,
    replay_log_id: str | None = None,
) -> SnippetResult:
    """Simulate one snippet into ``out_url/log_id``. ``sensor`` defaults to ``av2`` for urban and
    replay, ``highway128`` for highway. With ``replay_root`` the actors come from that real log."""
    check_log_id(log_id)
    rig = rig_by_name(sensor or ("highway128" if preset == "highway" and replay_root is None else "av2"))
    source = AV2Log.open(replay_root, replay_log_id or log_id) if replay_root is not None else None
    if source is not None:
        scenario = replay_scenario(source, seed, log_id=log_id)
    else:
        scenario = make_scenario(preset, seed, duration_s, log_id)
    # write into a hidden folder, then move it into place: a crash leaves no half-written log
    with committed_dir(out_url, log_id) as tmp:
        points = simulate_log(scenario, rig, out_url, folder=tmp)
        if source is not None:  # a replay keeps its log's map, as the first stage reads it
            copy_log_map(source, out_url, tmp)
    return SnippetResult(log_id, len(scenario.timestamps_ns), points, len(scenario.actors.track_uuid))
