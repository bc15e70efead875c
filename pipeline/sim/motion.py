"""The true motion: a plan executed as control steps of constant twist, exactly integrated.

The true motion is a sequence of control steps of constant (v, w); the pose inside a step
is exact (`pose_at`), so sensors and odometry sample it at their own times. Yaws in a
`Trajectory` are unwrapped (they accumulate turns); positions are in the building frame
(`pipeline.sim.frames`).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.sim.frames import wrap_angle
from pipeline.sim.plans import Drive, Pause, Rotate, StartPose, Step
from pipeline.sim.robot import DrivingStyle

__all__ = ["Trajectory", "pose_at", "drive"]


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


def _arc(
    x: np.ndarray, y: np.ndarray, yaw: np.ndarray, v: np.ndarray, w: np.ndarray, tau: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
