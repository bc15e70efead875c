"""The E-step's expected counts (what the M-step uses) against brute-force enumeration of
every path of transitions on tiny models, and one EM iteration against hmmlearn's."""

from __future__ import annotations

import numpy as np
import pytest
from hmmlearn.hmm import CategoricalHMM

from pipeline.learn.baum_welch import SufficientStats, expected_counts, model_m_step
from pipeline.learn.estep import EStepPlan, e_step
from pipeline.learn.inference import (
    ModelArrays,
    combo_classes,
    model_arrays,
    observation_table,
)
from pipeline.model.params import (
    N_ACTIONS,
    N_CLASSES,
    N_OUTCOMES,
    N_REPORTS,
    N_SENSORS,
    Action,
    LengthBounds,
    ModelParams,
    Priors,
)
from pipeline.model.pomdp import compile_pomdp
from pipeline.model.traces import NO_READING, Trace
from tests.helpers import random_params, tiny_map


def brute_force_counts(pomdp, params, trace, initial) -> dict[str, np.ndarray | float]:
    """Expected counts by summing over every path (s_-1, j_0, ..., j_T-1) of a start state
    and the transition taken at each step: per transition, per (sensor, true class,
    report), per tied length and per (action, outcome), each path weighted by its
    probability given the trace."""
    t = pomdp.transitions
    values = pomdp.transition_values(params)
    lik = observation_table(params.sensor, combo_classes(), trace.reports)[:, pomdp.combo]
    classes = combo_classes()[pomdp.combo]  # true class per state and sensor, shape (S, 3)
    n = pomdp.n_states
    out = {
        "xi": np.zeros(len(t.dst)),
        "sensor": np.zeros((N_SENSORS, N_CLASSES, N_REPORTS)),
        "lengths": np.zeros(pomdp.n_length_params),
        "actuator": np.zeros((N_ACTIONS, N_OUTCOMES)),
        "total": 0.0,
    }

    def walk(step: int, state: int, p: float, taken: list[int]) -> None:
        if step == len(trace):
            out["total"] += p
            for k, j in enumerate(taken):
                out["xi"][j] += p
                if t.length_index[j] >= 0:
                    out["lengths"][t.length_index[j]] += p
                out["actuator"].flat[t.actuator_index[j]] += p
                for sensor, report in enumerate(trace.reports[k]):
                    if report != NO_READING:
                        out["sensor"][sensor, classes[int(t.dst[j]), sensor], report] += p
            return
        row = int(trace.actions[step]) * n + state
        for j in range(t.row_ptr[row], t.row_ptr[row + 1]):
            q = p * values[j] * lik[step, t.dst[j]]
            if q > 0:
                walk(step + 1, int(t.dst[j]), q, [*taken, j])

    for s in range(n):
        if initial[s] > 0:
            walk(0, s, float(initial[s]), [])
    total = out.pop("total")
    return {"log_likelihood": float(np.log(total)), **{k: v / total for k, v in out.items()}}


CASES = [
    ("parallel", LengthBounds(1, 2, True)),
    ("parallel", LengthBounds(2, 3, False)),
    ("linear", LengthBounds(1, 3, True)),
]


@pytest.mark.parametrize("corridor_model,bounds", CASES)
@pytest.mark.parametrize("plan", [EStepPlan("memory"), EStepPlan("checkpoint", block=2)], ids=["memory", "checkpoint"])
def test_expected_counts_equal_brute_force(corridor_model, bounds, plan, rng):
    pomdp = compile_pomdp(tiny_map((2,)), {"c0": bounds}, q=0.3, corridor_model=corridor_model)
    params = random_params(pomdp, rng)
    steps = 4
    trace = Trace("t", rng.integers(0, 3, steps), rng.integers(-1, 5, (steps, 3)))
    initial = rng.dirichlet(np.ones(pomdp.n_states))
    want = brute_force_counts(pomdp, params, trace, initial)
    got = e_step(model_arrays(pomdp, params), [trace], plan, initial)
    assert got.log_likelihood == pytest.approx(want["log_likelihood"], rel=1e-10)
    assert got.steps == steps and got.dropped == 0
    np.testing.assert_allclose(got.xi, want["xi"], atol=1e-10)
    np.testing.assert_allclose(got.sensor, want["sensor"], atol=1e-10)
    pooled = expected_counts(pomdp, params, [trace], initial, plan)
    np.testing.assert_allclose(pooled.actuator, want["actuator"], atol=1e-10)
    if corridor_model == "parallel":  # linear corridors pool hazards, not branches
        np.testing.assert_allclose(pooled.lengths, want["lengths"], atol=1e-10)
    # every step takes one transition and one (action, outcome)
    assert got.xi.sum() == pytest.approx(steps) and pooled.actuator.sum() == pytest.approx(steps)


def test_counts_of_several_traces_add_up(rng):
    pomdp = compile_pomdp(tiny_map((1, 2)), {"c0": LengthBounds(1, 2), "c1": LengthBounds(1, 3)}, q=0.2)
    params = random_params(pomdp, rng)
    traces = [Trace(f"t{k}", rng.integers(0, 3, 3), rng.integers(-1, 5, (3, 3))) for k in range(2)]
    uniform = pomdp.uniform_belief()
    want = [brute_force_counts(pomdp, params, trace, uniform) for trace in traces]
    got = expected_counts(pomdp, params, traces)
    assert got.log_likelihood == pytest.approx(sum(w["log_likelihood"] for w in want), rel=1e-10)
    np.testing.assert_allclose(got.lengths, sum(w["lengths"] for w in want), atol=1e-10)
    np.testing.assert_allclose(got.sensor, sum(w["sensor"] for w in want), atol=1e-10)


def _plain_hmm(transmat: np.ndarray, emission: np.ndarray) -> ModelArrays:
    """A plain HMM as the kernels' model: state s has true class s for the front sensor
    (whose row of the sensor model is the emission matrix), the other sensors unread;
    every action moves by `transmat`."""
    n = len(transmat)
    dst = np.tile(np.arange(n, dtype=np.int32), n * N_ACTIONS)
    values = np.tile(transmat.ravel(), N_ACTIONS)
    row_ptr = np.arange(0, n * n * N_ACTIONS + 1, n, dtype=np.int64)
    sensor = np.full((N_SENSORS, N_CLASSES, N_REPORTS), 1.0 / N_REPORTS)
    sensor[0] = emission
    combo = (np.arange(n) * 9).astype(np.int64)  # classes (s, 0, 0)
    return ModelArrays(row_ptr, dst, values, n, combo, combo_classes().astype(np.int64), sensor)


def test_one_em_iteration_matches_hmmlearn(rng):
    """One EM iteration of a 3-state, 5-symbol HMM: the updated transition and emission
    matrices (and the log-likelihood) as hmmlearn's CategoricalHMM computes them."""
    n, steps = N_CLASSES, 400
    transmat = rng.dirichlet(np.ones(n) * 2, size=n)
    emission = rng.dirichlet(np.ones(N_REPORTS), size=n)
    before = np.full(n, 1.0 / n)
    symbols = rng.integers(0, N_REPORTS, steps)
    reports = np.full((steps, 3), NO_READING, dtype=np.int8)
    reports[:, 0] = symbols
    trace = Trace("hmm", np.zeros(steps, dtype=np.int8), reports)
    arrays = _plain_hmm(transmat, emission)
    counts = e_step(arrays, [trace], EStepPlan("memory"), before)

    # ours counts the move into the first state too (from the belief before it); hmmlearn
    # starts in the first state: take p(s_-1 = i, s_0 = j | trace) out of the counts
    xi = counts.xi.reshape(N_ACTIONS, n, n).sum(axis=0)
    start = before @ transmat
    first = smooth_first(arrays, trace, before)
    xi -= before[:, None] * transmat * (first / start)[None, :]
    ours_transmat = xi / xi.sum(axis=1, keepdims=True)
    stats = SufficientStats(np.zeros(0), counts.sensor, np.zeros((N_ACTIONS, N_OUTCOMES)))
    previous = ModelParams({}, arrays.sensor, np.full((N_ACTIONS, N_OUTCOMES), 1.0 / N_OUTCOMES))
    ours_emission = model_m_step(stats, Priors(), previous)[0][0]

    model = CategoricalHMM(n_components=n, n_features=N_REPORTS, n_iter=1, tol=0.0, init_params="",
                           params="te", implementation="scaling")
    model.startprob_, model.transmat_, model.emissionprob_ = start, transmat.copy(), emission.copy()
    theirs_ll = model.score(symbols[:, None])
    model.fit(symbols[:, None])
    assert counts.log_likelihood == pytest.approx(theirs_ll, rel=1e-10)
    np.testing.assert_allclose(ours_transmat, model.transmat_, atol=1e-10)
    np.testing.assert_allclose(ours_emission, model.emissionprob_, atol=1e-10)
    assert not np.allclose(model.transmat_, transmat, atol=1e-3)  # the iteration moved them


def smooth_first(arrays: ModelArrays, trace: Trace, before: np.ndarray) -> np.ndarray:
    """p(s_0 | trace) of a plain HMM by a dense forward-backward, shape (S,)."""
    n = arrays.n_states
    transmat = np.zeros((n, n))
    transmat[np.repeat(np.arange(n), n), arrays.dst[: n * n]] = arrays.values[: n * n]
    lik = observation_table(arrays.sensor, arrays.combo_classes, trace.reports)[:, arrays.combo]
    alpha = before @ transmat * lik[0]
    beta = np.ones(n)
    for t in range(len(trace) - 1, 0, -1):
        beta = transmat @ (lik[t] * beta)
        beta /= beta.sum()
    gamma = alpha * beta
    return gamma / gamma.sum()


def test_every_pass_leaves_out_the_same_unexplained_steps():
    """One rule (`resume_after`) for a step no state explains: the E-step in each exact mode,
    the filter, the Viterbi route and the step-by-step tracker leave out the same steps."""
    from pipeline.learn.inference import resume_after, unexplained_steps
    from pipeline.learn.localize import BeliefTracker, decoded, filtered
    from tests.helpers import EXACT, dead_end_trace

    pomdp, params, _, _ = dead_end_trace(5)
    params = ModelParams(params.lengths, params.sensor, EXACT)
    trace = Trace("room", [Action.FORWARD] * 12, np.full((12, 3), NO_READING))
    arrays = model_arrays(pomdp, params)
    dropped, _ = unexplained_steps(arrays, trace)
    assert dropped >= 2
    for plan in (EStepPlan("memory"), EStepPlan("checkpoint", block=3)):
        counts = e_step(arrays, [trace], plan)
        assert counts.dropped == dropped and counts.steps == len(trace) - dropped
    lost = filtered(pomdp, params, trace)["place"] < 0
    assert lost.sum() == dropped
    np.testing.assert_array_equal(decoded(pomdp, params, trace) < 0, lost)
    tracker = BeliefTracker(pomdp, params)
    np.testing.assert_array_equal([tracker.update(a, r).state < 0 for a, r in zip(trace.actions, trace.reports)], lost)
    step, belief = resume_after(4, pomdp.n_states)
    assert step == 5 and belief == pytest.approx(pomdp.uniform_belief())
