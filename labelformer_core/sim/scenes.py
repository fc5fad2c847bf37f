"""Procedural scenes, deterministic per seed: ``urban`` and ``highway``.

Both are laid out along a straight road on +x of a scene frame, then rotated and placed in the
city frame by a random heading, on gently sloped ground. Vehicles keep their lane's flow speed
(so no two overlap), sizes come from the AV2 sample statistics (``sizes.py``).

- urban: 1-2 lanes each way, a parking lane on each kerb (30-80 % full), parking lots
  (perpendicular or angled stalls) and driveways behind the kerb, cross streets at
  intersections with crossing traffic, pedestrians on the sidewalks, cyclists,
  bollards and signs; the ego's speed varies and it may stop.
- highway: 3-5 lanes each way, flows of 20-35 m/s, trucks, a few lane changes into clear gaps,
  rarely a vehicle stopped on the shoulder.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass

import numpy as np

from labelformer_core.geometry.iou import bev_iou_matrix
from labelformer_core.geometry.rotation import yaw_to_quat
from labelformer_core.io.av2 import EgoPoses
from labelformer_core.sim.scenario import EGO_GROUND_Z_M, Actors, Scenario
from labelformer_core.sim.sizes import load_sizes, sample_size
from labelformer_core.sim.world import HIGHWAY_STYLE, URBAN_STYLE, WorldStyle, build_world

LANE_WIDTH_M = 3.6
_CAR_MIX = (
    ("REGULAR_VEHICLE", 0.86),
    ("LARGE_VEHICLE", 0.04),
    ("BOX_TRUCK", 0.05),
    ("BUS", 0.03),
    ("TRUCK", 0.02),
)
_HIGHWAY_MIX = (
    ("REGULAR_VEHICLE", 0.72),
    ("TRUCK", 0.08),
    ("BOX_TRUCK", 0.08),
    ("LARGE_VEHICLE", 0.06),
    ("TRUCK_CAB", 0.03),
    ("BUS", 0.03),
)


class _Builder:
    """Collects actor tracks in the scene frame: positions (T, 2), headings (T,), sizes, categories."""

    def __init__(self, rng: np.random.Generator, t_s: np.ndarray) -> None:
        self.rng, self.t_s = rng, t_s
        self.sizes = load_sizes()
        self.xy: list[np.ndarray] = []
        self.yaw: list[np.ndarray] = []
        self.lwh: list[np.ndarray] = []
        self.cat: list[str] = []

    def category(self, mix) -> str:
        names, p = zip(*mix)
        return str(self.rng.choice(names, p=np.array(p) / sum(p)))

    def add(self, cat: str, xy: np.ndarray, yaw: np.ndarray, lwh: np.ndarray | None = None) -> np.ndarray:
        size = sample_size(self.rng, self.sizes, cat) if lwh is None else lwh
        self.xy.append(np.asarray(xy, dtype=np.float64))
        self.yaw.append(np.broadcast_to(np.asarray(yaw, dtype=np.float64), (len(self.t_s),)).copy())
        self.lwh.append(size)
        self.cat.append(cat)
        return size

    def lane_flow(
        self,
        y: float,
        direction: float,
        speed: float,
        x_range: tuple[float, float],
        mix,
        gap=(6.0, 40.0),
        along_y: bool = False,
    ) -> None:
        """Vehicles of one lane at one speed, spaced bumper to bumper by ``gap`` (a lane along x
        at ``y``, or with ``along_y`` a lane along y at x = ``y``)."""
        x = x_range[0] + self.rng.uniform(0, gap[1])
        while x < x_range[1]:
            cat = self.category(mix)
            size = sample_size(self.rng, self.sizes, cat)
            x0 = x + size[0] / 2
            xs = x0 + direction * speed * self.t_s
            xy = np.c_[np.full_like(xs, y), xs] if along_y else np.c_[xs, np.full_like(xs, y)]
            yaw = (0.0 if direction > 0 else np.pi) + (np.pi / 2 if along_y else 0.0)
            self.add(cat, xy, yaw, size)
            x = x0 + size[0] / 2 + self.rng.uniform(*gap)


def _parking_lot(b: _Builder, side: float, y_edge: float, x_range: tuple[float, float], mix) -> None:
    """Rows of parked vehicles beside the road (``side`` -1: right, +1: left), ``y_edge`` m out:
    perpendicular or angled stalls, either way in; rows back to back, aisles between the pairs."""
    rng = b.rng
    angle = rng.choice([np.pi / 2, rng.uniform(np.radians(40), np.radians(65))])
    stall_w = 2.7 / max(np.sin(angle), 0.5)  # along the row
    depth = 5.4 * np.sin(angle) + 2.0 * np.cos(angle)
    occupancy = rng.uniform(0.4, 0.95)
    y = y_edge
    for row in range(int(rng.integers(1, 5))):
        facing = 1.0 if row % 2 == 0 else -1.0  # nose away from / towards the road
        lean = rng.choice([-1.0, 1.0])
        x = x_range[0]
        while x < x_range[1]:
            if rng.uniform() < occupancy:
                cat = b.category(mix[:2])  # cars and large vehicles park in lots
                size = sample_size(rng, b.sizes, cat)
                yaw = side * facing * (np.pi / 2 + lean * (np.pi / 2 - angle)) + rng.normal(0, 0.04)
                b.add(cat, np.tile([x, side * (y + depth / 2)], (len(b.t_s), 1)), yaw, size)
            x += stall_w
        y += depth + (rng.uniform(6.0, 7.5) if row % 2 == 1 else 0.2)


def _driveways(b: _Builder, side: float, y_edge: float, x_range: tuple[float, float], mix) -> None:
    """Vehicles parked in driveways between the road and the houses, at right angles to the road."""
    rng = b.rng
    x = x_range[0]
    while x < x_range[1]:
        cat = b.category(mix[:2])
        size = sample_size(rng, b.sizes, cat)
        yaw = side * np.pi / 2 * rng.choice([-1.0, 1.0]) + rng.normal(0, 0.08)
        b.add(
            cat, np.tile([x, side * (y_edge + size[0] / 2 + rng.uniform(0, 3))], (len(b.t_s), 1)), yaw, size
        )
        x += rng.uniform(8.0, 20.0)


def _ego_speed_profile(
    rng: np.random.Generator, t_s: np.ndarray, v_range: tuple[float, float], stop_prob: float
) -> np.ndarray:
    v = np.empty_like(t_s)
    v[0] = rng.uniform(*v_range)
    accel = rng.uniform(-1.0, 1.0)
    for i in range(1, len(t_s)):
        if rng.uniform() < 0.02:
            accel = rng.uniform(-1.5, 1.5)
        v[i] = np.clip(v[i - 1] + accel * (t_s[i] - t_s[i - 1]), v_range[0], v_range[1])
    if rng.uniform() < stop_prob:  # stop for a while (a light), then go
        a, b = sorted(rng.integers(0, len(t_s), 2))
        v[a:b] = 0.0
    return v


def _turning_path(
    v: np.ndarray, t_s: np.ndarray, x_cross: float, side: float, radius_m: float, turn_speed: float = 6.0
) -> tuple[np.ndarray, np.ndarray]:
    """The ego along +x, then a quarter circle (``side`` +1: left, -1: right) into the right-hand
    lane of the cross street at ``x_cross`` (1.8 m off its centre line), at most ``turn_speed``
    in the turn. Returns xy (T, 2) and yaw (T,) in the scene frame."""
    x_a = x_cross + side * 1.8 - radius_m  # where the arc starts
    arc = np.pi / 2 * radius_m
    s = np.zeros(len(t_s))
    for i in range(1, len(t_s)):
        in_turn = x_a - 10.0 <= s[i - 1] <= x_a + arc
        s[i] = s[i - 1] + min(v[i], turn_speed if in_turn else v[i]) * (t_s[i] - t_s[i - 1])
    theta = np.clip((s - x_a) / radius_m, 0.0, np.pi / 2)
    after = np.maximum(s - x_a - arc, 0.0)
    x = np.where(s < x_a, s, x_a + radius_m * np.sin(theta))
    y = side * (radius_m * (1 - np.cos(theta)) + after)
    return np.c_[x, y], side * theta


def _drop_collisions(b: _Builder, ego_xy: np.ndarray, ego_yaw: np.ndarray) -> None:
    """Remove actors that would overlap an earlier-added one (or the ego) at any time: parked
    vehicles win over lane traffic, lane traffic over crossing traffic and pedestrians."""
    n = len(b.cat)
    keep = np.ones(n, dtype=bool)
    ego_lwh = np.array([4.9, 2.0])
    for t in range(0, len(b.t_s), 2):
        idx = np.flatnonzero(keep)
        boxes = np.array([[*b.xy[j][t], *(b.lwh[j][:2] + 0.3), b.yaw[j][t]] for j in idx]).reshape(-1, 5)
        c, s = np.cos(ego_yaw[t]), np.sin(ego_yaw[t])
        ego = np.array([[ego_xy[t, 0] + 1.45 * c, ego_xy[t, 1] + 1.45 * s, *(ego_lwh + 0.3), ego_yaw[t]]])
        hit_ego = bev_iou_matrix(boxes, ego)[:, 0] > 0
        keep[idx[hit_ego]] = False
        iou = bev_iou_matrix(boxes, boxes)
        for a in range(len(idx)):
            if keep[idx[a]]:
                later = np.flatnonzero(iou[a, a + 1 :] > 0) + a + 1
                keep[idx[later]] = False
    for name in ("xy", "yaw", "lwh", "cat"):
        setattr(b, name, [v for v, k in zip(getattr(b, name), keep) if k])


def _finish(
    rng, seed, log_id, t_s, ego_xy, ego_yaw, b: _Builder, style: WorldStyle, timestamp0_ns: int
) -> Scenario:
    """Place the scene in the city frame, build the world and the ego poses (the ego path
    ``ego_xy`` (T, 2), ``ego_yaw`` (T,) in the scene frame)."""
    _drop_collisions(b, ego_xy, ego_yaw)
    heading = rng.uniform(-np.pi, np.pi)
    origin = rng.uniform(-2000, 2000, 2)
    slope = rng.uniform(-0.02, 0.02, 2)
    c, s = np.cos(heading), np.sin(heading)
    rot = np.array([[c, -s], [s, c]])
    to_city = lambda xy: xy @ rot.T + origin  # noqa: E731
    ground = np.array([rng.uniform(-5, 5), slope[0], slope[1]])
    gz = lambda xy: ground[0] + xy[..., 0] * ground[1] + xy[..., 1] * ground[2]  # noqa: E731
    t = len(t_s)
    k = len(b.cat)
    city_boxes = np.zeros((t, k, 7))
    for j in range(k):
        xy = to_city(b.xy[j])
        city_boxes[:, j, :2] = xy
        city_boxes[:, j, 2] = gz(xy) + b.lwh[j][2] / 2
        city_boxes[:, j, 3:6] = b.lwh[j]
        city_boxes[:, j, 6] = np.angle(np.exp(1j * (b.yaw[j] + heading)))
    ego_xy = to_city(ego_xy)
    ego_z = gz(ego_xy) - EGO_GROUND_Z_M
    timestamps = timestamp0_ns + np.round(t_s * 1e9).astype(np.int64)
    poses = EgoPoses(
        timestamps, yaw_to_quat(np.angle(np.exp(1j * (ego_yaw + heading)))), np.c_[ego_xy, ego_z]
    )
    # keep-outs: every actor's footprint over time, and the carriageway around the ego path
    keep_xy = city_boxes[:, :, :2].reshape(-1, 2)[::3]
    keep_r = (np.hypot(city_boxes[:, :, 3], city_boxes[:, :, 4]).reshape(-1) / 2 + 0.3)[::3]
    keep_top = city_boxes[:, :, 5].reshape(-1)[::3]  # tree canopies may overhang them
    world = build_world(
        rng,
        ego_xy,
        style,
        np.vstack([keep_xy, ego_xy]),
        np.r_[keep_r, np.full(t, 4.0)],
        ground,
        keepout_top_m=np.r_[keep_top, np.full(t, np.inf)],
    )
    present = np.ones((t, k), dtype=bool)
    uuids = np.array([str(uuid.UUID(bytes=rng.bytes(16), version=4)) for _ in range(k)], dtype=object)
    return Scenario(
        log_id,
        timestamps,
        poses,
        Actors(uuids, np.array(b.cat, dtype=object), city_boxes, present),
        world,
        seed,
    )


def _time_axis(duration_s: float) -> np.ndarray:
    n = int(round(duration_s * 10))
    if n < 1:
        raise ValueError(f"duration_s={duration_s} gives no 10 Hz sweep")
    return np.arange(n) * 0.1


def _start(seed: int, stream: int, duration_s: float, v_range: tuple[float, float], stop_prob: float):
    """The generator, time axis, ego speed profile, ego positions along +x and an empty builder."""
    rng = np.random.default_rng([seed, stream])
    t_s = _time_axis(duration_s)
    v = _ego_speed_profile(rng, t_s, v_range, stop_prob)
    ego_x = np.r_[0.0, np.cumsum(v[1:] * np.diff(t_s))]
    return rng, t_s, v, ego_x, _Builder(rng, t_s)


@dataclass(frozen=True)
class _UrbanStreet:
    """The ego's street: ``lanes`` each way (the ego lane centred on y = 0, same-direction lanes to the
    right, oncoming to the left), a parking lane at each kerb, and the x span the scene fills."""

    lanes: int
    span: tuple[float, float]

    def kerb_of(self, side: float) -> float:
        return (self.lanes + 0.5 * side) * LANE_WIDTH_M + 2.8  # outer lane edge + a parking lane


def _kerb_parking(rng: np.random.Generator, b: _Builder, street: _UrbanStreet, n_t: int) -> None:
    """Both parking lanes, 30-80 % full of static vehicles (about half of all vehicles)."""
    parked_share = rng.uniform(0.3, 0.8)
    for side in (-1.0, 1.0):
        x = street.span[0]
        while x < street.span[1]:
            size = None
            if rng.uniform() < parked_share:
                cat = b.category(_CAR_MIX)
                size = sample_size(rng, b.sizes, cat)
                y = side * (street.kerb_of(side) - 0.25 - size[1] / 2)
                yaw = (0.0 if side < 0 else np.pi) + rng.normal(0, 0.03)
                b.add(cat, np.tile([x + size[0] / 2, y], (n_t, 1)), yaw, size)
            x += (size[0] if size is not None else 5.0) + rng.uniform(0.8, 4.0)


def _lots_and_driveways(rng: np.random.Generator, b: _Builder, street: _UrbanStreet) -> None:
    """Up to three parking lots (70 %) or rows of driveways behind the kerb."""
    span = street.span
    for _ in range(int(rng.integers(0, 4))):
        side = float(rng.choice([-1.0, 1.0]))
        start = rng.uniform(span[0], span[1] - 20.0)
        x_lot = (start, min(span[1], start + rng.uniform(20.0, 70.0)))
        if rng.uniform() < 0.7:
            _parking_lot(b, side, street.kerb_of(side) + rng.uniform(2.0, 6.0), x_lot, _CAR_MIX)
        else:
            _driveways(b, side, street.kerb_of(side) + rng.uniform(1.0, 3.0), x_lot, _CAR_MIX)


def _intersections(
    rng: np.random.Generator, b: _Builder, street: _UrbanStreet, t_s: np.ndarray
) -> list[float]:
    """Cross streets every 70-140 m with crossing traffic and pedestrians; returns their x."""
    span, x_cross, crossings = street.span, street.span[0] + rng.uniform(20, 60), []
    while x_cross < span[1]:
        crossings.append(x_cross)
        for direction in (1.0, -1.0):
            speed = rng.uniform(3.0, 11.0)
            x0 = -direction * (street.kerb_of(-direction) + 30 + rng.uniform(0, 50))
            if rng.uniform() < 0.45:
                cat = b.category(_CAR_MIX)
                ys = x0 + direction * speed * t_s
                b.add(cat, np.c_[np.full_like(ys, x_cross + direction * 1.8), ys], direction * np.pi / 2)
        for _ in range(int(rng.integers(0, 4))):
            direction = rng.choice([-1.0, 1.0])
            kerb = street.kerb_of(-direction)
            ys = -direction * rng.uniform(kerb, kerb + 15) + direction * rng.uniform(1.0, 1.6) * t_s
            x = x_cross + rng.uniform(-6, 6) + 9
            b.add("PEDESTRIAN", np.c_[np.full_like(ys, x), ys], direction * np.pi / 2)
        x_cross += rng.uniform(70, 140)
    return crossings


def _street_life(rng: np.random.Generator, b: _Builder, street: _UrbanStreet, t_s: np.ndarray) -> None:
    """Sidewalk pedestrians, cyclists at the right edge of the outer lane, bollards and signs."""
    span = street.span
    for _ in range(int(rng.integers(6, 20))):
        side, direction = rng.choice([-1.0, 1.0]), rng.choice([-1.0, 1.0])
        xs = rng.uniform(*span) + direction * rng.uniform(0.9, 1.6) * t_s
        y = side * (street.kerb_of(side) + rng.uniform(0.8, 3.5))
        b.add("PEDESTRIAN", np.c_[xs, np.full_like(xs, y)], 0.0 if direction > 0 else np.pi)
    for _ in range(int(rng.integers(0, 4))):
        xs = rng.uniform(*span) + rng.uniform(3.0, 6.0) * t_s
        b.add("BICYCLE", np.c_[xs, np.full_like(xs, -(street.lanes - 0.5) * LANE_WIDTH_M - 1.2)], 0.0)
    for _ in range(int(rng.integers(4, 16))):  # static occluders on the kerb
        side = rng.choice([-1.0, 1.0])
        xy = np.tile(
            [rng.uniform(*span), side * (street.kerb_of(side) + rng.uniform(0.2, 0.6))], (len(t_s), 1)
        )
        b.add(str(rng.choice(["BOLLARD", "SIGN"])), xy, 0.0)


def urban_scenario(seed: int, duration_s: float = 15.0, log_id: str | None = None) -> Scenario:
    """A city street (this order of sections fixes the generator's draws): kerb parking, lots and
    driveways, lane traffic both ways, intersections, street life, and in about half the scenes the
    ego turning into a cross street that carries traffic both ways."""
    rng, t_s, v, ego_x, b = _start(seed, 1, duration_s, (0.0, 13.0), stop_prob=0.3)
    street = _UrbanStreet(int(rng.integers(1, 3)), (-90.0, float(ego_x[-1]) + 110.0))
    kerb = (street.kerb_of(-1.0) + street.kerb_of(1.0)) / 2
    _kerb_parking(rng, b, street, len(t_s))
    _lots_and_driveways(rng, b, street)
    for lane in range(street.lanes):
        for direction in (1.0, -1.0):
            if direction > 0 and lane == 0:
                continue  # the ego's lane
            y = (lane + 1) * LANE_WIDTH_M if direction < 0 else -lane * LANE_WIDTH_M
            flow_x = (street.span[0] - 60, street.span[1] + 60)
            b.lane_flow(y, direction, rng.uniform(3.0, 13.0), flow_x, _CAR_MIX, gap=(8.0, 45.0))
    crossings = _intersections(rng, b, street, t_s)
    _street_life(rng, b, street, t_s)
    style = URBAN_STYLE.__class__(**{**URBAN_STYLE.__dict__, "kerb_offset_m": kerb})
    ego_xy, ego_yaw = np.c_[ego_x, np.zeros_like(ego_x)], np.zeros_like(ego_x)
    turns = [x for x in crossings if 15.0 < x < 0.8 * ego_x[-1]]
    if turns and rng.uniform() < 0.5:
        x_turn, side = float(rng.choice(turns)), float(rng.choice([-1.0, 1.0]))
        radius_m = rng.uniform(10.0, 14.0) if side > 0 else rng.uniform(6.0, 9.0)
        ego_xy, ego_yaw = _turning_path(v, t_s, x_turn, side, radius_m)
        for direction in (1.0, -1.0):
            speed = rng.uniform(3.0, 11.0)
            b.lane_flow(
                x_turn + direction * 1.8,
                direction,
                speed,
                (-150.0, 150.0),
                _CAR_MIX,
                gap=(8.0, 45.0),
                along_y=True,
            )
    start_ns = 315_000_000_000_000_000 + (seed % 1_000_000) * 10**11
    return _finish(rng, seed, log_id or f"urban-{seed:06d}", t_s, ego_xy, ego_yaw, b, style, start_ns)


def highway_scenario(seed: int, duration_s: float = 15.0, log_id: str | None = None) -> Scenario:
    rng, t_s, v, ego_x, b = _start(seed, 2, duration_s, (22.0, 31.0), stop_prob=0.0)
    lanes = int(rng.integers(3, 6))
    ego_lane = int(rng.integers(0, lanes))
    span = (-250.0, float(ego_x[-1]) + 250.0)
    median_y = (ego_lane + 0.5) * LANE_WIDTH_M + 1.5  # left of the ego: the median, then oncoming lanes
    for lane in range(lanes):
        y = (ego_lane - lane) * LANE_WIDTH_M  # lane centres, ego lane at y = 0, lane 0 nearest the median
        if lane == ego_lane:
            b.lane_flow(
                y,
                1.0,
                float(v.mean()),
                (float(ego_x[-1]) + 30, span[1] + 400),
                _HIGHWAY_MIX,
                gap=(25.0, 90.0),
            )
            continue
        b.lane_flow(
            y, 1.0, rng.uniform(20.0, 35.0), (span[0] - 300, span[1] + 300), _HIGHWAY_MIX, gap=(12.0, 80.0)
        )
        oncoming = median_y + 1.5 + (lane + 0.5) * LANE_WIDTH_M
        b.lane_flow(
            oncoming,
            -1.0,
            rng.uniform(20.0, 35.0),
            (span[0] - 300, span[1] + 600),
            _HIGHWAY_MIX,
            gap=(15.0, 90.0),
        )
    _lane_changes(rng, b, t_s, int(rng.integers(0, 4)))
    if rng.uniform() < 0.3:  # a vehicle stopped on the shoulder
        cat = b.category(_HIGHWAY_MIX)
        size = sample_size(rng, b.sizes, cat)
        y = (ego_lane - lanes + 0.5) * LANE_WIDTH_M - 1.5 - size[1] / 2
        b.add(cat, np.tile([rng.uniform(*span), y], (len(t_s), 1)), 0.0, size)
    style = HIGHWAY_STYLE.__class__(**{**HIGHWAY_STYLE.__dict__, "barrier_offset_m": median_y})
    return _finish(
        rng,
        seed,
        log_id or f"highway-{seed:06d}",
        t_s,
        np.c_[ego_x, np.zeros_like(ego_x)],
        np.zeros_like(ego_x),
        b,
        style,
        316_000_000_000_000_000 + (seed % 1_000_000) * 10**11,
    )


def _lane_changes(rng: np.random.Generator, b: _Builder, t_s: np.ndarray, count: int) -> None:
    """Move a few same-direction vehicles one lane over (smoothly, 3-5 s) where that stays clear."""
    movers = [j for j in range(len(b.cat)) if np.cos(b.yaw[j][0]) > 0]
    for j in rng.permutation(movers)[:count]:
        shift = rng.choice([-1.0, 1.0]) * LANE_WIDTH_M
        t0, dur = rng.uniform(0, t_s[-1]), rng.uniform(3.0, 5.0)
        frac = np.clip((t_s - t0) / dur, 0, 1)
        frac = frac * frac * (3 - 2 * frac)  # smoothstep
        new_y = b.xy[j][:, 1] + shift * frac
        clear = True
        for o in range(len(b.cat)):
            if o == j:
                continue
            d = np.hypot(b.xy[o][:, 0] - b.xy[j][:, 0], b.xy[o][:, 1] - new_y)
            if (d < (b.lwh[o][0] + b.lwh[j][0]) / 2 + 2.0).any():
                clear = False
                break
        if clear:
            b.xy[j] = np.c_[b.xy[j][:, 0], new_y]
            b.yaw[j] = b.yaw[j] + np.gradient(new_y, t_s) / np.maximum(
                np.abs(np.gradient(b.xy[j][:, 0], t_s)), 1.0
            )


def make_scenario(preset: str, seed: int, duration_s: float = 15.0, log_id: str | None = None) -> Scenario:
    if preset == "urban":
        return urban_scenario(seed, duration_s, log_id)
    if preset == "highway":
        return highway_scenario(seed, duration_s, log_id)
    raise ValueError(f"unknown scene preset '{preset}' (presets: urban, highway)")
