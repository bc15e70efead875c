"""The simulated robot: a differential drive that follows a route, and its wheel odometry.

The robot drives a route of nodes (`pipeline.sim.routes.coverage_walk`) like a person guiding
it would: it rotates in place at sharp turns and at dead ends, cuts the corner in an arc at
wide turns (pure pursuit with a lookahead), varies its speed, stops now and then, sometimes
turns around in mid-corridor and comes back, and keeps roughly to the corridor's centre
with a slowly wandering lateral offset. Nothing here knows the POMDP.

The true motion is a sequence of control steps of constant (v, w); the pose inside a step
is exact (`pose_at`), so sensors and odometry sample it at their own times. Yaws in a
`Trajectory` are unwrapped (they accumulate turns); positions are in the building frame
(`pipeline.sim.world`).

Wheel odometry integrates noisy wheel increments: a per-robot scale error, a heading drift
per metre (wheels of slightly different radii), a turn scale error (the wheel base is not
quite what the firmware thinks) and random jitter.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from pipeline.sim.routes import corridor_between
from pipeline.model.topomap import Heading
from pipeline.sim.world import World, yaw_of_heading

__all__ = [
    "OdometryErrors",
    "RobotModel",
    "DrivingStyle",
    "StartPose",
    "Rotate",
    "Pause",
    "Drive",
    "Step",
    "Trajectory",
    "OdometryState",
    "OdometrySamples",
    "draw_robot",
    "draw_start",
    "route_legs",
    "plan_route",
    "drive",
    "pose_at",
    "sample_times",
    "start_odometry",
    "odometry_samples",
    "route_corridors",
    "wrap_angle",
]


def wrap_angle(angle_rad: np.ndarray | float) -> np.ndarray | float:
    """Angles wrapped into [-pi, pi)."""
    return (np.asarray(angle_rad) + math.pi) % (2 * math.pi) - math.pi


# --- the robot and how it is driven -----------------------------------------------------


@dataclass(frozen=True)
class OdometryErrors:
    """Systematic and random errors of the wheel odometry of one robot.

    scale: fractional distance error (0.02 reads 2 % long); yaw_bias_rad_per_m: heading
    drift per metre driven; turn_scale: fractional error of rotations; wheel_noise_m:
    standard deviation of each wheel's increment per square root of the metres it turned.
    """

    scale: float = 0.0
    yaw_bias_rad_per_m: float = 0.0
    turn_scale: float = 0.0
    wheel_noise_m: float = 0.0


@dataclass(frozen=True)
class RobotModel:
    """A differential-drive robot: geometry and odometry errors."""

    wheel_base_m: float = 0.4
    radius_m: float = 0.25
    errors: OdometryErrors = OdometryErrors()


def draw_robot(
    rng: np.random.Generator,
    scale: tuple[float, float] = (0.01, 0.03),
    yaw_bias_deg_per_m: tuple[float, float] = (0.1, 0.4),
    turn_scale: tuple[float, float] = (0.005, 0.02),
    wheel_noise_m: float = 0.002,
) -> RobotModel:
    """A robot with odometry errors drawn from the ranges, each with a random sign."""
    sign = rng.choice([-1.0, 1.0], size=3)
    errors = OdometryErrors(
        scale=float(sign[0] * rng.uniform(*scale)),
        yaw_bias_rad_per_m=float(sign[1] * math.radians(rng.uniform(*yaw_bias_deg_per_m))),
        turn_scale=float(sign[2] * rng.uniform(*turn_scale)),
        wheel_noise_m=wheel_noise_m,
    )
    return RobotModel(errors=errors)


@dataclass(frozen=True)
class DrivingStyle:
    """How the robot is driven: speeds, limits, and how often it does what."""

    speed_mps: tuple[float, float] = (0.3, 0.8)
    accel_mps2: float = 0.5
    turn_rate_radps: float = 1.0
    turn_accel_radps2: float = 2.0
    corner_speed_mps: float = 0.3
    sharp_turn_probability: float = 0.5
    stop_probability: float = 0.12
    stop_s: tuple[float, float] = (1.0, 6.0)
    turn_around_probability: float = 0.08
    turn_around_back_m: tuple[float, float] = (1.0, 4.0)
    speed_change_probability: float = 0.3
    lookahead_m: tuple[float, float] = (0.6, 1.0)
    wobble_m: float = 0.08
    wobble_max_m: float = 0.25
    wobble_time_s: float = 3.0
    heading_error_rad: float = 0.03
    turn_rate_noise_radps: float = 0.03
    settle_s: float = 1.0


@dataclass(frozen=True)
class StartPose:
    """Where the robot starts: pose, the first node it heads for, and the corridor it starts
    in (None when it starts at that node)."""

    xy: np.ndarray
    yaw_rad: float
    first_node: str
    corridor: str | None = None


def draw_start(world: World, rng: np.random.Generator) -> StartPose:
    """A random node or 1 m corridor cell, uniformly, with a random heading."""
    topomap = world.topomap
    cells = [(None, n, 0) for n in world.node_names]
    cells += [(c, None, p) for c in world.corridor_names for p in range(1, world.lengths_m[c])]
    corridor, node, position = cells[int(rng.integers(len(cells)))]
    yaw = float(rng.uniform(-math.pi, math.pi))
    jitter = rng.normal(0.0, 0.1, size=2)
    if corridor is None:
        return StartPose(world.xy(node) + jitter, yaw, node)
    c = topomap.corridors[corridor]
    unit = np.asarray(c.heading.unit, dtype=float)
    xy = world.xy(c.start) + unit * position + np.array([-unit[1], unit[0]]) * jitter[0]
    first = c.start if rng.random() < 0.5 else c.end
    return StartPose(xy, yaw, first, corridor)


# --- the plan: motion primitives ----------------------------------------------------------


@dataclass(frozen=True)
class Rotate:
    """Rotate in place to an absolute yaw (rad), whichever way is shorter."""

    yaw_rad: float


@dataclass(frozen=True)
class Pause:
    """Stand still."""

    duration_s: float


@dataclass(frozen=True)
class Drive:
    """Follow a polyline by pure pursuit and stop at its end.

    points_m: shape (K, 2); speeds_mps: cruise speed of each segment, shape (K-1,).
    Corners of the polyline are taken as arcs that cut the corner (wide turns).
    """

    points_m: np.ndarray
    speeds_mps: np.ndarray
    lookahead_m: float


Step = Rotate | Pause | Drive


def route_legs(world: World, start: StartPose, route: Sequence[str]) -> list[tuple[np.ndarray, Heading]]:
    """The straight legs of a route: (target node centre, heading of travel) each, starting
    with the stretch from a start in mid-corridor to the first node."""
    topomap = world.topomap
    legs: list[tuple[np.ndarray, Heading]] = []
    if start.corridor is not None:
        c = topomap.corridors[start.corridor]
        legs.append((world.xy(start.first_node), c.heading if start.first_node == c.end else c.heading.opposite))
    for a, b in zip(route, route[1:]):
        c = topomap.corridors[corridor_between(topomap, a, b)]
        legs.append((world.xy(b), c.heading if c.start == a else c.heading.opposite))
    return legs


def plan_route(
    world: World, start: StartPose, route: Sequence[str], style: DrivingStyle, rng: np.random.Generator
) -> list[Step]:
    """The primitives that drive `route` (node names, from `start.first_node`)."""
    legs = route_legs(world, start, route)
    steps: list[Step] = [Pause(style.settle_s)]
    if not legs:
        return steps

    def heading_yaw(h: Heading, extra: float = 0.0) -> float:
        return yaw_of_heading(h) + extra + float(rng.normal(0.0, style.heading_error_rad))

    points: list[np.ndarray] = [np.asarray(start.xy, dtype=float)]
    speeds: list[float] = []

    def add(point: np.ndarray, speed_mps: float) -> None:
        points.append(point)
        speeds.append(speed_mps)

    def flush() -> None:
        if len(points) >= 2:
            steps.append(Drive(np.array(points), np.array(speeds), float(rng.uniform(*style.lookahead_m))))
        del points[:-1]
        speeds.clear()

    steps.append(Rotate(heading_yaw(legs[0][1])))
    for k, (target, heading) in enumerate(legs):
        here = points[-1]
        length = float(np.hypot(*(target - here)))
        speed = float(rng.uniform(*style.speed_mps))
        event = rng.random()
        cut = float(rng.uniform(0.2, 0.8)) * length
        mid = here + (target - here) * (cut / length if length > 0 else 0.0)
        p_stop = style.stop_probability
        p_turn = p_stop + style.turn_around_probability
        p_speed = p_turn + style.speed_change_probability
        if event < p_stop and length > 1.0:
            add(mid, speed)
            flush()
            steps.append(Pause(float(rng.uniform(*style.stop_s))))
        elif event < p_turn and cut > 1.5:
            add(mid, speed)
            flush()
            steps.append(Rotate(heading_yaw(heading, math.pi)))
            back = min(float(rng.uniform(*style.turn_around_back_m)), cut - 0.5)
            unit = (target - here) / length
            add(mid - unit * back, float(rng.uniform(*style.speed_mps)))
            flush()
            steps.append(Rotate(heading_yaw(heading)))
        elif event < p_speed and length > 1.0:
            add(mid, speed)
            speed = float(rng.uniform(*style.speed_mps))
        add(target, speed)
        if k + 1 == len(legs):
            break
        turn = (legs[k + 1][1] - heading) % 4
        if turn == 2 or (turn != 0 and rng.random() < style.sharp_turn_probability):
            flush()
            steps.append(Rotate(heading_yaw(legs[k + 1][1])))
    flush()
    steps.append(Pause(style.settle_s))
    return steps


# --- the true motion --------------------------------------------------------------------


@dataclass(frozen=True)
class Trajectory:
    """Control steps of constant twist, shapes (n,): the step's start time (int ns), the
    pose then (yaw unwrapped), the distance driven so far, and the twist over the step."""

    t_ns: np.ndarray
    dt_ns: int
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    s_m: np.ndarray
    v_mps: np.ndarray
    w_radps: np.ndarray

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def start_ns(self) -> int:
        return int(self.t_ns[0])

    @property
    def stop_ns(self) -> int:
        """End of the last step (exclusive bound of the times this chunk covers)."""
        return int(self.t_ns[-1]) + self.dt_ns


def _arc(x, y, yaw, v, w, tau):  # noqa: ANN001, ANN202 - scalar or array alike
    """Exact pose after `tau` s of constant twist from (x, y, yaw)."""
    half = w * tau / 2
    chord = v * tau * np.sinc(half / math.pi)
    return x + chord * np.cos(yaw + half), y + chord * np.sin(yaw + half), yaw + w * tau


def _arc_scalar(x: float, y: float, yaw: float, v: float, w: float, tau: float) -> tuple[float, float, float]:
    """`_arc` for one pose, with `math` (the control loop's hot path)."""
    half = w * tau / 2
    chord = v * tau * (math.sin(half) / half if abs(half) > 1e-12 else 1.0)
    return x + chord * math.cos(yaw + half), y + chord * math.sin(yaw + half), yaw + w * tau


def pose_at(traj: Trajectory, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """True (x_m, y_m, yaw_rad unwrapped, s_m) at times inside the chunk, shapes like t_ns."""
    t = np.asarray(t_ns, dtype=np.int64)
    k = np.clip(np.searchsorted(traj.t_ns, t, side="right") - 1, 0, len(traj) - 1)
    tau = (t - traj.t_ns[k]) * 1e-9
    v, w = traj.v_mps[k], traj.w_radps[k]
    x, y, yaw = _arc(traj.x_m[k], traj.y_m[k], traj.yaw_rad[k], v, w, tau)
    return x, y, yaw, traj.s_m[k] + v * tau


class _Integrator:
    """Integrates control steps exactly and collects them into `Trajectory` chunks."""

    def __init__(self, start: StartPose, style: DrivingStyle, rng: np.random.Generator, t0_ns: int, dt_ns: int, chunk: int):
        self.x, self.y, self.yaw = float(start.xy[0]), float(start.xy[1]), float(start.yaw_rad)
        self.s = self.v = self.w = 0.0
        self.style, self.rng = style, rng
        self.t_ns, self.dt_ns, self.dt = t0_ns, dt_ns, dt_ns * 1e-9
        self.chunk = chunk
        self.times: list[int] = []
        self.rows: list[tuple[float, ...]] = []
        self._noise = np.empty(0)
        self._used = 0

    def normal(self) -> float:
        if self._used == len(self._noise):
            self._noise, self._used = self.rng.standard_normal(4096), 0
        self._used += 1
        return float(self._noise[self._used - 1])

    def step(self, v_cmd: float, w_cmd: float) -> None:
        """One control step: limit accelerations, add floor/motor noise, integrate."""
        st, dt = self.style, self.dt
        dv, dw = st.accel_mps2 * dt, st.turn_accel_radps2 * dt
        self.v = min(max(v_cmd, self.v - dv), self.v + dv)
        self.w = min(max(w_cmd, self.w - dw), self.w + dw)
        moving = min(1.0, abs(self.v) / 0.3 + abs(self.w) / 0.5)
        w = self.w + st.turn_rate_noise_radps * moving * self.normal()
        self.times.append(self.t_ns)
        self.rows.append((self.x, self.y, self.yaw, self.s, self.v, w))
        self.x, self.y, self.yaw = _arc_scalar(self.x, self.y, self.yaw, self.v, w, dt)
        self.s += self.v * dt
        self.t_ns += self.dt_ns

    def full(self) -> bool:
        return len(self.rows) >= self.chunk

    def flush(self) -> Trajectory:
        a = np.array(self.rows, dtype=np.float64).reshape(-1, 6)
        t = np.array(self.times, dtype=np.int64)
        self.rows, self.times = [], []
        return Trajectory(
            t_ns=t,
            dt_ns=self.dt_ns,
            x_m=a[:, 0],
            y_m=a[:, 1],
            yaw_rad=a[:, 2],
            s_m=a[:, 3],
            v_mps=a[:, 4],
            w_radps=a[:, 5],
        )


def _halt(robot: _Integrator) -> Iterator[Trajectory]:
    while robot.v != 0.0 or robot.w != 0.0:
        robot.step(0.0, 0.0)
        if robot.full():
            yield robot.flush()


def _rotate(robot: _Integrator, target_rad: float) -> Iterator[Trajectory]:
    st = robot.style
    for _ in range(int(60 / robot.dt)):
        error = float(wrap_angle(target_rad - robot.yaw))
        if abs(error) < 0.01 and abs(robot.w) < 2 * st.turn_accel_radps2 * robot.dt:
            break
        rate = min(st.turn_rate_radps, math.sqrt(2 * 0.8 * st.turn_accel_radps2 * abs(error)))
        robot.step(0.0, math.copysign(rate, error))
        if robot.full():
            yield robot.flush()
    else:
        msg = f"rotation to yaw {target_rad:.3f} rad did not settle in 60 s"
        raise RuntimeError(msg)
    yield from _halt(robot)


def _pause(robot: _Integrator, duration_s: float) -> Iterator[Trajectory]:
    for _ in range(int(round(duration_s / robot.dt))):
        robot.step(0.0, 0.0)
        if robot.full():
            yield robot.flush()


def _follow(robot: _Integrator, drive_: Drive) -> Iterator[Trajectory]:
    """Pure pursuit along the polyline with a wandering lateral offset; stop at its end."""
    st, dt = robot.style, robot.dt
    pts = [(float(x), float(y)) for x, y in drive_.points_m]
    seg = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(pts, pts[1:])]
    lengths = [math.hypot(*d) for d in seg]
    keep = [i for i, n in enumerate(lengths) if n > 1e-6]
    if not keep:
        return
    pts = [pts[keep[0]]] + [pts[i + 1] for i in keep]
    seg, lengths = [seg[i] for i in keep], [lengths[i] for i in keep]
    speeds = [float(drive_.speeds_mps[i]) for i in keep]
    units = [(d[0] / n, d[1] / n) for d, n in zip(seg, lengths)]
    cum = [0.0]
    for n in lengths:
        cum.append(cum[-1] + n)
    total = cum[-1]
    corners = [
        cum[j]
        for j in range(1, len(pts) - 1)
        if units[j - 1][0] * units[j][0] + units[j - 1][1] * units[j][1] < math.cos(0.35)
    ]
    lookahead = drive_.lookahead_m
    decel = 0.6 * st.accel_mps2
    decay = math.exp(-dt / st.wobble_time_s)
    kick = st.wobble_m * math.sqrt(1 - decay * decay)
    wobble = 0.0
    i = 0
    limit = int((total / st.speed_mps[0] * 4 + 60) / dt)
    for _ in range(limit):
        # progress along the polyline: project on this segment, move on when the next is nearer
        while True:
            t_i, d_i = _project(robot.x, robot.y, pts[i], units[i], lengths[i])
            if i + 1 < len(seg):
                t_n, d_n = _project(robot.x, robot.y, pts[i + 1], units[i + 1], lengths[i + 1])
                if d_n <= d_i and (t_n > 0 or t_i >= lengths[i]):
                    i += 1
                    continue
            break
        s_here = cum[i] + t_i
        remaining = total - s_here
        if remaining < 0.01:
            break
        # the lookahead point, shifted sideways by the wobble
        s_goal = min(s_here + lookahead, total)
        j = min(bisect.bisect_right(cum, s_goal) - 1, len(seg) - 1)
        ux, uy = units[j]
        offset = wobble * min(1.0, remaining / lookahead)
        gx = pts[j][0] + ux * (s_goal - cum[j]) - uy * offset
        gy = pts[j][1] + uy * (s_goal - cum[j]) + ux * offset
        dx, dy = gx - robot.x, gy - robot.y
        c, s = math.cos(robot.yaw), math.sin(robot.yaw)
        ahead, left = c * dx + s * dy, -s * dx + c * dy
        reach = max(math.hypot(ahead, left), 0.05)
        alpha = math.atan2(left, ahead)
        # speed: cruise, slowed for heading error, corners and the stop at the end
        v = speeds[i] * max(0.1, math.cos(alpha))
        v = min(v, max(0.03, math.sqrt(2 * decel * remaining)))
        k = bisect.bisect_right(corners, s_here)
        if k < len(corners):
            v = min(v, math.sqrt(st.corner_speed_mps**2 + 2 * decel * (corners[k] - s_here)))
        if k > 0 and s_here - corners[k - 1] < 0.5 * lookahead:
            v = min(v, st.corner_speed_mps)
        if abs(alpha) > 1.2:  # far off: turn towards the path first
            v, w = 0.0, math.copysign(0.5 * st.turn_rate_radps, alpha)
        else:
            w = max(-st.turn_rate_radps, min(st.turn_rate_radps, robot.v * 2 * math.sin(alpha) / reach))
        robot.step(v, w)
        wobble = max(-st.wobble_max_m, min(st.wobble_max_m, wobble * decay + kick * robot.normal()))
        if robot.full():
            yield robot.flush()
    else:
        msg = f"driving {total:.1f} m towards ({pts[-1][0]:.1f}, {pts[-1][1]:.1f}) did not arrive"
        raise RuntimeError(msg)
    yield from _halt(robot)


def _project(x: float, y: float, a: tuple[float, float], u: tuple[float, float], n: float) -> tuple[float, float]:
    """Distance along a segment (clamped to [0, n]) of the foot of (x, y), and the distance to it."""
    t = min(max((x - a[0]) * u[0] + (y - a[1]) * u[1], 0.0), n)
    return t, math.hypot(x - a[0] - u[0] * t, y - a[1] - u[1] * t)


def drive(
    plan: Sequence[Step],
    start: StartPose,
    style: DrivingStyle,
    rng: np.random.Generator,
    start_time_ns: int = 0,
    dt_ns: int = 20_000_000,
    chunk_steps: int = 250,
) -> Iterator[Trajectory]:
    """Execute a plan from `start`: the true motion, as chunks of `chunk_steps` control
    steps of `dt_ns` each (the last chunk may be shorter)."""
    robot = _Integrator(start, style, rng, start_time_ns, dt_ns, chunk_steps)
    for step in plan:
        if isinstance(step, Rotate):
            yield from _rotate(robot, step.yaw_rad)
        elif isinstance(step, Pause):
            yield from _pause(robot, step.duration_s)
        else:
            yield from _follow(robot, step)
    if robot.rows:
        yield robot.flush()


# --- wheel odometry ---------------------------------------------------------------------


def sample_times(start_ns: int, stop_ns: int, period_ns: int, origin_ns: int = 0) -> np.ndarray:
    """The times `origin_ns + k * period_ns` in [start_ns, stop_ns), int64, shape (n,)."""
    first = -(-(start_ns - origin_ns) // period_ns)
    last = -(-(stop_ns - origin_ns) // period_ns)
    return origin_ns + np.arange(first, last, dtype=np.int64) * period_ns


@dataclass(frozen=True)
class OdometryState:
    """What odometry carries from one sample to the next: the true distance and unwrapped
    yaw at the last sample, and the estimated pose in the odometry frame."""

    t_ns: int
    s_m: float
    yaw_true_rad: float
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0


@dataclass(frozen=True)
class OdometrySamples:
    """Odometry messages, shapes (n,): pose in the odometry frame (yaw wrapped), twist."""

    t_ns: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    yaw_rad: np.ndarray
    vx_mps: np.ndarray
    wz_radps: np.ndarray

    def __len__(self) -> int:
        return len(self.t_ns)


def start_odometry(t_ns: int, yaw_true_rad: float) -> OdometryState:
    """Odometry before the first sample: at the origin of its frame, facing +x."""
    return OdometryState(t_ns=t_ns, s_m=0.0, yaw_true_rad=yaw_true_rad)


def odometry_samples(
    traj: Trajectory,
    t_ns: np.ndarray,
    state: OdometryState,
    robot: RobotModel,
    rng: np.random.Generator,
) -> tuple[OdometrySamples, OdometryState]:
    """Odometry at times `t_ns` (inside the chunk, after `state.t_ns`), from noisy wheel
    increments between consecutive samples; returns the samples and the state after them."""
    t = np.asarray(t_ns, dtype=np.int64)
    if len(t) == 0:
        empty = np.empty(0)
        return OdometrySamples(t, empty, empty, empty, empty, empty), state
    _, _, yaw_true, s_true = pose_at(traj, t)
    ds = np.diff(s_true, prepend=state.s_m)
    dyaw = np.diff(yaw_true, prepend=state.yaw_true_rad)
    e, b = robot.errors, robot.wheel_base_m
    left, right = ds - b / 2 * dyaw, ds + b / 2 * dyaw
    unequal = e.yaw_bias_rad_per_m * b / (2 * (1 + e.turn_scale))  # wheel radius imbalance
    noise = rng.standard_normal((2, len(t))) * e.wheel_noise_m
    left_m = left * (1 + e.scale) * (1 - unequal) + noise[0] * np.sqrt(np.abs(left))
    right_m = right * (1 + e.scale) * (1 + unequal) + noise[1] * np.sqrt(np.abs(right))
    base_m = b * (1 + e.scale) / (1 + e.turn_scale)  # the wheel base the firmware assumes
    ds_m = (left_m + right_m) / 2
    dyaw_m = (right_m - left_m) / base_m
    yaw = state.yaw_rad + np.cumsum(dyaw_m)
    mid = yaw - dyaw_m / 2
    x = state.x_m + np.cumsum(ds_m * np.cos(mid))
    y = state.y_m + np.cumsum(ds_m * np.sin(mid))
    dt = np.diff(t, prepend=state.t_ns) * 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        vx = np.where(dt > 0, ds_m / dt, 0.0)
        wz = np.where(dt > 0, dyaw_m / dt, 0.0)
    samples = OdometrySamples(t, x, y, np.asarray(wrap_angle(yaw)), vx, wz)
    after = replace(
        state,
        t_ns=int(t[-1]),
        s_m=float(s_true[-1]),
        yaw_true_rad=float(yaw_true[-1]),
        x_m=float(x[-1]),
        y_m=float(y[-1]),
        yaw_rad=float(yaw[-1]),
    )
    return samples, after


def route_corridors(world: World, route: Sequence[str]) -> Mapping[str, int]:
    """How often a route of nodes traverses each corridor."""
    counts = {c: 0 for c in world.corridor_names}
    for a, b in zip(route, route[1:]):
        counts[corridor_between(world.topomap, a, b)] += 1
    return counts
