"""The bench harness on tiny problems: its floor kernel, its memory probe, its figures."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

import stages.bench
from stages.benchmarks import (
    QUICK,
    BenchSizes,
    HmmCase,
    bare_pass,
    estep_floor,
    format_table,
    random_sparse_hmm,
    run_child,
)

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
    result = estep_floor(TINY, _quiet)
    ratio = result.checks[0]
    assert ratio.unit == "x" and 0.5 < ratio.value < 100 and ratio.passed is (ratio.value <= 4)
    assert result.figures["steps"] == 200 and result.figures["states"] > 7000
    assert "E-step / bare pass" in format_table([result])


def test_main_writes_json_and_table(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(stages.bench, "QUICK", TINY)
    out = tmp_path / "bench.json"
    stages.bench.main(["--quick", "--only", "linear", "--json", str(out)])
    report = json.loads(out.read_text())
    assert report["quick"] and report["machine"]["cpu_count"] >= 1 and report["packages"]["numpy"]
    linear = report["benchmarks"]["linear"]
    assert linear["error"] is None
    spread = linear["checks"][-1]
    assert spread["value"] >= 1.0 and spread["verdict"] in ("PASS", "FALL SHORT")
    assert "largest / smallest time per step" in capsys.readouterr().out


def test_quick_sizes_are_smaller_than_full() -> None:
    full = BenchSizes()
    assert max(QUICK.memory_steps) < max(full.memory_steps)
    assert QUICK.estep_steps < full.estep_steps and QUICK.paper_seeds < full.paper_seeds
