"""Hostile inputs (issue 14), through the real CLI: nothing hangs, nothing exceeds its budget,
nothing damaged passes in silence.

    python -m stages.hostile [--only NAME ...] [--timeout-s 300] [--workdir DIR]

Each case builds its input in a temporary directory (logs with the project's writer, copied
from a simulated hallway log with one kind of damage; an alias bomb; a FIFO in a fleet; a
map of 5,000 corridors ...), runs one `growbw` command on it in a child process and prints
its exit status, peak memory (the child's own maximum resident set, from wait4), time and
whether it warned. A case passes when the child ends within its timeout and `--memory-mb`
(the default budget, 2048 MiB), and a damaged input either is refused (exit 2, one line
naming the file) or is learned from with a warning; the undamaged control exits 0.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from pipeline.logs.reader import LaserScanRecord, OdometrySample, StaticTransforms, open_log
from pipeline.logs.writer import LogWriter

__all__ = ["CASES", "Case", "Outcome", "run_case", "app"]

ROOT = Path(__file__).resolve().parents[1]
HALLWAY = ROOT / "examples" / "hallway"
BUDGET_MB = 2048
"""The default --memory-mb: what no child may exceed (its whole resident set, not only the learner's)."""

Odometry = Callable[[int, OdometrySample], OdometrySample]
Scan = Callable[[int, LaserScanRecord], LaserScanRecord]
Stamp = Callable[[int, int], int]


@dataclass(frozen=True)
class Outcome:
    """What one child did."""

    name: str
    status: int | None
    """Exit status; None when it was killed at its timeout."""
    peak_mb: float
    seconds: float
    warned: bool
    damaged: bool
    last_line: str
    problem: str | None = None

    @property
    def ok(self) -> bool:
        """Ended in time, within the budget; damaged: refused (2) or warned; clean: 0."""
        if self.status is None or self.peak_mb > BUDGET_MB or self.problem:
            return False
        if self.damaged:
            return self.status == 2 or (self.status == 0 and self.warned)
        return self.status == 0


@dataclass(frozen=True)
class Case:
    """An input and the command that reads it: `build(workdir)` returns the growbw arguments."""

    name: str
    what: str
    build: Callable[[Path], list[str]]
    damaged: bool = True
    check: Callable[[Path], str | None] | None = None
    """What must hold of `workdir` after the command, if anything: the problem, or None."""
    expect: str | None = None
    """What the output must say (the refusal's reason), if anything."""


# --------------------------------------------------------------------------- inputs


def _clean_log(workdir: Path) -> Path:
    """A simulated drive through the hallway example (made once per working directory)."""
    log = workdir / "clean.mcap"
    if not log.exists():
        _growbw(
            ["simulate", "--map", str(HALLWAY / "map.yaml"), "--truth", str(HALLWAY / "truth.csv"),
             "--out", str(log), "--seed", "1"], workdir,
        )
    return log


def _growbw(args: list[str], cwd: Path) -> None:
    subprocess.run([sys.executable, "-m", "stages.cli", *args], cwd=cwd, env=_env(), check=True,
                   capture_output=True, timeout=600)


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}


def damaged_copy(
    source: Path, target: Path, *, odometry: Odometry | None = None, scan: Scan | None = None,
    stamp: Stamp | None = None,
) -> Path:
    """`source` written again message by message, `odometry(i, sample)` and `scan(i, record)`
    changing the i-th of each kind, `stamp(i, t_ns)` the header stamp of the i-th message."""
    counts = {"odometry": 0, "scan": 0, "any": 0}
    with open_log(source) as log, LogWriter(target, "mcap") as out:
        for topic, t_ns, record in log.messages():
            stamp_ns = stamp(counts["any"], t_ns) if stamp else t_ns
            counts["any"] += 1
            if isinstance(record, OdometrySample):
                o = odometry(counts["odometry"], record) if odometry else record
                counts["odometry"] += 1
                out.odometry(t_ns, o.x_m, o.y_m, o.yaw_rad, o.vx_mps, o.wz_radps, topic, o.frame_id,
                             o.child_frame_id, stamp_ns=stamp_ns)
            elif isinstance(record, LaserScanRecord):
                s = scan(counts["scan"], record) if scan else record
                counts["scan"] += 1
                out.laser_scan(t_ns, s.ranges_m, s.angle_min_rad, s.angle_increment_rad, s.range_min_m,
                               s.range_max_m, topic, s.frame_id, stamp_ns=stamp_ns)
            elif isinstance(record, StaticTransforms):
                transforms = [(t.parent_frame, t.child_frame, t.x_m, t.y_m, t.yaw_rad) for t in record.transforms]
                out.static_transforms(t_ns, transforms, topic)
    return target


def _learn(log: Path, workdir: Path, *extra: str, map_path: Path | None = None) -> list[str]:
    out = workdir / f"run-{log.stem}"
    return ["learn", str(log), "--map", str(map_path or HALLWAY / "map.yaml"), "--out", str(out),
            "--catalog", str(workdir / "catalog.duckdb"), *extra]


def _learn_damaged(name: str, **damage: Callable) -> Callable[[Path], list[str]]:
    def build(workdir: Path) -> list[str]:
        return _learn(damaged_copy(_clean_log(workdir), workdir / f"{name}.mcap", **damage), workdir)

    return build


def _every_scan(**fields: object) -> Scan:
    return lambda i, r: replace(r, **fields)  # type: ignore[arg-type]


def _alias_bomb(workdir: Path) -> list[str]:
    lines = ['l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    lines += [f"l{k}: &l{k} [{', '.join([f'*l{k - 1}'] * 9)}]" for k in range(1, 10)]
    bomb = workdir / "bomb.yaml"
    bomb.write_text("\n".join(lines) + "\nname: bomb\nnodes: {J1: {}}\ncorridors: {}\n")
    return _learn(workdir / "unread.mcap", workdir, map_path=bomb)  # the map is refused first


def _fifo_log(workdir: Path) -> list[str]:
    fifo = workdir / "fifo.mcap"
    if not fifo.exists():
        os.mkfifo(fifo)
    return _learn(fifo, workdir)


def _fifo_in_fleet(workdir: Path) -> list[str]:
    fleet = workdir / "fleet"
    night = fleet / "r1" / "2026-01-01"
    night.mkdir(parents=True, exist_ok=True)
    shutil.copy(_clean_log(workdir), night / "run.mcap")
    if not (night / "stuck.mcap").exists():
        os.mkfifo(night / "stuck.mcap")
    shutil.copy(HALLWAY / "map.yaml", fleet / "map.yaml")
    return ["nightly", str(fleet), "--site", "hostile", "--local", "--out", str(workdir / "nightly"),
            "--catalog", str(workdir / "fleet.duckdb")]


def _wide_scans(workdir: Path) -> list[str]:
    """80 scans of 200,000 beams: a 64 MB log."""
    log = workdir / "wide.mcap"
    with LogWriter(log, "mcap") as out:
        for i in range(400):
            t_ns = 1_000_000_000 + i * 50_000_000
            out.odometry(t_ns, 0.01 * i, 0.0, 0.0, 0.2, 0.0)
            if i % 5 == 0:
                ranges = 1.0 + 0.5 * np.abs(np.sin(np.arange(200_000) * 1e-4))
                out.laser_scan(t_ns, ranges, -math.pi / 2, math.pi / 200_000, 0.05, 8.0)
    return _learn(log, workdir)


def _big_map(workdir: Path) -> list[str]:
    from pipeline.sim.buildings import grid_building  # noqa: PLC0415 - only this case needs the simulator

    building = grid_building(5000, np.random.default_rng(1), sketch_error=0.15)
    path = workdir / "big.json"
    path.write_text(json.dumps(building.spec))
    return _learn(workdir / "unread.mcap", workdir, map_path=path)  # refused before any log is read


def _bad_chunk(workdir: Path) -> list[str]:
    from mcap.reader import SeekingReader  # noqa: PLC0415

    log = _clean_log(workdir)
    with log.open("rb") as f:
        chunks = sorted(SeekingReader(f).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)  # type: ignore[union-attr]
    bad = chunks[len(chunks) // 2]
    data = bytearray(log.read_bytes())
    at = bad.chunk_start_offset + 1 + 8 + 8 * 3 + 4 + 4 + len(bad.compression)  # the records length
    data[at : at + 8] = (100 << 20).to_bytes(8, "little")
    damaged = workdir / "bad-chunk.mcap"
    damaged.write_bytes(bytes(data))
    return _learn(damaged, workdir)


def _killed_ingest(workdir: Path) -> list[str]:
    """What a kill -9 leaves (a temporary directory with half a table) before the next learn."""
    args = _learn(_clean_log(workdir), workdir)
    leftover = Path(args[args.index("--out") + 1]) / "logs" / ".ingest-killed.tmp"
    leftover.mkdir(parents=True, exist_ok=True)
    (leftover / "odometry.parquet").write_bytes(b"PAR1 half a table")
    (leftover / ".in-use").touch()
    return args


def _no_leftovers(workdir: Path) -> str | None:
    left = sorted(workdir.glob("run-*/logs/.ingest-*.tmp"))
    return f"left behind: {', '.join(p.name for p in left)}" if left else None


def _jump(i: int, r: OdometrySample) -> OdometrySample:
    return replace(r, x_m=r.x_m + 1e9) if i >= 200 else r


CASES: tuple[Case, ...] = (
    Case("clean", "the simulated hallway log, undamaged (the control)", lambda w: _learn(_clean_log(w), w), damaged=False),
    Case("no-beams", "every scan without beams", _learn_damaged("no-beams", scan=_every_scan(ranges_m=np.zeros(0, np.float32)))),
    Case("range-limits", "every scan with range_min > range_max", _learn_damaged("range-limits", scan=_every_scan(range_min_m=9.0, range_max_m=8.0))),
    Case("angle-zero", "every scan with angle_increment 0", _learn_damaged("angle-zero", scan=_every_scan(angle_increment_rad=0.0))),
    Case("all-nan", "every beam NaN", _learn_damaged("all-nan", scan=lambda i, r: replace(r, ranges_m=np.full_like(r.ranges_m, np.nan)))),
    Case("all-inf", "every beam inf", _learn_damaged("all-inf", scan=lambda i, r: replace(r, ranges_m=np.full_like(r.ranges_m, np.inf)))),
    Case("negative", "every beam negative", _learn_damaged("negative", scan=lambda i, r: replace(r, ranges_m=-np.abs(r.ranges_m)))),
    Case("half-broken", "every other scan without beams", _learn_damaged("half-broken", scan=lambda i, r: replace(r, ranges_m=np.zeros(0, np.float32)) if i % 2 else r)),
    Case("stamps-equal", "every header stamp the same", _learn_damaged("stamps-equal", stamp=lambda i, t: 1_000_000_000)),
    Case("stamps-backwards", "header stamps running backwards", _learn_damaged("stamps-backwards", stamp=lambda i, t: 3_400_000_000 * 10**9 - t)),
    Case("odometry-inf", "inf in odometry positions (every 50th)", _learn_damaged("odometry-inf", odometry=lambda i, r: replace(r, x_m=math.inf) if i % 50 == 7 else r)),
    Case("odometry-nan", "NaN odometry positions (every 50th)", _learn_damaged("odometry-nan", odometry=lambda i, r: replace(r, y_m=math.nan) if i % 50 == 7 else r)),
    Case("quaternion-nan", "NaN quaternions (every 50th)", _learn_damaged("quaternion-nan", odometry=lambda i, r: replace(r, yaw_rad=math.nan) if i % 50 == 7 else r)),
    Case("jump-1e9", "odometry that jumps 10^9 m and stays there", _learn_damaged("jump-1e9", odometry=_jump)),
    Case("fifo-log", "a FIFO named like a log", _fifo_log, expect="a FIFO"),
    Case("fifo-fleet", "a FIFO among a fleet night's logs (nightly)", _fifo_in_fleet, expect="a FIFO"),
    Case("alias-bomb", "a 12-line YAML alias bomb as --map", _alias_bomb, expect="alias bomb"),
    Case("wide-scans", "80 scans of 200,000 beams (64 MB)", _wide_scans, damaged=False),
    Case("big-map", "a map of 5,000 corridors with sketches", _big_map, expect="its model would have"),
    Case("bad-chunk", "one MCAP chunk with a records length of 100 MB", _bad_chunk),
    Case("killed-ingest", "a killed ingest's temporary left in logs/ before learning", _killed_ingest, damaged=False, check=_no_leftovers),
    Case("memory-1", "--memory-mb 1: refused before any log is read", lambda w: _learn(w / "unread.mcap", w, "--memory-mb", "1"), expect="more than --memory-mb 1"),
    Case("memory-10", "--memory-mb 10 on the hallway log (its first model fits; the grown one may not)", lambda w: _learn(_clean_log(w), w, "--memory-mb", "10"), damaged=False),
)


# --------------------------------------------------------------------------- running


def run_case(case: Case, workdir: Path, timeout_s: float = 300.0) -> Outcome:
    """Build the case's input in `workdir` and run its command in a child: the outcome."""
    workdir.mkdir(parents=True, exist_ok=True)
    args = case.build(workdir)
    started = time.perf_counter()
    child = subprocess.Popen(
        [sys.executable, "-m", "stages.cli", *args], cwd=workdir, env=_env(),
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True,
    )
    status, rusage = _wait(child, timeout_s)
    seconds = time.perf_counter() - started
    output = child.stdout.read().decode(errors="replace") if child.stdout else ""
    lines = [line for line in output.splitlines() if line.strip()]
    warned = any("warning" in line.lower() for line in lines)
    problem = case.check(workdir) if case.check is not None else None
    if problem is None and case.expect is not None and case.expect not in output:
        problem = f"does not say {case.expect!r}"
    last = problem or (lines[-1] if lines else "")
    return Outcome(case.name, status, rusage.ru_maxrss / 1024, seconds, warned, case.damaged, last, problem)


def _wait(child: subprocess.Popen, timeout_s: float) -> tuple[int | None, os.struct_rusage]:  # type: ignore[name-defined]
    """The child's exit status and its own resource use (wait4: its peak, not the others');
    killed (its whole session) at the timeout, status None."""
    deadline = time.monotonic() + timeout_s
    while True:
        pid, raw, rusage = os.wait4(child.pid, os.WNOHANG)
        if pid:
            child.returncode = os.waitstatus_to_exitcode(raw)
            return child.returncode, rusage
        if time.monotonic() > deadline:
            os.killpg(child.pid, signal.SIGKILL)
            _, raw, rusage = os.wait4(child.pid, 0)
            child.returncode = -9
            return None, rusage
        time.sleep(0.05)


def format_outcome(o: Outcome) -> str:
    status = "timeout" if o.status is None else str(o.status)
    return (f"{o.name:<17} {status:>7} {o.peak_mb:>8.0f} MB {o.seconds:>7.1f} s  "
            f"{'yes' if o.warned else 'no':<4} {'PASS' if o.ok else 'FAIL'}  {o.last_line[:110]}")


app = typer.Typer(add_completion=False, pretty_exceptions_show_locals=False, rich_markup_mode=None)


@app.command()
def main(
    only: Annotated[list[str] | None, typer.Option("--only", help="run only these cases")] = None,
    timeout_s: Annotated[float, typer.Option("--timeout-s", min=1.0, help="kill a child after this long")] = 300.0,
    workdir: Annotated[Path | None, typer.Option(help="keep the inputs and outputs here (default: a temporary directory)")] = None,
) -> None:
    """Run the hostile inputs of issue 14 through the CLI; exit 1 if any case fails."""
    unknown = set(only or ()) - {c.name for c in CASES}
    if unknown:
        raise typer.BadParameter(f"unknown case(s) {', '.join(sorted(unknown))}; one of {', '.join(c.name for c in CASES)}")
    root = workdir or Path(tempfile.mkdtemp(prefix="growbw-hostile-"))
    shared = root / "shared"
    shared.mkdir(parents=True, exist_ok=True)
    _clean_log(shared)
    typer.echo(f"{'case':<17} {'exit':>7} {'peak':>11} {'time':>9}  warn verdict  last line")
    failed = 0
    try:
        for case in [c for c in CASES if not only or c.name in only]:
            case_dir = root / case.name
            case_dir.mkdir(parents=True, exist_ok=True)
            shutil.copy(shared / "clean.mcap", case_dir / "clean.mcap")
            outcome = run_case(case, case_dir, timeout_s)
            failed += not outcome.ok
            typer.echo(format_outcome(outcome))
    finally:
        if workdir is None:
            shutil.rmtree(root, ignore_errors=True)
    typer.echo(f"{len(only or CASES) - failed} of {len(only or CASES)} cases pass (budget {BUDGET_MB} MiB, timeout {timeout_s:g} s)")
    if failed:
        raise typer.Exit(code=1)


if __name__ == "__main__":
    app()
