"""Compiled inner loops of forward-backward over sparse, action-indexed transitions.

All matrices are one CSR over rows `action * S + state` (see `pipeline.model.pomdp.Transitions`),
successor indices unsigned so that numba emits no negative-index wraparound checks.
Observation likelihoods come as a small table per step, `combo_lik[t, combo]`, gathered
through each state's true-class triple `combo[s]`, so no (T, S) likelihood array is built.

Both passes work on a block of steps, so that a trace can be processed whole, in blocks
recomputed from checkpoints, or in overlapping windows: the forward pass starts from a
given belief, the backward pass from a given beta at the block's end, and expected counts
are added only for the steps [count_from, count_to) of the block. The kernels release the
GIL, so blocks of different traces or windows run on several cores from threads.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["backward_pass", "forward_log_likelihoods", "forward_pass", "viterbi_pass"]


@njit(cache=True, nogil=True, fastmath=False)
def forward_pass(
    row_ptr: np.ndarray,
    dst: np.ndarray,
    val: np.ndarray,
    n_states: int,
    actions: np.ndarray,
    combo_lik: np.ndarray,
    combo: np.ndarray,
    initial: np.ndarray,
    alpha: np.ndarray,
    scale: np.ndarray,
) -> int:
    """Scaled forward messages of a block.

    actions: shape (T,); combo_lik: shape (T, C); combo: shape (S,); initial: the belief
    before the block, shape (S,). Writes alpha: shape (T, S), the filtered belief after
    each step, and scale: shape (T,), the predictive probability of each step's reports.
    Returns -1, or the first step whose reports no state can explain (then alpha and
    scale are valid before it).
    """
    n_steps = actions.shape[0]
    prev = initial
    for t in range(n_steps):
        base = np.int64(actions[t]) * n_states
        cur = alpha[t]
        cur[:] = 0.0
        for s in range(n_states):
            p = prev[s]
            if p == 0.0:
                continue
            for j in range(row_ptr[base + s], row_ptr[base + s + 1]):
                cur[dst[j]] += p * val[j]
        lik = combo_lik[t]
        total = 0.0
        for s in range(n_states):
            v = cur[s] * lik[combo[s]]
            cur[s] = v
            total += v
        scale[t] = total
        if not total > 0.0:
            return t
        inv = 1.0 / total
        for s in range(n_states):
            cur[s] *= inv
        prev = cur
    return -1


@njit(cache=True, nogil=True, fastmath=False)
def forward_log_likelihoods(
    row_ptr: np.ndarray,
    dst: np.ndarray,
    val: np.ndarray,
    n_states: int,
    actions: np.ndarray,
    combo_lik: np.ndarray,
    combos: np.ndarray,
    belief: np.ndarray,
    drop: float,
    log_lik: np.ndarray,
) -> None:
    """The forward pass of K models that share their transitions and differ only in the
    states' true-class triples (openings added or removed), side by side in one sweep of
    the transitions: each transition is read once for all K.

    combos: shape (S, K); belief: the K beliefs before the block, shape (S, K),
    overwritten with those after it. Adds each step's log predictive probability to
    log_lik (shape (K,)); a step model k cannot explain costs it `drop` and leaves it
    unsure of the pose (a uniform belief), as `inference.resume_after`.
    """
    n_steps = actions.shape[0]
    n_models = combos.shape[1]
    cur = np.empty((n_states, n_models))
    total = np.empty(n_models)
    inv = np.empty(n_models)
    uniform = 1.0 / n_states
    for t in range(n_steps):
        base = np.int64(actions[t]) * n_states
        cur[:, :] = 0.0
        for s in range(n_states):
            row = belief[s]
            live = False
            for k in range(n_models):
                if row[k] != 0.0:
                    live = True
                    break
            if not live:
                continue
            for j in range(row_ptr[base + s], row_ptr[base + s + 1]):
                out = cur[dst[j]]
                v = val[j]
                for k in range(n_models):
                    out[k] += row[k] * v
        lik = combo_lik[t]
        total[:] = 0.0
        for s in range(n_states):
            out = cur[s]
            c = combos[s]
            for k in range(n_models):
                x = out[k] * lik[c[k]]
                out[k] = x
                total[k] += x
        for k in range(n_models):
            if total[k] > 0.0:
                log_lik[k] += np.log(total[k])
                inv[k] = 1.0 / total[k]
            else:
                log_lik[k] -= drop
                inv[k] = -1.0
        for s in range(n_states):
            out = cur[s]
            row = belief[s]
            for k in range(n_models):
                row[k] = out[k] * inv[k] if inv[k] > 0.0 else uniform
    return


@njit(cache=True, nogil=True, fastmath=False)
def backward_pass(
    row_ptr: np.ndarray,
    dst: np.ndarray,
    val: np.ndarray,
    n_states: int,
    actions: np.ndarray,
    combo_lik: np.ndarray,
    combo: np.ndarray,
    combo_classes: np.ndarray,
    reports: np.ndarray,
    before: np.ndarray,
    alpha: np.ndarray,
    scale: np.ndarray,
    beta: np.ndarray,
    count_from: int,
    count_to: int,
    xi: np.ndarray,
    sensor_counts: np.ndarray,
    gamma: np.ndarray,
) -> None:
    """Scaled backward messages of a block, fused with its expected counts.

    before: the filtered belief before the block's first step, shape (S,); beta: the
    backward message after the block's last step (ones at a trace's end), shape (S,),
    overwritten with the message before the first step. For the steps
    [count_from, count_to) adds to xi: shape (nnz,), the expected number of times each
    transition was taken, and to sensor_counts: shape (3, n_classes, n_reports), the
    expected (sensor, true class, report) counts (reports: shape (T, 3), -1 for no
    reading; combo_classes: shape (C, 3)). When gamma has shape (T, S) it receives the
    smoothed posteriors; pass shape (0, 0) to skip.
    """
    n_steps = actions.shape[0]
    n_combos = combo_lik.shape[1]
    keep_gamma = gamma.shape[0] == n_steps and n_steps > 0
    beta_prev = np.empty(n_states)
    weight = np.empty(n_states)
    per_combo = np.empty(n_combos)
    for t in range(n_steps - 1, -1, -1):
        lik = combo_lik[t]
        alpha_t = alpha[t]
        inv = 1.0 / scale[t]
        counting = count_from <= t < count_to
        per_combo[:] = 0.0
        for s in range(n_states):
            g = alpha_t[s] * beta[s]
            per_combo[combo[s]] += g
            if keep_gamma:
                gamma[t, s] = g
            weight[s] = lik[combo[s]] * beta[s] * inv
        if counting:
            for k in range(3):
                r = reports[t, k]
                if r < 0:
                    continue
                for c in range(n_combos):
                    sensor_counts[k, combo_classes[c, k], r] += per_combo[c]
        prev_alpha = alpha[t - 1] if t > 0 else before
        base = np.int64(actions[t]) * n_states
        for s in range(n_states):
            acc = 0.0
            a = prev_alpha[s]
            for j in range(row_ptr[base + s], row_ptr[base + s + 1]):
                x = val[j] * weight[dst[j]]
                acc += x
                if counting:
                    xi[j] += a * x
            beta_prev[s] = acc
        for s in range(n_states):
            beta[s] = beta_prev[s]


@njit(cache=True, nogil=True, fastmath=False)
def viterbi_pass(
    row_ptr: np.ndarray,
    dst: np.ndarray,
    log_val: np.ndarray,
    n_states: int,
    actions: np.ndarray,
    log_combo_lik: np.ndarray,
    combo: np.ndarray,
    delta: np.ndarray,
    backpointer: np.ndarray,
) -> int:
    """Max-product messages of a block, in logs, with backpointers.

    delta: shape (S,), the best log-probability of a path ending in each state before the
    block (-inf where none), overwritten with the one after it (shifted so its maximum is
    0); backpointer: shape (T, S), int32, the best predecessor of each state at each step
    (-1 where unreachable). Returns -1, or the first step no state can explain.
    """
    n_steps = actions.shape[0]
    new = np.empty(n_states)
    for t in range(n_steps):
        base = np.int64(actions[t]) * n_states
        new[:] = -np.inf
        bp = backpointer[t]
        bp[:] = -1
        for s in range(n_states):
            d = delta[s]
            if d == -np.inf:
                continue
            for j in range(row_ptr[base + s], row_ptr[base + s + 1]):
                cand = d + log_val[j]
                k = dst[j]
                if cand > new[k]:
                    new[k] = cand
                    bp[k] = s
        lik = log_combo_lik[t]
        best = -np.inf
        for s in range(n_states):
            v = new[s] + lik[combo[s]]
            new[s] = v
            if v > best:
                best = v
        if best == -np.inf:
            return t
        for s in range(n_states):
            delta[s] = new[s] - best
    return -1
