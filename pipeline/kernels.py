"""Compiled inner loops of forward-backward over sparse, action-indexed transitions.

All matrices are one CSR over rows `action * S + state` (see `pipeline.pomdp.Transitions`),
successor indices unsigned so that numba emits no negative-index wraparound checks.
Observation likelihoods come as a small table per step, `combo_lik[t, combo]`, gathered
through each state's true-class triple `combo[s]`, so no (T, S) likelihood array is built.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["forward_pass", "backward_pass"]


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
    """Scaled forward messages.

    actions: shape (T,); combo_lik: shape (T, C); combo: shape (S,); initial: shape (S,).
    Writes alpha: shape (T, S), each row the filtered belief after step t, and scale: shape
    (T,), the predictive probability of step t's reports. Returns -1, or the first step
    whose reports no state can explain (then alpha and scale are valid before it).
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
def backward_pass(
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
    xi: np.ndarray,
    gamma_combo: np.ndarray,
    gamma: np.ndarray,
) -> None:
    """Scaled backward messages, fused with the expected counts of one trace.

    Adds to xi: shape (nnz,), the expected number of times each transition was taken, and
    to gamma_combo: shape (T, C), the posterior mass of each class triple per step. When
    gamma has shape (T, S) it receives the smoothed posteriors; pass shape (0, 0) to skip.
    """
    n_steps = actions.shape[0]
    keep_gamma = gamma.shape[0] == n_steps and n_steps > 0
    beta = np.ones(n_states)
    beta_prev = np.empty(n_states)
    weight = np.empty(n_states)
    for t in range(n_steps - 1, -1, -1):
        lik = combo_lik[t]
        alpha_t = alpha[t]
        gc = gamma_combo[t]
        inv = 1.0 / scale[t]
        for s in range(n_states):
            g = alpha_t[s] * beta[s]
            gc[combo[s]] += g
            if keep_gamma:
                gamma[t, s] = g
            weight[s] = lik[combo[s]] * beta[s] * inv
        prev_alpha = alpha[t - 1] if t > 0 else initial
        base = np.int64(actions[t]) * n_states
        for s in range(n_states):
            acc = 0.0
            a = prev_alpha[s]
            for j in range(row_ptr[base + s], row_ptr[base + s + 1]):
                x = val[j] * weight[dst[j]]
                acc += x
                xi[j] += a * x
            beta_prev[s] = acc
        beta, beta_prev = beta_prev, beta
