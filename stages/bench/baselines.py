"""What the learner is measured against, written for the bench alone: the floor of a
forward pass (a bare compiled CSR matrix-vector loop) and a plain sparse HMM."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from pipeline.learn.inference import ModelArrays, combo_classes
from pipeline.model.params import N_CLASSES, N_REPORTS, N_SENSORS

__all__ = ["bare_pass", "SparseHmm", "random_sparse_hmm"]


@njit(cache=True, nogil=True)
def bare_pass(
    row_ptr: np.ndarray, dst: np.ndarray, val: np.ndarray, n_states: int, actions: np.ndarray,
    belief: np.ndarray,
) -> np.ndarray:
    """The floor of a forward pass: y = x @ T[action_t] step by step over the same CSR as
    the kernels (rows `action * S + state`), renormalised so nothing under- or overflows.

    actions: shape (T,); belief: shape (S,). Returns the belief after the last step.
    """
    cur = belief.copy()
    nxt = np.empty(n_states)
    for t in range(actions.shape[0]):
        base = np.int64(actions[t]) * n_states
        nxt[:] = 0.0
        for s in range(n_states):
            p = cur[s]
            for j in range(row_ptr[base + s], row_ptr[base + s + 1]):
                nxt[dst[j]] += p * val[j]
        total = 0.0
        for s in range(n_states):
            total += nxt[s]
        inv = 1.0 / total
        for s in range(n_states):
            nxt[s] *= inv
        cur, nxt = nxt, cur
    return cur


@dataclass(frozen=True)
class SparseHmm:
    """A plain HMM with sparse transitions and a categorical emission tied by state class.

    row_ptr: shape (S + 1,); dst: shape (nnz,), uint32; values: shape (nnz,);
    state_class: shape (S,); emission: p(symbol | class), shape (N_CLASSES, N_REPORTS).
    """

    row_ptr: np.ndarray
    dst: np.ndarray
    values: np.ndarray
    state_class: np.ndarray
    emission: np.ndarray

    @property
    def n_states(self) -> int:
        return len(self.state_class)

    def dense(self) -> np.ndarray:
        """The transition matrix, shape (S, S)."""
        out = np.zeros((self.n_states, self.n_states))
        rows = np.repeat(np.arange(self.n_states), np.diff(self.row_ptr))
        out[rows, self.dst] = self.values
        return out

    def arrays(self) -> ModelArrays:
        """As the kernels see it: one action, the front sensor reporting the symbol."""
        sensor = np.full((N_SENSORS, N_CLASSES, N_REPORTS), 1.0 / N_REPORTS)
        sensor[0] = self.emission
        return ModelArrays(
            self.row_ptr, self.dst, self.values, self.n_states,
            (self.state_class * 9).astype(np.uint8), combo_classes().astype(np.int64), sensor,
        )

    def sample(self, steps: int, rng: np.random.Generator) -> np.ndarray:
        """Symbols of `steps` steps from a uniformly drawn state before the first, shape (T,)."""
        state = int(rng.integers(self.n_states))
        cum = np.cumsum(self.emission, axis=1)
        out = np.empty(steps, dtype=np.int64)
        for t in range(steps):
            lo, hi = self.row_ptr[state], self.row_ptr[state + 1]
            k = min(int(np.searchsorted(np.cumsum(self.values[lo:hi]), rng.random())), hi - lo - 1)
            state = int(self.dst[lo + k])
            out[t] = min(int(np.searchsorted(cum[self.state_class[state]], rng.random())), N_REPORTS - 1)
        return out


def random_sparse_hmm(n_states: int, per_state: int, rng: np.random.Generator) -> SparseHmm:
    """`per_state` distinct random successors per state with Dirichlet(1) weights; each
    state one of N_CLASSES classes, each class a Dirichlet(1) emission over N_REPORTS symbols."""
    per_state = min(per_state, n_states)
    dst = np.concatenate([np.sort(rng.choice(n_states, per_state, replace=False)) for _ in range(n_states)])
    values = rng.dirichlet(np.ones(per_state), size=n_states).reshape(-1)
    return SparseHmm(
        np.arange(0, n_states * per_state + 1, per_state, dtype=np.int64),
        dst.astype(np.uint32),
        values,
        rng.integers(N_CLASSES, size=n_states),
        rng.dirichlet(np.ones(N_REPORTS), size=N_CLASSES),
    )
