"""Plans expand to ordered `Step`s with stable ids, before anything moves.

- survey: the RX robot drives each route; one step per leg (`<route>/leg<NN>`) when sampling
  continuously, one step per stop point (`<route>/s<NNNN>`) in stop mode.
- sweep: for each angle θ (the direction of the TX→RX link, degrees CCW from +x) both robots
  stand on two lines perpendicular to θ on opposite sides of the structure, `standoff_m` clear
  of it, and step together by `step_m` along the lines (`theta<θ>/k<NNN>`); antennas face.
- random: `pairs` TX/RX positions on the perimeter rectangle, never on the same side, outside
  the forbidden segments, drawn with the plan's seed (`pair<NNN>`); antennas face.

Ids depend only on the plan, so a resumed run recognises the steps already done.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from daq.campaign.spec import (
    CampaignSpec,
    RandomPlan,
    RobotSpec,
    SpecError,
    SurveyPlan,
    SweepPlan,
)
from daq.geometry import wrap_deg

# Time a Pioneer needs to turn in place, and to settle the antenna servo, for estimates.
TURN_RATE_DEG_S = 30.0
ALIGN_TIME_S = 1.0


@dataclass(frozen=True)
class RobotTarget:
    """What one robot does in a step: go to `start_xy_m`; then drive to `end_xy_m` while sampling
    (None: stay and measure). `heading_deg` is the heading while measuring (the travel direction
    for a leg); `servo_deg` the antenna servo angle relative to it (None: no servo alignment)."""

    robot: str
    start_xy_m: tuple[float, float]
    end_xy_m: tuple[float, float] | None
    heading_deg: float
    antenna_bearing_deg: float | None = None
    servo_deg: float | None = None

    @property
    def final_xy_m(self) -> tuple[float, float]:
        return self.end_xy_m if self.end_xy_m is not None else self.start_xy_m

    @property
    def leg_m(self) -> float:
        return math.dist(self.start_xy_m, self.end_xy_m) if self.end_xy_m is not None else 0.0


@dataclass(frozen=True)
class Step:
    """One idempotent unit of a plan: reach the targets, align, measure."""

    step_id: str
    index: int
    sampling: str  # "moving" (sample while driving a leg) or "stationary"
    targets: tuple[RobotTarget, ...]
    meta: dict[str, Any] = field(default_factory=dict)

    def target(self, robot: str) -> RobotTarget | None:
        for t in self.targets:
            if t.robot == robot:
                return t
        return None

    def to_dict(self) -> dict[str, Any]:
        return {
            "step_id": self.step_id, "index": self.index, "sampling": self.sampling,
            "targets": [{"robot": t.robot, "start_xy_m": list(t.start_xy_m),
                         "end_xy_m": list(t.end_xy_m) if t.end_xy_m else None,
                         "heading_deg": round(t.heading_deg, 3),
                         "antenna_bearing_deg": t.antenna_bearing_deg,
                         "servo_deg": t.servo_deg} for t in self.targets],
            "meta": self.meta,
        }


@dataclass(frozen=True)
class PlanSummary:
    """Size of a plan: steps, distance per robot (m), and an estimated duration (s)."""

    n_steps: int
    distance_m: dict[str, float]
    duration_s: float

    @property
    def total_distance_m(self) -> float:
        return sum(self.distance_m.values())




def bearing_deg(a: tuple[float, float], b: tuple[float, float]) -> float:
    """Direction from a to b, degrees CCW from +x."""
    return math.degrees(math.atan2(b[1] - a[1], b[0] - a[0]))


def _fmt_angle(angle_deg: float) -> str:
    text = f"{angle_deg:g}".replace("-", "m").replace(".", "p")
    return f"theta{text}"


def expand(spec: CampaignSpec) -> list[Step]:
    """Expand the campaign's plan to ordered steps; raises `SpecError` at the plan field."""
    plan = spec.plan
    if isinstance(plan, SurveyPlan):
        steps = _survey(spec, plan)
    elif isinstance(plan, SweepPlan):
        steps = _sweep(spec, plan)
    else:
        steps = _random(spec, plan)
    ids = [s.step_id for s in steps]
    if len(set(ids)) != len(ids):
        raise spec.error(("plan",), "the plan expands to duplicate step ids")
    if not steps:
        raise spec.error(("plan",), "the plan expands to no steps")
    _check_reachable(spec, steps)
    return steps


def _antenna_aim(spec: CampaignSpec, robot: RobotSpec, bearing: float | None,
                 headings: list[float], path: tuple[str | int, ...], what: str
                 ) -> tuple[float, float | None]:
    """Pick the first heading of `headings` at which the servo reaches `bearing`.

    Returns (heading_deg, servo_deg). Robots without a servo or with an omni antenna are not
    aligned (servo None); a directional antenna without servo needs the heading to equal the
    bearing exactly (the first candidate must be the bearing itself for stationary steps).
    """
    if bearing is None or robot.antenna.beamwidth_deg >= 360 or robot.servo is None:
        return headings[0], None
    lo, hi = robot.servo.min_deg, robot.servo.max_deg
    mount = robot.servo.mount_yaw_deg
    for heading in headings:
        relative = wrap_deg(bearing - heading - mount)
        if lo - 1e-9 <= relative <= hi + 1e-9:
            return heading, round(relative, 6)
    needed = sorted({round(wrap_deg(bearing - h - mount), 1) for h in headings})
    raise spec.error(path, f"{what}: robot {robot.name!r} would need its antenna servo at "
                     f"{needed} degrees, but it reaches only [{lo:g}, {hi:g}] degrees "
                     f"(robots.{robot.name}.servo; mount_yaw_deg turns the antenna's zero)")


def _survey(spec: CampaignSpec, plan: SurveyPlan) -> list[Step]:
    rx = spec.rx_robot
    tx_xy = spec.transmitter.position_m if spec.transmitter is not None else None
    steps: list[Step] = []
    stop_mode = spec.measurement.mode == "stop"
    for r_index, route in enumerate(plan.routes):
        pts = route.points_m
        if stop_mode:
            stops = _stops_along(pts, spec.spacing_m)
            for k, (xy, heading) in enumerate(stops):
                bearing = bearing_deg(xy, tx_xy) if tx_xy is not None else None
                heading, servo = _antenna_aim(
                    spec, rx, bearing, [heading, heading + 180.0],
                    ("plan", "routes", r_index), f"route {route.name!r} stop {k}")
                steps.append(Step(f"{route.name}/s{k:04d}", len(steps), "stationary",
                                  (RobotTarget(rx.name, xy, None, wrap_deg(heading), bearing,
                                               servo),),
                                  {"route": route.name, "stop": k}))
            continue
        for leg, (a, b) in enumerate(zip(pts, pts[1:], strict=False)):
            heading = bearing_deg(a, b)
            servo = None
            mid_bearing = None
            if tx_xy is not None and rx.servo is not None and rx.antenna.beamwidth_deg < 360:
                mid = ((a[0] + b[0]) / 2, (a[1] + b[1]) / 2)
                mid_bearing = bearing_deg(mid, tx_xy)
                servo = max(rx.servo.min_deg, min(rx.servo.max_deg, wrap_deg(
                    mid_bearing - heading - rx.servo.mount_yaw_deg)))
            steps.append(Step(f"{route.name}/leg{leg:02d}", len(steps), "moving",
                              (RobotTarget(rx.name, a, b, heading, mid_bearing, servo),),
                              {"route": route.name, "leg": leg}))
    return steps


def _stops_along(pts: tuple[tuple[float, float], ...], spacing_m: float
                 ) -> list[tuple[tuple[float, float], float]]:
    """Points every `spacing_m` along a polyline (the first and last included), with headings."""
    out: list[tuple[tuple[float, float], float]] = []
    carry = 0.0
    for a, b in zip(pts, pts[1:], strict=False):
        length = math.dist(a, b)
        heading = bearing_deg(a, b)
        s = carry
        while s <= length + 1e-9:
            f = s / length
            out.append(((round(a[0] + f * (b[0] - a[0]), 6), round(a[1] + f * (b[1] - a[1]), 6)),
                        heading))
            s += spacing_m
        carry = s - length
    last = pts[-1]
    if math.dist(out[-1][0], last) > 1e-6:
        out.append((last, bearing_deg(pts[-2], pts[-1])))
    return out


def sweep_geometry(structure_m: tuple[float, float, float, float], angle_deg: float,
                   step_m: float, standoff_m: float) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(tx_xy, rx_xy, offset_m) for one sweep angle: lines perpendicular to the link direction θ.

    The structure's projection on the line direction d spans ±h_d around its centre; offsets
    cover it symmetrically in steps of `step_m`, so every TX–RX segment crosses the structure.
    """
    x0, y0, x1, y1 = structure_m
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    half_w, half_h = (x1 - x0) / 2, (y1 - y0) / 2
    theta = math.radians(angle_deg)
    n = np.array([math.cos(theta), math.sin(theta)])
    d = np.array([-math.sin(theta), math.cos(theta)])
    h_n = half_w * abs(n[0]) + half_h * abs(n[1])
    h_d = half_w * abs(d[0]) + half_h * abs(d[1])
    count = int(math.floor(2 * h_d / step_m + 1e-9)) + 1
    out = []
    for k in range(count):
        offset = (k - (count - 1) / 2) * step_m
        along = offset * d
        out.append((centre - (h_n + standoff_m) * n + along,
                    centre + (h_n + standoff_m) * n + along, offset))
    return out


def _sweep(spec: CampaignSpec, plan: SweepPlan) -> list[Step]:
    tx, rx = spec.tx_robot, spec.rx_robot
    assert tx is not None  # checked by the spec
    steps: list[Step] = []
    for a_index, angle in enumerate(plan.angles_deg):
        line_dir = angle + 90.0
        where = ("plan", "angles_deg", a_index)
        what = f"angle {angle:g}"
        tx_heading, tx_servo = _antenna_aim(spec, tx, angle, [line_dir, line_dir + 180.0],
                                            where, what)
        rx_heading, rx_servo = _antenna_aim(spec, rx, angle + 180.0,
                                            [line_dir, line_dir + 180.0], where, what)
        for k, (tx_xy, rx_xy, offset) in enumerate(
                sweep_geometry(plan.structure_m, angle, plan.step_m, plan.standoff_m)):
            t_xy = (round(float(tx_xy[0]), 6), round(float(tx_xy[1]), 6))
            r_xy = (round(float(rx_xy[0]), 6), round(float(rx_xy[1]), 6))
            steps.append(Step(
                f"{_fmt_angle(angle)}/k{k:03d}", len(steps), "stationary",
                (RobotTarget(tx.name, t_xy, None, wrap_deg(tx_heading), wrap_deg(angle), tx_servo),
                 RobotTarget(rx.name, r_xy, None, wrap_deg(rx_heading), wrap_deg(angle + 180),
                             rx_servo)),
                {"angle_deg": angle, "offset_m": round(offset, 6), "k": k}))
    return steps


def perimeter_sides(rect: tuple[float, float, float, float]
                    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The four sides of a rectangle as (start, end) points, counter-clockwise."""
    x0, y0, x1, y1 = rect
    corners = [np.array(c, float) for c in [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]]
    return {name: (corners[i], corners[(i + 1) % 4])
            for i, name in enumerate(("south", "east", "north", "west"))}


def _allowed_intervals(plan: RandomPlan, spec: CampaignSpec
                       ) -> dict[str, list[tuple[float, float]]]:
    """Per side, allowed intervals of the distance (m) from the side's start."""
    sides = perimeter_sides(plan.perimeter_m)
    blocked: dict[str, list[tuple[float, float]]] = {s: [] for s in sides}
    for i, (p, q) in enumerate(plan.forbidden_m):
        placed = False
        for name, (a, b) in sides.items():
            u = (b - a) / np.linalg.norm(b - a)
            normal = np.array([-u[1], u[0]])
            if abs(np.dot(np.array(p) - a, normal)) < 1e-6 and abs(
                    np.dot(np.array(q) - a, normal)) < 1e-6:
                s_p, s_q = float(np.dot(np.array(p) - a, u)), float(np.dot(np.array(q) - a, u))
                blocked[name].append((min(s_p, s_q), max(s_p, s_q)))
                placed = True
                break
        if not placed:
            raise spec.error(("plan", "forbidden_m", i),
                             f"segment {[list(p), list(q)]} does not lie on one side of the "
                             f"perimeter {list(plan.perimeter_m)}")
    out: dict[str, list[tuple[float, float]]] = {}
    for name, (a, b) in sides.items():
        length = float(np.linalg.norm(b - a))
        intervals = [(plan.margin_m, length - plan.margin_m)]
        for lo, hi in sorted(blocked[name]):
            nxt = []
            for s0, s1 in intervals:
                if hi <= s0 or lo >= s1:
                    nxt.append((s0, s1))
                    continue
                if lo > s0:
                    nxt.append((s0, lo))
                if hi < s1:
                    nxt.append((hi, s1))
            intervals = nxt
        out[name] = [(s0, s1) for s0, s1 in intervals if s1 - s0 > 1e-6]
    return out


def _random(spec: CampaignSpec, plan: RandomPlan) -> list[Step]:
    tx, rx = spec.tx_robot, spec.rx_robot
    assert tx is not None
    sides = perimeter_sides(plan.perimeter_m)
    allowed = _allowed_intervals(plan, spec)
    usable = [s for s in sides if allowed[s]]
    if len(usable) < 2:
        raise spec.error(("plan", "forbidden_m"), f"only {len(usable)} side(s) of the perimeter "
                         "remain usable; a random pair needs two different sides")
    rng = np.random.default_rng(plan.seed)

    def draw(side: str) -> tuple[float, float]:
        intervals = allowed[side]
        lengths = np.array([s1 - s0 for s0, s1 in intervals])
        j = int(rng.choice(len(intervals), p=lengths / lengths.sum()))
        s = float(rng.uniform(*intervals[j]))
        a, b = sides[side]
        u = (b - a) / np.linalg.norm(b - a)
        xy = a + s * u
        return (round(float(xy[0]), 4), round(float(xy[1]), 4))

    steps: list[Step] = []
    for i in range(plan.pairs):
        side_tx, side_rx = rng.choice(usable, size=2, replace=False)
        t_xy, r_xy = draw(str(side_tx)), draw(str(side_rx))
        b_tx = bearing_deg(t_xy, r_xy)
        b_rx = wrap_deg(b_tx + 180.0)
        targets = []
        for robot, xy, bearing in ((tx, t_xy, b_tx), (rx, r_xy, b_rx)):
            if robot.servo is not None and robot.antenna.beamwidth_deg < 360:
                centre = (robot.servo.min_deg + robot.servo.max_deg) / 2
                heading = wrap_deg(bearing - centre - robot.servo.mount_yaw_deg)
                servo = centre
            else:
                heading, servo = bearing, None
            targets.append(RobotTarget(robot.name, xy, None, heading, bearing, servo))
        steps.append(Step(f"pair{i:03d}", len(steps), "stationary", tuple(targets),
                          {"pair": i, "tx_side": str(side_tx), "rx_side": str(side_rx)}))
    return steps


def _check_reachable(spec: CampaignSpec, steps: list[Step]) -> None:
    """Every target inside the floor plan and not inside a wall or obstacle; legs clear too."""
    fp = spec.floor_plan
    if fp is None:
        return
    x0, y0, x1, y1 = fp.bounds_m
    for step in steps:
        for t in step.targets:
            for xy in (t.start_xy_m, t.final_xy_m):
                if not (x0 <= xy[0] <= x1 and y0 <= xy[1] <= y1):
                    raise spec.error(_plan_path(spec, step), f"step {step.step_id}: robot "
                                     f"{t.robot!r} would stand at {list(xy)}, outside the floor "
                                     f"plan bounds {list(fp.bounds_m)} (metres)")
                if bool(fp.contains(np.array(xy))[0]):
                    raise spec.error(_plan_path(spec, step), f"step {step.step_id}: robot "
                                     f"{t.robot!r} would stand at {list(xy)}, inside a wall or "
                                     f"obstacle of the floor plan")
            if t.end_xy_m is not None and _crosses(fp, t.start_xy_m, t.end_xy_m):
                raise spec.error(_plan_path(spec, step), f"step {step.step_id}: the leg "
                                 f"{list(t.start_xy_m)} -> {list(t.end_xy_m)} runs through a wall "
                                 f"or obstacle of the floor plan")


def _crosses(fp: Any, a: tuple[float, float], b: tuple[float, float]) -> bool:
    samples = max(2, int(math.dist(a, b) / 0.05) + 1)
    f = np.linspace(0.0, 1.0, samples)[:, None]
    pts = np.array(a) + f * (np.array(b) - np.array(a))
    return bool(fp.contains(pts).any())


def _plan_path(spec: CampaignSpec, step: Step) -> tuple[str | int, ...]:
    plan = spec.plan
    if isinstance(plan, SurveyPlan):
        names = [r.name for r in plan.routes]
        route = step.meta.get("route")
        if route in names:
            return ("plan", "routes", names.index(route), "points_m")
    if isinstance(plan, SweepPlan):
        return ("plan", "standoff_m")
    return ("plan", "perimeter_m")


def transit_path(spec: CampaignSpec, from_xy: tuple[float, float],
                 to_xy: tuple[float, float]) -> list[tuple[float, float]]:
    """Waypoints (metres) a robot drives through from `from_xy` before reaching `to_xy`.

    survey: straight (routes are ordered so that transits are short); sweep: around the
    structure on a circle `standoff_m` clear of its corners when the straight line would cross
    it; random: along the perimeter, the way round that avoids the forbidden segments.
    """
    plan = spec.plan
    if isinstance(plan, SweepPlan):
        return _around_structure(plan, from_xy, to_xy)
    if isinstance(plan, RandomPlan):
        return _along_perimeter(plan, from_xy, to_xy)
    return []


def _around_structure(plan: SweepPlan, a: tuple[float, float], b: tuple[float, float]
                      ) -> list[tuple[float, float]]:
    x0, y0, x1, y1 = plan.structure_m
    centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
    keep_out = math.hypot(x1 - x0, y1 - y0) / 2 + 0.5 * plan.standoff_m
    pa, pb = np.array(a, float), np.array(b, float)
    seg = pb - pa
    length2 = float(seg @ seg)
    f = 0.0 if length2 == 0 else float(np.clip((centre - pa) @ seg / length2, 0.0, 1.0))
    if np.linalg.norm(pa + f * seg - centre) >= keep_out:
        return []
    radius = max(keep_out + 0.05, float(min(np.linalg.norm(pa - centre), np.linalg.norm(pb - centre))))
    start = math.atan2(pa[1] - centre[1], pa[0] - centre[0])
    sweep = math.atan2(pb[1] - centre[1], pb[0] - centre[0]) - start
    sweep = (sweep + math.pi) % (2 * math.pi) - math.pi
    n = max(1, int(abs(sweep) / math.radians(30.0)))
    return [(round(float(centre[0] + radius * math.cos(start + sweep * k / n)), 4),
             round(float(centre[1] + radius * math.sin(start + sweep * k / n)), 4))
            for k in range(0 if np.linalg.norm(pa - centre) < radius - 1e-6 else 1, n)]


def _perimeter_s(rect: tuple[float, float, float, float], xy: tuple[float, float]
                 ) -> float:
    """Arc length (m) of the point of the rectangle's boundary nearest to `xy`, CCW from SW."""
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    x = min(max(xy[0], x0), x1)
    y = min(max(xy[1], y0), y1)
    d = {"south": abs(y - y0), "east": abs(x1 - x), "north": abs(y1 - y), "west": abs(x - x0)}
    side = min(d, key=d.__getitem__)
    if side == "south":
        return x - x0
    if side == "east":
        return w + (y - y0)
    if side == "north":
        return w + h + (x1 - x)
    return 2 * w + h + (y1 - y)


def _perimeter_xy(rect: tuple[float, float, float, float], s: float) -> tuple[float, float]:
    x0, y0, x1, y1 = rect
    w, h = x1 - x0, y1 - y0
    s %= 2 * (w + h)
    if s <= w:
        return (x0 + s, y0)
    if s <= w + h:
        return (x1, y0 + s - w)
    if s <= 2 * w + h:
        return (x1 - (s - w - h), y1)
    return (x0, y1 - (s - 2 * w - h))


def _along_perimeter(plan: RandomPlan, a: tuple[float, float], b: tuple[float, float]
                     ) -> list[tuple[float, float]]:
    rect = plan.perimeter_m
    x0, y0, x1, y1 = rect
    total = 2 * ((x1 - x0) + (y1 - y0))
    corners = [0.0, x1 - x0, (x1 - x0) + (y1 - y0), 2 * (x1 - x0) + (y1 - y0)]
    sa, sb = _perimeter_s(rect, a), _perimeter_s(rect, b)
    blocked = []
    for p, q in plan.forbidden_m:
        sp, sq = sorted((_perimeter_s(rect, p), _perimeter_s(rect, q)))
        blocked.append((sp, sq))

    def walk(direction: int) -> tuple[float, list[float]]:
        length = (sb - sa) % total if direction > 0 else (sa - sb) % total
        penalty = 0.0
        for lo, hi in blocked:  # a blocked stretch strictly inside the walk is to be avoided
            for mid in ((lo + hi) / 2,):
                offset = (mid - sa) % total if direction > 0 else (sa - mid) % total
                if 0 < offset < length:
                    penalty += 1e6
        passed = sorted(((c - sa) % total if direction > 0 else (sa - c) % total, c)
                        for c in corners)
        return length + penalty, [c for off, c in passed if 1e-9 < off < length - 1e-9]

    ccw, cw = walk(+1), walk(-1)
    _, via = ccw if ccw[0] <= cw[0] else cw
    path = []
    entry = _perimeter_xy(rect, sa)
    if math.dist(entry, a) > 1e-6:
        path.append((round(entry[0], 4), round(entry[1], 4)))
    path.extend(_perimeter_xy(rect, c) for c in via)
    return path


def summarize(spec: CampaignSpec, steps: list[Step]) -> PlanSummary:
    """Distance per robot (transits + legs, metres) and a duration estimate (seconds)."""
    speed = spec.plan.speed_m_s
    sample_speed = min(speed, spec.spacing_m * spec.measurement.sample_rate_hz)
    position = {name: r.start_xy_m for name, r in spec.robots.items()}
    heading = {name: r.start_heading_deg for name, r in spec.robots.items()}
    distance = {name: 0.0 for name in spec.robots}
    duration = 0.0
    for step in steps:
        step_time = 0.0
        for t in step.targets:
            waypoints = [*transit_path(spec, position[t.robot], t.start_xy_m), t.start_xy_m]
            transit = 0.0
            turn = 0.0
            for point in waypoints:
                hop = math.dist(position[t.robot], point)
                if hop > 1e-6:
                    turn += abs(wrap_deg(bearing_deg(position[t.robot], point)
                                         - heading[t.robot]))
                    heading[t.robot] = bearing_deg(position[t.robot], point)
                transit += hop
                position[t.robot] = point
            turn += abs(wrap_deg(t.heading_deg - heading[t.robot]))
            heading[t.robot] = t.heading_deg
            robot_time = transit / speed + turn / TURN_RATE_DEG_S
            if t.end_xy_m is not None:
                robot_time += t.leg_m / sample_speed
            distance[t.robot] += transit + t.leg_m
            position[t.robot] = t.final_xy_m
            step_time = max(step_time, robot_time)
        if step.sampling == "stationary":
            step_time += ALIGN_TIME_S + spec.measurement.dwell_s
        duration += step_time
    return PlanSummary(len(steps), {k: v for k, v in distance.items() if v > 0},
                       duration)


__all__ = ["PlanSummary", "RobotTarget", "SpecError", "Step", "bearing_deg", "expand",
           "perimeter_sides", "summarize", "sweep_geometry", "transit_path", "wrap_deg"]
