"""End-to-end simulation into AV2 logs: determinism, labels consistent with the sweeps, replay."""

import filecmp
from pathlib import Path

import numpy as np
import pytest

from labelformer_core.geometry.boxes import count_points_in_boxes_3d
from labelformer_core.io import AV2Log, Cuboids, EgoPoses, LogWriter, list_logs
from labelformer_core.sim import simulate_snippet
from labelformer_core.sim.replay import replay_scenario


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


@pytest.mark.parametrize("preset", ["urban", "highway"])
def test_same_seed_byte_identical_and_labels_match_sweeps(tmp_path, preset):
    a, b = tmp_path / "a", tmp_path / "b"
    ra = simulate_snippet(str(a), "snip", 7, preset=preset, duration_s=0.3)
    simulate_snippet(str(b), "snip", 7, preset=preset, duration_s=0.3)
    assert _tree(a) == _tree(b) and len(_tree(a)) == 3 + 3  # 3 sweeps, poses, annotations, calibration
    assert [p.name for p in a.iterdir()] == ["snip"]  # the temporary folder was committed, nothing left over
    for rel in _tree(a):
        assert filecmp.cmp(a / rel, b / rel, shallow=False), rel
    log = AV2Log.open(str(a), "snip")
    cub = log.annotations()
    assert ra.num_sweeps == 3 and len(log.lidar_timestamps_ns) == 3
    for ts in log.lidar_timestamps_ns:
        sweep = log.sweep(int(ts))
        assert len(sweep) > 50_000
        at = cub.at(int(ts))
        np.testing.assert_array_equal(
            count_points_in_boxes_3d(sweep.xyz_m, at.ego_boxes), at.num_interior_pts
        )
        assert (at.num_interior_pts > 0).sum() >= 5
    c = simulate_snippet(str(tmp_path / "c"), "snip", 8, preset=preset, duration_s=0.1)
    assert c.num_sweeps == 1  # a different seed is a different snippet:
    assert not filecmp.cmp(
        a / "snip/annotations.feather", tmp_path / "c/snip/annotations.feather", shallow=False
    )


def test_replay_keeps_timestamps_uuids_and_cuboids(av2_sample, tmp_path):
    log_id = list_logs(str(av2_sample))[1]
    real = AV2Log.open(str(av2_sample), log_id)
    sc = replay_scenario(real, seed=0)
    cub = real.annotations()
    np.testing.assert_array_equal(sc.timestamps_ns, np.unique(cub.timestamp_ns))
    assert set(sc.actors.track_uuid) == set(cub.track_uuid)
    # write a short replay (first 3 frames) and compare cuboids row by row
    from labelformer_core.sim.scenario import Actors, Scenario
    from labelformer_core.sim.sensor import av2_rig
    from labelformer_core.sim.simulate import simulate_log

    k = 3
    short = Scenario(
        "replayed",
        sc.timestamps_ns[:k],
        sc.poses,
        Actors(sc.actors.track_uuid, sc.actors.category, sc.actors.city_boxes[:k], sc.actors.present[:k]),
        sc.world,
        0,
    )
    simulate_log(short, av2_rig(), str(tmp_path))
    sim = AV2Log.open(str(tmp_path), "replayed").annotations()
    for ts in sc.timestamps_ns[:k]:
        a, b = cub.at(int(ts)), sim.at(int(ts))
        oa, ob = np.argsort(a.track_uuid.astype(str)), np.argsort(b.track_uuid.astype(str))
        np.testing.assert_array_equal(a.track_uuid[oa], b.track_uuid[ob])
        np.testing.assert_array_equal(a.category[oa], b.category[ob])
        np.testing.assert_allclose(a.ego_boxes[oa, :6], b.ego_boxes[ob, :6], atol=1e-9)
        np.testing.assert_allclose(np.cos(a.ego_boxes[oa, 6] - b.ego_boxes[ob, 6]), 1.0, atol=1e-12)


def test_failed_snippet_leaves_nothing(tmp_path, monkeypatch):
    import labelformer_core.sim as sim
    import labelformer_core.sim.snippet as snippet

    def boom(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(snippet, "simulate_log", boom)
    with pytest.raises(RuntimeError):
        sim.simulate_snippet(str(tmp_path), "snip", 1, duration_s=0.1)
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(ValueError, match="invalid log id"):
        sim.simulate_snippet(str(tmp_path), "../escape", 1, duration_s=0.1)


def test_replay_skips_ego_vehicle_rows(tmp_path):
    w = LogWriter(str(tmp_path), "synthetic")
    ts = np.array([0, 100_000_000], dtype=np.int64)
    w.write_poses(EgoPoses(ts, np.tile([1.0, 0, 0, 0], (2, 1)), np.zeros((2, 3))))
    box = np.array([[10.0, 0.0, 0.4, 4.5, 1.9, 1.5, 0.0], [0.0, 0.0, 0.4, 4.9, 2.0, 1.5, 0.0]])
    w.write_annotations(
        Cuboids(
            np.repeat(ts, 2),
            np.array(["car", "ego"] * 2, dtype=object),
            np.array(["REGULAR_VEHICLE", "EGO_VEHICLE"] * 2, dtype=object),
            np.tile(box, (2, 1)),
            np.zeros(4, np.int64),
        )
    )
    sc = replay_scenario(AV2Log.open(str(tmp_path), "synthetic"), seed=1)
    assert list(sc.actors.track_uuid) == ["car"] and sc.actors.present.all()


def test_actor_parts_zero_one_and_mixed_actors():
    from labelformer_core.sim import raycast as rc
    from labelformer_core.sim.simulate import actor_parts, prim_rows

    assert actor_parts(np.zeros((0, 7)), np.zeros(0, dtype=object), np.zeros((0, 2))).shape == (0, 13)
    car = np.array([[10.0, 0.0, 0.75, 4.0, 2.0, 1.5, np.pi / 2]])
    parts = actor_parts(car, np.array(["REGULAR_VEHICLE"], dtype=object), np.zeros((1, 2)))
    assert parts.shape == (3, 13)  # lower body + upper body + cabin
    # bottom 0, height 1.5 m: the lower body from 0.18 m to 0.4 * 1.5 = 0.6 m, 0.2 m in from the side;
    # the upper body full width up to the waist 0.55 * 1.5 = 0.825 m; the cabin 0.7 of its width.
    np.testing.assert_allclose(parts[0, [2, 3, 4, 5]], [0.18, 0.6, 2.0, 0.8])
    np.testing.assert_allclose(parts[1, [2, 3, 4, 5]], [0.6, 0.825, 2.0, 1.0])
    np.testing.assert_allclose(parts[2, [2, 3, 5]], [0.825, 1.5, 0.7])
    assert parts[2, 11] == rc.KIND_GLASS and parts[2, 3] == 1.5  # the cabin reaches the roof
    mixed = actor_parts(
        np.tile(car, (3, 1)),
        np.array(["BUS", "PEDESTRIAN", "REGULAR_VEHICLE"], dtype=object),
        np.zeros((3, 2)),
    )
    assert sorted(mixed[:, 11].tolist()) == sorted(
        [rc.KIND_VEHICLE, rc.KIND_OTHER_ACTOR, rc.KIND_VEHICLE, rc.KIND_VEHICLE, rc.KIND_GLASS]
    )
    inset = actor_parts(
        car, np.array(["REGULAR_VEHICLE"], dtype=object), np.zeros((1, 2)), inset_m=[[0.1, 0.2]]
    )
    np.testing.assert_allclose(inset[1, [4, 5]], [1.8, 0.9])  # the body lies inside its cuboid
    np.testing.assert_allclose(inset[0, [4, 5]], [1.8, 0.7])  # the lower body tucked in further
    np.testing.assert_allclose(inset[2, [4, 5]], [0.64 * 1.8, 0.7 * 0.9])  # the cabin inside the body
    one = dict(x=1.0, y=2.0, z_bottom=0.0, z_top=1.0, half_l=1.0, half_w=1.0, yaw=0.0, vx=0.0, vy=0.0)
    assert prim_rows(**one, hit_prob=1.0, kind=0, reflectivity=1.0).shape == (1, 13)


def test_body_inset_is_stable_per_actor_and_within_its_ranges():
    from labelformer_core.sim.simulate import BODY_INSET_END_M, BODY_INSET_SIDE_M, body_inset

    uuids = np.array([f"car-{i}" for i in range(200)], dtype=object)
    a = body_inset(uuids)
    assert a.shape == (200, 2) and body_inset(np.zeros(0, dtype=object)).shape == (0, 2)
    np.testing.assert_array_equal(a, body_inset(uuids))  # the same actor, the same body every sweep
    np.testing.assert_array_equal(body_inset(uuids[[5]]), a[[5]])  # independent of who else is present
    assert BODY_INSET_SIDE_M[0] <= a[:, 0].min() and a[:, 0].max() <= BODY_INSET_SIDE_M[1]
    assert BODY_INSET_END_M[0] <= a[:, 1].min() and a[:, 1].max() <= BODY_INSET_END_M[1]
    assert np.corrcoef(a[:, 0], a[:, 1])[0, 1] < 0.3  # side and end drawn apart


def test_a_ray_through_the_cabin_glass_lands_on_the_interior():
    """With glass_hit_prob 0 a ray descending through the window meets the body's top under the
    cabin; with 1 it stops at the glass."""
    from labelformer_core.sim import raycast as rc
    from labelformer_core.sim.simulate import actor_parts

    car = np.array([[10.0, 0.0, 0.75, 4.0, 2.0, 1.5, 0.0]])  # bottom 0, waist 0.825 m, roof 1.5 m
    origin = np.array([0.0, 0.0, 2.0])
    target = np.array([9.0, 0.0, 0.825])  # a point on the body's top inside the cabin footprint
    d = (target - origin) / np.linalg.norm(target - origin)
    for glass, kind in ((1.0, rc.KIND_GLASS), (0.0, rc.KIND_VEHICLE)):
        prims = actor_parts(
            car, np.array(["REGULAR_VEHICLE"], dtype=object), np.zeros((1, 2)), glass_hit_prob=glass
        )
        start, items = rc.build_bins(prims, origin, np.zeros(3), 0.1, rc.N_BINS)
        r, hit = rc.cast_rays(
            origin,
            d[None],
            np.zeros(1),
            np.zeros(3),
            prims,
            start,
            items,
            np.array([0.0, 0.0, 0.0]),
            np.zeros((2, 2)),
            np.zeros(4),
            200.0,
            np.uint64(1),
        )
        assert prims[hit[0], 11] == kind
        if glass == 0.0:
            np.testing.assert_allclose(origin + r[0] * d, target, atol=1e-9)


def test_city_plane_in_ego_by_hand():
    from labelformer_core.geometry.rotation import yaw_to_mat
    from labelformer_core.geometry.transforms import SE3
    from labelformer_core.sim.ground import city_plane_in_ego
    from labelformer_core.sim.scenario import EGO_GROUND_Z_M

    # city ground z = 2 + 0.1 x; the ego at city (10, 0), yawed 90 deg, its origin 0.37 m above the
    # ground (z = 3 there): ego x is city +y (level), ego y is city -x (falling 0.1 per metre)
    ego = SE3(yaw_to_mat(np.pi / 2), np.array([10.0, 0.0, 3.0 - EGO_GROUND_Z_M]))
    np.testing.assert_allclose(
        city_plane_in_ego(np.array([2.0, 0.1, 0.0]), ego), [EGO_GROUND_Z_M, 0.0, -0.1], atol=1e-12
    )


@pytest.mark.parametrize("preset", ["urban", "highway"])
def test_vehicles_stand_on_the_rendered_ground(tmp_path, preset):
    # the ground returns just around each near vehicle lie at its cuboid's bottom, not below it
    simulate_snippet(str(tmp_path), "snip", 11, preset=preset, duration_s=0.1)
    log = AV2Log.open(str(tmp_path), "snip")
    ts = int(log.lidar_timestamps_ns[0])
    xyz, at = log.sweep(ts).xyz_m, log.annotations().at(ts)
    near = (np.hypot(at.ego_boxes[:, 0], at.ego_boxes[:, 1]) < 25) & (at.num_interior_pts >= 20)
    gaps = []
    for box in at.ego_boxes[near]:
        d = np.hypot(xyz[:, 0] - box[0], xyz[:, 1] - box[1])
        ring = (d > np.hypot(box[3], box[4]) / 2 + 0.3) & (d < np.hypot(box[3], box[4]) / 2 + 2.0)
        if ring.sum() >= 10:
            gaps.append(np.percentile(xyz[ring, 2], 5) - (box[2] - box[5] / 2))
    assert len(gaps) >= 2
    assert abs(np.median(gaps)) < 0.12, gaps
