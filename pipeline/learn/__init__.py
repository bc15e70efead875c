"""Learning a map's distances, sensor and actuator models from traces, and using them.

What lives where, bottom up:

- `kernels`: the compiled forward, backward and Viterbi passes over the sparse POMDP.
- `inference`: pure inference over one trace (filter, smoother, log-likelihood) and the
  one rule for a step no state explains (`resume_after`).
- `estep`: the E-step over many long traces in bounded memory, on every core
  (in memory, checkpoints, windows; `plan_e_step` picks one for a budget).
- `em`: the one EM loop (`run_em`): E-step and M-step as hooks of a problem, one
  `ConvergenceMonitor`.
- `baum_welch`: the extended Baum-Welch as such a problem (tied counts, Dirichlet priors).
- `ranges`: GROW-BW's length ranges: start, growth, floors, regridding, starting models.
- `grow_bw`: GROW-BW's rounds over any EM problem (`grow_rounds`) and `learn`, the entry
  point for one set of traces (the fleet's learner plugs its own problem into the rounds).
- `localize`, `posteriors`: the learned model used: belief tracking, Viterbi routes,
  pruning, per-step posteriors.

The names below are imported on first use, so that `import pipeline.learn` stays cheap.
"""

from __future__ import annotations

from pipeline.lazy import lazy_exports


__all__ = [
    "BaumWelchProblem",
    "ConvergenceMonitor",
    "EMProblem",
    "EStepPlan",
    "LearnResult",
    "LearnSettings",
    "baum_welch",
    "decoded",
    "e_step",
    "expected_counts",
    "filtered",
    "grow_rounds",
    "learn",
    "plan_e_step",
    "resume_after",
    "run_em",
    "smooth",
]

_HOME = {
    "BaumWelchProblem": "baum_welch",
    "ConvergenceMonitor": "em",
    "EMProblem": "em",
    "EStepPlan": "estep",
    "LearnResult": "grow_bw",
    "LearnSettings": "grow_bw",
    "baum_welch": "baum_welch",
    "decoded": "localize",
    "e_step": "estep",
    "expected_counts": "baum_welch",
    "filtered": "localize",
    "grow_rounds": "grow_bw",
    "learn": "grow_bw",
    "plan_e_step": "estep",
    "resume_after": "inference",
    "run_em": "em",
    "smooth": "inference",
}

__getattr__, __dir__ = lazy_exports(__name__, _HOME)
