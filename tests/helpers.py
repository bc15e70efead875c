"""What the tests share: paths, tiny maps and models, small real logs, the README's queries.

One module, so that no test file imports another. Logs are written with the project's own
writers into `tmp_path` (no binary fixtures); the real data under `../shared/` is found
there, or where `GROWBW_REAL_DATA` points (a folder holding `aces/`).
"""

from __future__ import annotations

import itertools
import math
import os
import re
from pathlib import Path

import numpy as np

from pipeline.learn.inference import combo_classes, observation_table
from pipeline.logs.writer import LogWriter
from pipeline.model.params import (
    Action,
    LengthBounds,
    ModelParams,
    Report,
    factory_sensor_model,
)
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.topomap import Heading, TopoMap, parse_map
from pipeline.model.traces import NO_READING, Trace

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SHARED = ROOT.parent / "shared"
REAL_DATA = Path(os.environ.get("GROWBW_REAL_DATA", SHARED / "data" / "real"))
ACES = REAL_DATA / "aces"

EXACT = np.array([[1.0, 0, 0, 0], [0, 0, 0, 1.0], [0, 1.0, 0, 0]])


def perfect_sensor() -> np.ndarray:
    """Front: walls as walls, open corridor as nothing; sides: nothing beside walls, doors
    as small openings, corridors as large ones."""
    s = np.full((3, 3, 5), 0.2)
    s[0, 0] = [0, 1, 0, 0, 0]
    s[0, 1] = [1, 0, 0, 0, 0]
    s[1:, 0] = [1, 0, 0, 0, 0]
    s[1:, 1] = [0, 0, 0, 0, 1]
    s[1:, 2] = [0, 0, 1, 0, 0]
    return s


def tiny_map(lengths: tuple[int, ...] = (2,), openings: bool = True) -> TopoMap:
    """A straight hallway of len(lengths) corridors, east to west, a door at its first node."""
    nodes = {f"J{i}": {} for i in range(len(lengths) + 1)}
    if openings:
        nodes["J0"] = {"openings": ["N"]}
    corridors = {
        f"c{i}": {"from": f"J{i}", "to": f"J{i + 1}", "heading": "E"} for i in range(len(lengths))
    }
    return parse_map({"name": "tiny", "nodes": nodes, "corridors": corridors}, source="tiny.yaml")


def dead_end_trace(forwards: int) -> tuple:
    topomap = tiny_map((3,), openings=False)
    pomdp = compile_pomdp(topomap, {"c0": LengthBounds(2, 4, open_ended=False)})
    params = ModelParams({"c0": np.full(3, 1 / 3)}, perfect_sensor(), EXACT)
    reports = np.full((forwards, 3), NO_READING)
    reports[:, 0] = Report.NOTHING
    reports[-1, 0] = Report.WALL
    trace = Trace("hall", [Action.FORWARD] * forwards, reports)
    start = np.zeros(pomdp.n_states)
    start[4 * 0 + Heading.E] = 1.0  # at J0, facing the hallway
    return pomdp, params, trace, start


def tied_map():
    """A - c1 - B - c2 - C eastwards, a door north of B, c1 and c2 equally long."""
    text = {
        "name": "tied",
        "nodes": {"A": {}, "B": {"openings": ["N"]}, "C": {}},
        "corridors": {
            "c1": {"from": "A", "to": "B", "heading": "E"},
            "c2": {"from": "B", "to": "C", "heading": "E"},
        },
        "equal_length": [["c1", "c2"]],
    }
    return parse_map(text)


def two_corridor_map(**extra):
    c1 = {"from": "A", "to": "B", "heading": "E", **extra}
    return parse_map(
        {
            "name": "two",
            "nodes": {"A": {}, "B": {}, "C": {}},
            "corridors": {"c1": c1, "c2": {"from": "B", "to": "C", "heading": "N"}},
        }
    )


def params_for(pomdp, actuator=EXACT, lengths=None):
    lengths = lengths or {g: np.full(b.n_chains, 1 / b.n_chains) for g, b in pomdp.bounds.items()}
    return ModelParams(lengths, factory_sensor_model(), actuator)


def random_params(pomdp, rng):
    lengths = {g: rng.dirichlet(np.ones(b.n_chains)) for g, b in pomdp.bounds.items()}
    return ModelParams(
        lengths=lengths,
        sensor=rng.dirichlet(np.ones(5), size=(3, 3)),
        actuator=rng.dirichlet(np.ones(4), size=3),
    )


def dense(pomdp, params):
    """Dense T[a], shape (A, S, S)."""
    s = pomdp.n_states
    values = pomdp.transition_values(params)
    t = pomdp.transitions
    out = np.zeros((3, s, s))
    np.add.at(out, (t.action(s), t.src(s), t.dst.astype(np.int64)), values)
    return out


def brute_force(pomdp, params, trace, initial):
    """Likelihood and state marginals by summing over every path s_-1, s_0, ..., s_T-1."""
    T = dense(pomdp, params)
    lik = observation_table(params.sensor, combo_classes(), trace.reports)[:, pomdp.combo]
    n, steps = pomdp.n_states, len(trace)
    total = 0.0
    marg = np.zeros((steps, n))
    for path in itertools.product(range(n), repeat=steps + 1):
        p = initial[path[0]]
        for t in range(steps):
            p *= T[trace.actions[t], path[t], path[t + 1]] * lik[t, path[t + 1]]
            if p == 0.0:
                break
        if p:
            total += p
            for t in range(steps):
                marg[t, path[t + 1]] += p
    return total, marg / total


def successors(pomdp, values, state, action):
    t = pomdp.transitions
    row = int(action) * pomdp.n_states + state
    lo, hi = t.row_ptr[row], t.row_ptr[row + 1]
    return {int(d): float(v) for d, v in zip(t.dst[lo:hi], values[lo:hi]) if v > 0}


def node_state(pomdp, name, heading):
    return 4 * list(pomdp.topomap.nodes).index(name) + int(heading)


def arrival_steps(pomdp, values, start, steps=40):
    """Distribution of the number of forward actions from state `start` to the first node,
    shape (steps,)."""
    belief = {start: 1.0}
    arrived = np.zeros(steps)
    for step in range(1, steps):
        nxt: dict[int, float] = {}
        for s, p in belief.items():
            for d, v in successors(pomdp, values, s, Action.FORWARD).items():
                if pomdp.locations.node[d // 4] >= 0:
                    arrived[step] += p * v
                else:
                    nxt[d] = nxt.get(d, 0.0) + p * v
        belief = nxt
    return arrived


def expected_size(topomap, bounds):
    """States and transitions by counting: 4 orientations per location, 4 outcomes per move."""
    states = 4 * len(topomap.nodes)
    moves = 0
    for name in topomap.corridors:
        b = bounds[topomap.group_of(name).name]
        cells = sum(length - 1 for length in b.lengths)
        states += 4 * cells
        moves += 2 * b.n_chains + 2 * cells + (2 if b.open_ended else 0)
    return states, 2 * 4 * states + 4 * moves


def expected_linear_size(topomap, bounds):
    """The same for the linear model: a corridor has lmax - 1 cells; towards `to` one move
    per cell below lmin - 1, leave and go on from there, and the last cell's exit (and
    loop); towards `from` a branch per length and a move per cell (and the loop)."""
    states = 4 * len(topomap.nodes)
    moves = 0
    for name in topomap.corridors:
        b = bounds[topomap.group_of(name).name]
        states += 4 * (b.lmax - 1)
        loop = 1 if b.open_ended else 0
        moves += (b.lmin - 1) + 2 * (b.lmax - b.lmin) + 1 + loop  # towards `to`
        moves += b.n_chains + (b.lmax - 1) + loop  # towards `from`
    return states, 2 * 4 * states + 4 * moves


def readme_queries(after: str) -> list[str]:
    """The SQL statements of the README's first ```sql block after the heading `after`."""
    text = (ROOT / "README.md").read_text()
    block = re.search(r"```sql\n(.*?)```", text[text.index(after):], flags=re.S).group(1)
    return [q.strip() for q in re.sub(r"--[^\n]*", "", block).split(";") if q.strip()]


NAMES = {"mcap": "run.mcap", "ros2": "run_ros2", "ros2db3": "run_db3", "ros1": "run.bag"}
STEP_NS = 50_000_000  # 20 Hz odometry
SONARS = (("sonar_left", 0.1, 0.2, math.pi / 2), ("sonar_front", 0.25, 0.0, 0.0), ("sonar_right", 0.1, -0.2, -math.pi / 2))


def write_recording(
    path: Path,
    fmt: str,
    *,
    sensor: str = "laser",
    steps: int = 100,
    beams: int = 91,
    distro: str | None = None,
    odometry: bool = True,
) -> Path:
    """A straight, slightly turning drive: odometry every step, a scan or the three sonars
    every 5th step (none for sensor "none"), mounts on /tf_static first. Deterministic, so
    every format holds the same."""
    with LogWriter(path, fmt, distro=distro) as log:
        mounts = [("base_link", "laser", 0.3, 0.0, 0.0)] + [("base_link", f, x, y, a) for f, x, y, a in SONARS]
        log.static_transforms(0, mounts)
        for i in range(steps):
            t_ns = 1_000_000_000 + i * STEP_NS
            if odometry:
                log.odometry(t_ns, 0.01 * i, 0.001 * i, 0.002 * i, 0.2, 0.04)
            if i % 5:
                continue
            if sensor == "none":
                continue
            if sensor == "laser":
                ranges = 1.0 + np.abs(np.sin(np.arange(beams) * 0.1 + i))
                ranges[::17] = np.inf
                log.laser_scan(t_ns, ranges, -math.pi / 2, math.pi / (beams - 1), 0.05, 8.0)
            else:
                for k, (frame, *_) in enumerate(SONARS):
                    log.sonar_range(t_ns, 0.5 + 0.1 * k + 0.001 * i, f"/{frame}", frame, 0.02, 4.0, 0.5)
    return path


def storage_file(path: Path) -> Path:
    """The file a power cut damages: the log itself, or a bag directory's storage file."""
    if path.is_file():
        return path
    return next(f for f in sorted(path.iterdir()) if f.suffix in (".mcap", ".db3"))


def cut(path: Path, fraction: float) -> None:
    target = storage_file(path)
    os.truncate(target, int(target.stat().st_size * fraction))


SPUR_TRUTH = {"ab": 4, "bc": 5, "cd": 3, "bs": 3}
"""The true lengths of `SPUR_BUILDING`."""
SPUR_BUILDING = {
    "name": "test",
    "nodes": {"A": {}, "B": {"openings": ["N"]}, "C": {}, "D": {"openings": ["E"]}, "S": {}},
    "corridors": {
        "ab": {"from": "A", "to": "B", "heading": "E"},
        "bc": {"from": "B", "to": "C", "heading": "E"},
        "cd": {"from": "C", "to": "D", "heading": "N"},
        "bs": {"from": "B", "to": "S", "heading": "S"},
    },
}
"""A - ab - B - bc - C, a spur bs south of B to S, cd north of C to D; doors north of B,
east of D: the map check's small building."""
