"""Learning in a fresh process, and that process's own peak memory (for `memory`)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.learn.grow_bw import LearnSettings, learn
from pipeline.settings import Algorithm
from pipeline.model.topomap import load_map
from pipeline.model.traces import read_reports
from pipeline.results.learned import most_probable_length, peak_rss_mb
from stages.bench.harness import ROOT

__all__ = ["ChildRun", "run_child", "learn_child", "learn_in_child", "growbw_command"]


@dataclass(frozen=True)
class ChildRun:
    """A finished child process: exit code, output, and its peak resident memory (MiB)."""

    returncode: int
    stdout: str
    stderr: str
    peak_rss_mb: float
    seconds: float


_LAUNCHER = """
import os, sys
pid = os.fork()
if pid == 0:
    os.execv(sys.argv[2], sys.argv[2:])
_, status, usage = os.wait4(pid, 0)
with open(sys.argv[1], "w") as out:
    out.write(str(usage.ru_maxrss))
sys.exit(os.waitstatus_to_exitcode(status))
"""


def run_child(cmd: Sequence[str], cwd: Path) -> ChildRun:
    """Run a command (`cmd[0]` a path) to its end and take its peak RSS from the kernel.

    Linux starts a process's peak RSS at the size of the process that forked it, so the
    command is forked by a small launcher, not by this (large) process; the launcher
    reports the command's peak as wait4 gives it.
    """
    with tempfile.TemporaryDirectory() as tmp:
        rss = Path(tmp) / "maxrss"
        started = time.perf_counter()
        proc = subprocess.run(
            [sys.executable, "-c", _LAUNCHER, str(rss), *cmd], cwd=cwd, capture_output=True, text=True, check=False
        )
        seconds = time.perf_counter() - started
        peak = int(rss.read_text()) / 1024.0 if rss.exists() else math.nan
    return ChildRun(proc.returncode, proc.stdout, proc.stderr, peak, seconds)


_CHILD = "import sys; from stages.bench.child import learn_child; learn_child(sys.argv[1])"


def learn_child(spec_json: str) -> None:
    """In a fresh process: read a reports table and learn it as `growbw learn` does (no
    result tables written); print one JSON line: the peak RSS, plan, lengths and likelihood.

    spec: {"reports", "map", "iterations", "memory_mb", "e_step", "workers", "learn"}; with
    "learn": false it only reads the traces (the process's baseline).
    """
    spec = json.loads(spec_json)
    topomap = load_map(spec["map"])
    traces = [piece for log in read_reports(Path(spec["reports"])) for piece in log.usable_pieces()]
    row: dict[str, Any] = {"steps": sum(len(t) for t in traces)}
    if spec.get("learn", True):
        settings = LearnSettings(
            algorithm=Algorithm.BW, max_m=14, iterations=spec["iterations"], memory_mb=spec["memory_mb"],
            e_step=spec["e_step"], workers=spec.get("workers"),
        )
        result = learn(topomap, traces, settings)
        pomdp, plan = result.pomdp, result.rounds[-1].plan
        row.update(
            states=pomdp.n_states, mode=plan.mode, block=plan.block, workers=plan.workers,
            log_likelihood=result.log_likelihood, seconds=result.seconds, iterations=result.iterations,
            lengths={g: most_probable_length(p, pomdp.bounds[g], pomdp.q)[0] for g, p in result.params.lengths.items()},
        )
    row["vm_hwm_mb"] = peak_rss_mb()
    print(json.dumps(row))


def learn_in_child(reports: Path, map_path: Path, **spec: Any) -> dict[str, Any]:
    run = run_child(
        [sys.executable, "-c", _CHILD, json.dumps({"reports": str(reports), "map": str(map_path), **spec})], ROOT
    )
    if run.returncode != 0:
        last = (run.stderr.strip().splitlines() or ["no output"])[-1]
        msg = f"learning {reports.name} ({spec}) failed with exit status {run.returncode}: {last}"
        raise RuntimeError(msg)
    row = json.loads(run.stdout.strip().splitlines()[-1])
    row["child_peak_rss_mb"] = run.peak_rss_mb
    row["wall_s"] = run.seconds
    return row


def growbw_command() -> list[str]:
    """The `growbw` command of this interpreter's environment."""
    script = Path(sys.executable).with_name("growbw")
    return [str(script)] if script.exists() else [sys.executable, "-c", "from stages.cli import main; main()"]
