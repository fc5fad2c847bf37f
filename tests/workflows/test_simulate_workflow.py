"""The simulate job on a local Ray: parallel output equals the one-actor output byte for byte."""

import filecmp

from labelformer_core.io import AV2Log, list_logs
from workflows.ray_env import StageResources
from workflows.simulate import SimulateConfig, run_simulate


def test_parallel_equals_single_actor(local_ray, tmp_path):
    outs = []
    for actors in (1, 2):
        out = tmp_path / f"n{actors}"
        cfg = SimulateConfig(
            output=str(out),
            num_snippets=3,
            seed=5,
            duration_s=0.2,
            simulate=StageResources(num_actors=actors),
        )
        rows = run_simulate(cfg)
        assert [r["log_id"] for r in rows] == [f"urban-0005-{i:05d}" for i in range(3)]
        outs.append(out)
    files = sorted(str(p.relative_to(outs[0])) for p in outs[0].rglob("*") if p.is_file())
    assert len(files) == 3 * (2 + 3)
    for rel in files:
        assert filecmp.cmp(outs[0] / rel, outs[1] / rel, shallow=False), rel
    assert list_logs(str(outs[0])) == [f"urban-0005-{i:05d}" for i in range(3)]
    assert len(AV2Log.open(str(outs[0]), "urban-0005-00001").lidar_timestamps_ns) == 2


def test_memory_url_output(local_ray):
    # memory:// lives in the worker processes, so check through a worker-side read
    cfg = SimulateConfig(
        output="memory://simjob",
        num_snippets=1,
        seed=1,
        duration_s=0.1,
        simulate=StageResources(num_actors=1),
    )
    rows = run_simulate(cfg)
    assert rows[0]["num_sweeps"] == 1


def test_replay_mode(local_ray, tmp_path, av2_sample):
    cfg = SimulateConfig(
        output=str(tmp_path),
        replay_from=str(av2_sample),
        duration_s=0.1,
        simulate=StageResources(num_actors=1),
    )
    rows = run_simulate(cfg)
    assert [r["log_id"] for r in rows] == [f"replay-{lid}" for lid in list_logs(str(av2_sample))]
    assert all(int(r["num_sweeps"]) == 156 for r in rows)
    for lid in list_logs(str(av2_sample)):  # each replay keeps its log's map, byte for byte
        src = sorted((av2_sample / lid / "map").iterdir())
        assert [p.name for p in src] == sorted(p.name for p in (tmp_path / f"replay-{lid}/map").iterdir())
        assert all((tmp_path / f"replay-{lid}/map" / p.name).read_bytes() == p.read_bytes() for p in src)
