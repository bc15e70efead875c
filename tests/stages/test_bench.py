"""The bench harness on tiny problems: its floor kernel, its memory probe, its figures."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

from typer.testing import CliRunner

import stages.bench
import stages.bench.__main__ as bench_main
from stages.bench import BENCHMARKS, FULL, QUICK, BenchSizes, Check, Measurement, format_table, run_benchmarks
from stages.bench.baselines import bare_pass, random_sparse_hmm
from stages.bench.child import run_child
from stages.bench.estep_floor import estep_floor
from stages.bench.harness import HmmCase
from stages.bench.linear import linear_cost

TINY = BenchSizes(
    repeats=1,
    estep_steps=200,
    hmm_cases=(HmmCase(16, 300, 1.5),),
    linear_steps=(100, 300),
    linear_lmax=4,
    linear_window=100,
    base_coverage=1,
)


def _quiet(_: str) -> None:
    pass


def test_bare_pass_is_the_normalised_matrix_product(rng: np.random.Generator) -> None:
    hmm = random_sparse_hmm(9, 3, rng)
    actions = np.zeros(5, dtype=np.int8)
    start = np.full(9, 1 / 9)
    want = start.copy()
    for _ in actions:
        want = want @ hmm.dense()
        want /= want.sum()
    got = bare_pass(hmm.row_ptr, hmm.dst, hmm.values, 9, actions, start)
    np.testing.assert_allclose(got, want, rtol=1e-12)
    np.testing.assert_allclose(hmm.dense().sum(axis=1), 1.0)


def test_child_peak_rss_is_the_childs_own() -> None:
    """A child that holds 200 MiB peaks near 200 MiB, not at the size of this process."""
    ballast = np.ones(300 * 2**17)  # 300 MiB here must not show in the child
    run = run_child([sys.executable, "-c", "b = bytearray(200 * 2**20); b[::4096] = b'x' * len(b[::4096])"], Path.cwd())
    assert run.returncode == 0, run.stderr
    assert 200 <= run.peak_rss_mb < 200 + 100
    assert ballast.sum() > 0


def test_estep_floor_gives_a_sane_ratio() -> None:
    result = estep_floor(TINY, Path(), _quiet)
    ratio = result.checks[0]
    assert ratio.unit == "x" and 0.5 < ratio.value < 100 and ratio.passed is (ratio.value <= 4)
    assert result.figures["steps"] == 200 and result.figures["states"] > 7000
    assert "E-step / bare pass" in format_table([result])


def test_main_writes_json_and_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(stages.bench, "QUICK", TINY)
    out = tmp_path / "bench.json"
    r = CliRunner().invoke(bench_main.app, ["--quick", "--only", "linear", "--json", str(out)])
    assert r.exit_code == 0, r.output
    report = json.loads(out.read_text())
    assert report["quick"] and report["machine"]["cpu_count"] >= 1 and report["packages"]["numpy"]
    assert list(report["benchmarks"]) == ["linear"]
    linear = report["benchmarks"]["linear"]
    assert linear["error"] is None
    per_step = [c["value"] for c in linear["checks"][:-1]]
    spread = linear["checks"][-1]
    assert len(per_step) == len(TINY.linear_steps)
    assert spread["value"] == pytest.approx(max(per_step) / min(per_step), rel=1e-9)
    assert spread["verdict"] == ("PASS" if spread["value"] <= 1.2 else "FALL SHORT")
    assert "largest / smallest time per step" in r.output


def test_verdicts_follow_the_target() -> None:
    assert [Check("a", 1.0, "x", "<= 2x", ok).verdict for ok in (True, False, None)] == ["PASS", "FALL SHORT", "info"]
    assert Check("a", 1234.5, "x", "", None).shown() == "1234x"
    assert Check("a", 0.5, "%", "", None).shown() == "0.5 %"


def test_a_failing_benchmark_is_reported_and_the_others_run(tmp_path: Path) -> None:
    def broken(sizes: BenchSizes, workdir: Path, progress) -> Measurement:
        raise RuntimeError("no disk")

    def fine(sizes: BenchSizes, workdir: Path, progress) -> Measurement:
        return Measurement("fine", "a figure", [Check("ratio", 3.0, "x", "<= 2x", False)])

    heard: list[str] = []
    broken_m, fine_m = run_benchmarks({"broken": broken, "fine": fine}, TINY, tmp_path, heard.append)
    assert broken_m.error == "RuntimeError: no disk" and fine_m.error is None
    table = format_table([broken_m, fine_m])
    assert "ERROR: RuntimeError: no disk" in table and "FALL SHORT" in table
    assert len(heard) == 2


def test_registry_runs_every_benchmark_by_name() -> None:
    assert list(BENCHMARKS) == [
        "estep-floor", "hmmlearn", "memory", "grow-vs-bw", "ingest", "linear", "fleet",
        "discretise", "learn-day", "nightly-spread", "robust",
    ]
    assert BENCHMARKS["linear"] is linear_cost


def test_only_takes_several_names_and_refuses_unknown_ones(monkeypatch: pytest.MonkeyPatch) -> None:
    ran: list[str] = []

    def record(benchmarks, sizes, workdir, progress):
        ran.extend(benchmarks)
        return []

    monkeypatch.setattr(bench_main, "run_benchmarks", record)
    from stages.batchjob import spread_values

    args = spread_values(["--only", "linear", "memory", "--quick"], {"--only"})
    assert CliRunner().invoke(bench_main.app, args).exit_code == 0
    assert ran == ["memory", "linear"]  # the registry's order
    bad = CliRunner().invoke(bench_main.app, ["--only", "speed"])
    assert bad.exit_code == 2 and "no benchmark speed" in bad.output


def test_quick_sizes_are_smaller_than_full() -> None:
    assert max(QUICK.memory_steps) < max(FULL.memory_steps)
    assert QUICK.estep_steps < FULL.estep_steps and QUICK.paper_seeds < FULL.paper_seeds
