"""Pure inference over one trace: filtering, smoothing and the trace's log-likelihood.

The model is a POMDP with a fixed action sequence, i.e. an HMM whose transition matrix at
step t is T[action_t]. The trace starts with a belief `initial` (uniform: the start pose is
unknown); step t applies action_t, then weighs by the likelihood of step t's reports.

A step that no state can explain (the robot did what the map does not allow, e.g. drove
into a room) has one rule everywhere, `resume_after`: it is left out, and the trace goes on
from the next step with the pose unknown again. Learning (`pipeline.learn.estep`),
filtering, decoding and the step-by-step tracker (`pipeline.learn.localize`) all follow it.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import NamedTuple

import numpy as np

from pipeline.errors import UnexplainedStep
from pipeline.learn.kernels import backward_pass, forward_pass
from pipeline.model.params import N_SENSORS, Action, ModelParams
from pipeline.model.pomdp import N_COMBOS, Pomdp
from pipeline.model.traces import NO_READING, Trace

__all__ = [
    "Posterior",
    "ModelArrays",
    "Resume",
    "uniform_belief",
    "start_belief",
    "resume_after",
    "model_arrays",
    "observation_table",
    "forward_filter",
    "smooth",
    "log_likelihood",
    "forward_blocks",
    "unexplained_steps",
]


class ModelArrays(NamedTuple):
    """The numbers the kernels need, computed once per parameter set."""

    row_ptr: np.ndarray
    dst: np.ndarray
    values: np.ndarray
    n_states: int
    combo: np.ndarray
    combo_classes: np.ndarray
    """True class per combo and sensor, shape (N_COMBOS, 3), int64."""
    sensor: np.ndarray


class Posterior(NamedTuple):
    """Result of smoothing one trace.

    filtered: p(state_t | reports up to t), shape (T, S).
    smoothed: p(state_t | the whole trace), shape (T, S).
    scale: p(reports_t | reports before t), shape (T,).
    """

    log_likelihood: float
    filtered: np.ndarray
    smoothed: np.ndarray
    scale: np.ndarray


def uniform_belief(n_states: int) -> np.ndarray:
    """The belief of a robot that does not know where it is: every state alike, shape (S,)."""
    return np.full(n_states, 1.0 / n_states)


def start_belief(initial: np.ndarray | None, n_states: int) -> np.ndarray:
    """The belief a trace starts from: `initial`, or uniform when None (pose unknown)."""
    return uniform_belief(n_states) if initial is None else np.ascontiguousarray(initial, dtype=float)


class Resume(NamedTuple):
    """Where a trace goes on after a step no state explains, and from which belief."""

    step: int
    belief: np.ndarray


def resume_after(failed: int, n_states: int) -> Resume:
    """The rule for a step no state can explain, `failed` (absolute): it is left out, and
    the trace goes on from the next step, unsure of the pose (a uniform belief)."""
    return Resume(failed + 1, uniform_belief(n_states))


def combo_classes() -> np.ndarray:
    """Class per sensor of each true-class triple, shape (N_COMBOS, 3)."""
    c = np.arange(N_COMBOS)
    return np.stack([c // 9, (c // 3) % 3, c % 3], axis=1)


def model_arrays(pomdp: Pomdp, params: ModelParams) -> ModelArrays:
    """What the kernels need for one parameter set."""
    t = pomdp.transitions
    return ModelArrays(
        row_ptr=t.row_ptr,
        dst=t.dst,
        values=pomdp.transition_values(params),
        n_states=pomdp.n_states,
        combo=pomdp.combo,
        combo_classes=combo_classes().astype(np.int64),
        sensor=np.asarray(params.sensor, dtype=float),
    )


def observation_table(sensor: np.ndarray, classes: np.ndarray, reports: np.ndarray) -> np.ndarray:
    """Likelihood of each step's reports for each class triple, shape (T, N_COMBOS).

    sensor: p(report | sensor, class), shape (3, n_classes, n_reports); classes: shape
    (N_COMBOS, 3); reports: shape (T, 3), NO_READING counting as no evidence.
    """
    lik = np.ones((len(reports), len(classes)))
    for k in range(N_SENSORS):
        r = reports[:, k].astype(np.int64)
        seen = r != NO_READING
        lik[seen] *= sensor[k][classes[:, k][None, :], r[seen][:, None]]
    return lik


def _run_forward(
    arrays: ModelArrays, trace: Trace, initial: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    start = start_belief(initial, arrays.n_states)
    combo_lik = observation_table(arrays.sensor, arrays.combo_classes, trace.reports)
    alpha = np.empty((len(trace), arrays.n_states))
    scale = np.empty(len(trace))
    failed = forward_pass(
        arrays.row_ptr,
        arrays.dst,
        arrays.values,
        arrays.n_states,
        trace.actions,
        combo_lik,
        arrays.combo,
        start,
        alpha,
        scale,
    )
    if failed >= 0:
        action = Action(int(trace.actions[failed])).label
        msg = (
            f"trace {trace.name}: step {failed} ({action}) cannot be explained by the model: "
            "no state is consistent with the reports up to it"
        )
        raise UnexplainedStep(msg, int(failed))
    return start, combo_lik, alpha, scale


def forward_filter(
    pomdp: Pomdp, params: ModelParams, trace: Trace, initial: np.ndarray | None = None
) -> tuple[np.ndarray, float]:
    """Filtered beliefs, shape (T, S), and the trace's log-likelihood."""
    _, _, alpha, scale = _run_forward(model_arrays(pomdp, params), trace, initial)
    return alpha, float(np.log(scale).sum())


def log_likelihood(
    pomdp: Pomdp, params: ModelParams, trace: Trace, initial: np.ndarray | None = None
) -> float:
    """log p(reports | actions, model) of one trace."""
    return forward_filter(pomdp, params, trace, initial)[1]


def smooth(
    pomdp: Pomdp, params: ModelParams, trace: Trace, initial: np.ndarray | None = None
) -> Posterior:
    """Forward-backward: filtered and smoothed state posteriors of one trace."""
    arrays = model_arrays(pomdp, params)
    start, combo_lik, alpha, scale = _run_forward(arrays, trace, initial)
    gamma = np.empty_like(alpha)
    backward_pass(
        arrays.row_ptr,
        arrays.dst,
        arrays.values,
        arrays.n_states,
        trace.actions,
        combo_lik,
        arrays.combo,
        arrays.combo_classes,
        trace.reports,
        start,
        alpha,
        scale,
        np.ones(arrays.n_states),
        0,
        0,
        np.zeros(len(arrays.dst)),
        np.zeros((N_SENSORS, arrays.sensor.shape[1], arrays.sensor.shape[2])),
        gamma,
    )
    return Posterior(float(np.log(scale).sum()), alpha, gamma, scale)


def forward_blocks(
    arrays: ModelArrays, trace: Trace, block: int = 1024
) -> Iterator[tuple[int, np.ndarray, np.ndarray, bool]]:
    """Filter a trace block by block in O(block S) memory, as Baum-Welch does: after a step
    that no state explains the pose is unknown again. Yields (t, alpha, scale, broken): the
    filtered beliefs and scales of the explained steps from t on (perhaps none), and whether
    the step after them is unexplained. The arrays are reused: read them before the next."""
    alpha, scale = np.empty((block, arrays.n_states)), np.empty(block)
    belief, t = uniform_belief(arrays.n_states), 0
    while t < len(trace):
        b = min(block, len(trace) - t)
        lik = observation_table(arrays.sensor, arrays.combo_classes, trace.reports[t : t + b])
        failed = forward_pass(
            arrays.row_ptr, arrays.dst, arrays.values, arrays.n_states,
            trace.actions[t : t + b], lik, arrays.combo, belief, alpha[:b], scale[:b],
        )
        good = b if failed < 0 else failed
        yield t, alpha[:good], scale[:good], failed >= 0
        if failed < 0:
            belief = alpha[b - 1].copy()
            t += b
        else:
            t, belief = resume_after(t + failed, arrays.n_states)


def unexplained_steps(arrays: ModelArrays, trace: Trace, block: int = 1024) -> tuple[int, int]:
    """Steps of a trace no state can explain, and the pieces the rest falls into."""
    dropped, pieces, in_piece = 0, 0, False
    for _, alpha, _, broken in forward_blocks(arrays, trace, block):
        if len(alpha) and not in_piece:
            pieces, in_piece = pieces + 1, True
        if broken:
            dropped, in_piece = dropped + 1, False
    return dropped, pieces
