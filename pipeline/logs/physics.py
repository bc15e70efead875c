"""Checking each message's physics on the way in: what no sensor can have measured is dropped.

A driver can emit a scan without beams, limits that contradict each other (`range_min >
range_max`), an `angle_increment` of zero, ranges all NaN, odometry at infinity or one
sample 10^9 m away, stamps that stand still or run backwards. Learned from, such messages
give confident wrong lengths; discretised, a pose at infinity never ends. `Physics` looks at
each row as it is read (`pipeline.logs.reader`), per topic:

| message   | dropped when                                                             |
|-----------|--------------------------------------------------------------------------|
| any       | its stamp repeats or goes back (against the last one kept on the topic)  |
| Odometry  | a position, heading (quaternion) or velocity that is not finite          |
| LaserScan | no beams; angles or limits not finite; angle_increment 0; range_min < 0; |
|           | range_min > range_max; no beam within [range_min, range_max]             |
| Range     | limits or field of view not finite; min_range > max_range; range NaN or  |
|           | negative                                                                 |

An odometry sample farther from the last one than `MAX_SPEED_MPS` allows is a jump (a
driver reset or glitch), not motion: it and the poses after it are shifted back onto the
path, as the odometry of the robot's wheels would have continued it. A log that keeps
less than `MIN_KEPT` of its odometry or of its range data is refused (`LogError`).
"""

from __future__ import annotations

import math
from collections import Counter, defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import LogError
from pipeline.logs.types import LASER_SCAN, ODOMETRY, RANGE

__all__ = [
    "Physics",
    "MAX_SPEED_MPS",
    "JUMP_SLACK_M",
    "MIN_KEPT",
    "STAMP_REASON",
    "ODOMETRY_REASON",
    "LASER_REASONS",
    "RANGE_REASONS",
]

MAX_SPEED_MPS = 10.0
"""Faster than any robot that drives through corridors (they go 0.3-2 m/s)."""
JUMP_SLACK_M = 0.5
"""Allowed on top of MAX_SPEED_MPS * dt, for stamps that bunch up."""
MIN_KEPT = 0.5
"""A stream that keeps less than this fraction of its messages is not learned from."""

_Row = tuple[Any, ...]

STAMP_REASON = "a stamp that repeats or goes back in time"
ODOMETRY_REASON = "a position, quaternion or velocity that is not finite"
LASER_REASONS = (
    "no beams",
    "angles that are not finite",
    "angle_increment 0",
    "range limits that are not finite",
    "range_min below 0",
    "range_min > range_max",
    "no beam within [range_min, range_max] (all NaN, inf, negative or out of limits)",
)
"""A scan's problems, in the order they are looked for (`pipeline.logs.bulk_kernels` numbers them from 1)."""
RANGE_REASONS = (
    "limits or field of view that are not finite",
    "min_range > max_range",
    "a range that is NaN or negative",
)
"""An echo's problems, in the order they are looked for."""


@dataclass
class _Odometry:
    """The last pose kept on one odometry topic and the shift applied since its jumps."""

    t_ns: int = 0
    x_m: float = math.nan
    y_m: float = math.nan
    shift_x_m: float = 0.0
    shift_y_m: float = 0.0
    jumps: int = 0
    largest_m: float = 0.0


def _laser_problem(row: _Row) -> str | None:
    _, _, angle_min, angle_increment, range_min, range_max, ranges = row
    no_beams, angles, increment, limits, below, crossed, none_within = LASER_REASONS
    if not len(ranges):
        return no_beams
    if not (math.isfinite(angle_min) and math.isfinite(angle_increment)):
        return angles
    if angle_increment == 0.0:
        return increment
    if not (math.isfinite(range_min) and math.isfinite(range_max)):
        return limits
    if range_min < 0.0:
        return below
    if range_min > range_max:
        return crossed
    n = len(ranges)
    for k in (n // 2, n // 4, (3 * n) // 4):  # one beam in range will do: most scans show it here
        if range_min <= ranges[k] <= range_max:
            return None
    beams = np.asarray(ranges)
    if not np.count_nonzero((beams >= range_min) & (beams <= range_max)):
        return none_within
    return None


def _range_problem(row: _Row) -> str | None:
    _, _, range_m, min_range, max_range, field_of_view = row
    limits, crossed, no_echo = RANGE_REASONS
    if not (math.isfinite(min_range) and math.isfinite(max_range) and math.isfinite(field_of_view)):
        return limits
    if min_range > max_range:
        return crossed
    if math.isnan(range_m) or range_m < 0.0:
        return no_echo
    return None


@dataclass
class Physics:
    """The checks of one log's selected topics (topic -> message type), with their counts."""

    path: Path
    kinds: dict[str, str]
    read: Counter[str] = field(default_factory=Counter)
    dropped: defaultdict[str, Counter[str]] = field(default_factory=lambda: defaultdict(Counter))
    _last_ns: dict[str, int] = field(default_factory=dict)
    _odometry: dict[str, _Odometry] = field(default_factory=dict)

    def check(self, topic: str, msgtype: str, t_ns: int, row: _Row) -> _Row | None:
        """The row to keep (an odometry row may come back shifted), or None to drop it."""
        self.read[topic] += 1
        problem = self._problem(msgtype, row)
        if problem is None and t_ns <= self._last_ns.get(topic, -1):
            problem = STAMP_REASON
        if problem is not None:
            self.dropped[topic][problem] += 1
            return None
        if msgtype == ODOMETRY:
            row = self._continued(topic, t_ns, row)
        self._last_ns[topic] = t_ns
        return row

    @staticmethod
    def _problem(msgtype: str, row: _Row) -> str | None:
        if msgtype == ODOMETRY:
            # a sum of finite numbers is finite; an infinity or a NaN among them makes it not
            if not math.isfinite(row[1] + row[2] + row[3] + row[4] + row[5]):
                return ODOMETRY_REASON
            return None
        if msgtype == LASER_SCAN:
            return _laser_problem(row)
        if msgtype == RANGE:
            return _range_problem(row)
        return None

    def _continued(self, topic: str, t_ns: int, row: _Row) -> _Row:
        """The odometry row on the path so far: a jump is taken out of it and all after it."""
        state = self._odometry.get(topic)
        if state is None:
            state = self._odometry[topic] = _Odometry()
        x_m, y_m = row[1] + state.shift_x_m, row[2] + state.shift_y_m
        dx, dy = x_m - state.x_m, y_m - state.y_m  # NaN before the first sample: no jump
        allowed_m = MAX_SPEED_MPS * (t_ns - state.t_ns) * 1e-9 + JUMP_SLACK_M
        if dx * dx + dy * dy > allowed_m * allowed_m:
            step_m = math.hypot(dx, dy)
            state.shift_x_m -= dx
            state.shift_y_m -= dy
            x_m, y_m = state.x_m, state.y_m
            state.jumps += 1
            state.largest_m = max(state.largest_m, step_m)
        state.t_ns, state.x_m, state.y_m = t_ns, x_m, y_m
        if state.shift_x_m or state.shift_y_m:
            return (row[0], x_m, y_m, *row[3:])
        return row

    # ------------------------------------------------------------------ batches checked in bulk

    def counted(self, topics: Sequence[str], topic: np.ndarray, codes: np.ndarray, reasons: Sequence[str]) -> None:
        """Count a batch that `pipeline.logs.bulk_kernels` checked, as `check` would have row
        by row: rows read per topic, and those dropped per reason, new reasons in the order
        first met. `topic`: index into `topics` of each row; `codes`: 0 kept, k dropped for
        `reasons[k - 1]`."""
        for k, n in enumerate(np.bincount(topic, minlength=len(topics))):
            if n:
                self.read[topics[k]] += int(n)
        dropped = np.flatnonzero(codes)
        if not len(dropped):
            return
        keys = topic[dropped].astype(np.int64) * 256 + codes[dropped]
        unique, first, counts = np.unique(keys, return_index=True, return_counts=True)
        order = np.argsort(first)
        for key, n in zip(unique[order].tolist(), counts[order].tolist(), strict=True):
            self.dropped[topics[key // 256]][reasons[key % 256 - 1]] += n

    def last_stamps(self, topics: Sequence[str]) -> np.ndarray:
        """The last stamp kept on each topic (-1 before any), to carry through a kernel."""
        return np.array([self._last_ns.get(t, -1) for t in topics], dtype=np.int64)

    def keep_last_stamps(self, topics: Sequence[str], last_ns: np.ndarray) -> None:
        for t, last in zip(topics, last_ns.tolist(), strict=True):
            if last != self._last_ns.get(t, -1):
                self._last_ns[t] = last

    def odometry_state(self, topics: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """Each odometry topic's last kept pose and shift (x, y, shift x, shift y: shape
        (topics, 4)) and its stamp, to carry through `bulk_kernels.odometry_checks`."""
        states = [self._odometry.get(t) or _Odometry() for t in topics]
        pose = np.array([(s.x_m, s.y_m, s.shift_x_m, s.shift_y_m) for s in states], dtype=np.float64).reshape(-1, 4)
        return pose, np.array([s.t_ns for s in states], dtype=np.int64)

    def keep_odometry_state(
        self, topics: Sequence[str], pose: np.ndarray, t_ns: np.ndarray, kept: np.ndarray, jumps: Sequence[tuple[int, float, float]]
    ) -> None:
        """Take back what the kernel carried: the state of each topic that kept a row
        (`kept`, per topic), and the jumps it took out, as (topic index, dx, dy)."""
        for k, t in enumerate(topics):
            if kept[k]:
                state = self._odometry.setdefault(t, _Odometry())
                state.x_m, state.y_m, state.shift_x_m, state.shift_y_m = pose[k].tolist()
                state.t_ns = int(t_ns[k])
        for k, dx, dy in jumps:
            state = self._odometry[topics[k]]
            state.jumps += 1
            state.largest_m = max(state.largest_m, math.hypot(dx, dy))

    def warnings(self) -> list[str]:
        """What was dropped or repaired, one line per topic."""
        lines = []
        for topic in sorted(self.dropped):
            reasons = ", ".join(f"{n} with {why}" for why, n in self.dropped[topic].most_common())
            lines.append(
                f"dropped {sum(self.dropped[topic].values())} of {self.read[topic]} messages on {topic}: {reasons}"
            )
        for topic, state in sorted(self._odometry.items()):
            if state.jumps:
                lines.append(
                    f"{state.jumps} jump(s) in the odometry on {topic} (up to {state.largest_m:.3g} m, faster than "
                    f"{MAX_SPEED_MPS:g} m/s) taken out: the poses after each continue the path"
                )
        return lines

    def refuse_if_too_little(self) -> None:
        """LogError when the odometry or the range data keeps less than MIN_KEPT of its messages."""
        streams = {"odometry": [t for t, k in self.kinds.items() if k == ODOMETRY]}
        streams["range data"] = [t for t, k in self.kinds.items() if k in (LASER_SCAN, RANGE)]
        for what, topics in streams.items():
            read = sum(self.read[t] for t in topics)
            dropped = sum(sum(self.dropped[t].values()) for t in topics)
            if dropped and read - dropped < max(2, MIN_KEPT * read):
                reasons = Counter[str]()
                for t in topics:
                    reasons.update(self.dropped[t])
                why = ", ".join(f"{n} with {r}" for r, n in reasons.most_common(3))
                msg = (
                    f"{self.path}: too little usable {what}: {read - dropped} of {read} messages on "
                    f"{', '.join(topics)} pass the checks ({why})"
                )
                raise LogError(msg)
