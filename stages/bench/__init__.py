"""Benchmarks that report ratios measured in one run (`make bench`, `python -m stages.bench`).

| name          | what is compared                                                        |
|---------------|-------------------------------------------------------------------------|
| `estep-floor` | the real E-step against a bare compiled CSR matrix-vector pass          |
| `hmmlearn`    | one EM iteration against hmmlearn's dense `CategoricalHMM`              |
| `memory`      | peak RSS of learning in fresh processes as the log grows, under a budget |
| `grow-vs-bw`  | GROW-BW against extended Baum-Welch [2, 14] (the paper's Table 1)        |
| `ingest`      | `ingest_log` against merely deserialising the log with rosbags           |
| `linear`      | E-step time per step as the log grows 100-fold                           |
| `fleet`       | `growbw nightly` on 1 and 2 Dask workers; night 5's learning vs night 1's |
| `discretise`  | the compiled discretiser against its numpy reference, on a 2-hour log     |
| `learn-day`   | `growbw learn` of a 2-hour log against a bare AnyReader read of it        |
| `nightly-spread` | a night of 20 logs on 1 and 2 workers: ingest and discretise, and all  |
| `robust`      | the robust learner (several starts) against one GROW-BW run: time, memory |

A benchmark is a function `(sizes, workdir, progress) -> Measurement` in a module of its
own (`stages.bench.harness` has the types); add it to `BENCHMARKS` to run it.
"""

from __future__ import annotations

from stages.bench.day import discretise_vs_reference, learn_vs_anyreader, nightly_spread
from stages.bench.estep_floor import estep_floor
from stages.bench.fleet import fleet_nights
from stages.bench.grow_vs_bw import grow_vs_bw
from stages.bench.harness import (
    FULL,
    QUICK,
    Benchmark,
    BenchSizes,
    Check,
    Measurement,
    format_table,
    run_benchmarks,
)
from stages.bench.ingest import ingest_vs_anyreader
from stages.bench.linear import linear_cost
from stages.bench.memory import memory_peak
from stages.bench.robust import robust_vs_single
from stages.bench.vs_hmmlearn import hmmlearn_iteration

__all__ = [
    "BENCHMARKS",
    "Benchmark",
    "BenchSizes",
    "Check",
    "Measurement",
    "FULL",
    "QUICK",
    "run_benchmarks",
    "format_table",
]

BENCHMARKS: dict[str, Benchmark] = {
    "estep-floor": estep_floor,
    "hmmlearn": hmmlearn_iteration,
    "memory": memory_peak,
    "grow-vs-bw": grow_vs_bw,
    "ingest": ingest_vs_anyreader,
    "linear": linear_cost,
    "fleet": fleet_nights,
    "discretise": discretise_vs_reference,
    "learn-day": learn_vs_anyreader,
    "nightly-spread": nightly_spread,
    "robust": robust_vs_single,
}
"""Every benchmark by name, in the order `make bench` runs them."""
