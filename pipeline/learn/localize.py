"""Use the learned model: where was the robot, and how sure was it (paper section 6).

- `BeliefTracker`: forward filtering one step at a time, as a robot does online: the
  belief over states after each action and its reports.
- `filtered` and `decoded`: over a whole log, the filtered belief's summary per step and
  the Viterbi route (the most probable sequence of states), both in bounded memory (the
  Viterbi pass keeps its messages at block starts and recomputes each block's
  backpointers on the way back).
- `prune_model`: the final POMDP without chains whose lengths have negligible
  probability, as section 6 suggests (smaller, for navigation).

Steps no state can explain end a stretch: filtering and decoding start again after them,
unsure of the pose (the one rule, `pipeline.learn.inference.resume_after`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from pipeline.learn.inference import forward_blocks, model_arrays, observation_table, resume_after, start_belief
from pipeline.learn.kernels import forward_pass, viterbi_pass
from pipeline.model.params import LengthBounds, ModelParams
from pipeline.model.pomdp import Pomdp, compile_pomdp
from pipeline.learn.posteriors import PlaceIndex, summarise
from pipeline.model.traces import Trace

__all__ = [
    "StepBelief",
    "BeliefTracker",
    "filtered",
    "decoded",
    "prune_model",
    "log_likelihood_per_step",
    "localization_table",
]


@dataclass(frozen=True)
class StepBelief:
    """The belief after one step: most probable place and state, how sure, entropy."""

    place: str
    kind: str
    probability: float
    state: int
    state_probability: float
    entropy_bits: float
    log_likelihood: float
    """log p(this step's reports | the reports before)."""


class BeliefTracker:
    """Forward filtering, step by step: `update(action, reports)` after every action."""

    def __init__(self, pomdp: Pomdp, params: ModelParams, initial: np.ndarray | None = None) -> None:
        self.pomdp = pomdp
        self.arrays = model_arrays(pomdp, params)
        self.index = PlaceIndex(pomdp)
        self.initial = start_belief(initial, pomdp.n_states)
        self.belief = self.initial.copy()
        self.steps = 0
        """Steps tracked so far."""

    def update(self, action: int, reports: np.ndarray) -> StepBelief:
        """Apply one action and its reports (shape (3,), -1 for no reading)."""
        a = self.arrays
        lik = observation_table(a.sensor, a.combo_classes, np.asarray(reports, dtype=np.int8).reshape(1, 3))
        out, scale = np.empty((1, a.n_states)), np.empty(1)
        failed = forward_pass(
            a.row_ptr, a.dst, a.values, a.n_states, np.array([action], dtype=np.int8),
            lik, a.combo, self.belief, out, scale,
        )
        self.steps += 1
        if failed >= 0:  # nothing explains it: start again, unsure
            self.belief = resume_after(self.steps - 1, a.n_states).belief
            return StepBelief("", "", 0.0, -1, 0.0, math.log2(a.n_states), -math.inf)
        self.belief = out[0]
        s = summarise(out, self.index)
        place = int(s["place"][0])
        return StepBelief(
            self.index.names[place], self.index.kinds[place], float(s["probability"][0]),
            int(s["state"][0]), float(s["state_probability"][0]), float(s["entropy_bits"][0]),
            float(np.log(scale[0])),
        )


def _block(trace: Trace) -> int:
    return max(64, int(math.ceil(math.sqrt(max(len(trace), 1)))))


def filtered(pomdp: Pomdp, params: ModelParams, trace: Trace) -> dict[str, np.ndarray]:
    """The filtered belief's summary at every step (what the robot knew then), shape (T,)
    each: place (-1: unexplained), probability, state, state_probability, entropy_bits,
    log_likelihood (of the step's reports given the earlier ones)."""
    arrays, index = model_arrays(pomdp, params), PlaceIndex(pomdp)
    n, size = len(trace), _block(trace)
    out = {
        "place": np.full(n, -1), "probability": np.full(n, np.nan), "state": np.full(n, -1),
        "state_probability": np.full(n, np.nan), "entropy_bits": np.full(n, np.nan),
        "log_likelihood": np.full(n, np.nan),
    }
    for t, alpha, scale, _ in forward_blocks(arrays, trace, size):
        if len(alpha):
            s = summarise(alpha, index)
            for key in ("place", "probability", "state", "state_probability", "entropy_bits"):
                out[key][t : t + len(alpha)] = s[key]
            out["log_likelihood"][t : t + len(alpha)] = np.log(scale)
    return out


def decoded(pomdp: Pomdp, params: ModelParams, trace: Trace, block: int | None = None) -> np.ndarray:
    """The Viterbi route: the most probable state at every step, shape (T,) (-1 where
    no state explains a step), in O((T / block + block) S) memory."""
    arrays = model_arrays(pomdp, params)
    n, size = len(trace), block or _block(trace)
    with np.errstate(divide="ignore"):
        log_val = np.log(arrays.values)

    def log_lik(a: int, z: int) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return np.log(observation_table(arrays.sensor, arrays.combo_classes, trace.reports[a:z]))

    route = np.full(n, -1, dtype=np.int64)
    start, belief = 0, start_belief(None, arrays.n_states)
    while start < n:
        stop = _decode_stretch(arrays, log_val, log_lik, trace, start, belief, size, route)
        start, belief = resume_after(stop, arrays.n_states)
    return route


def _decode_stretch(
    arrays, log_val: np.ndarray, log_lik, trace: Trace, start: int, belief: np.ndarray, size: int,
    route: np.ndarray,
) -> int:
    """Viterbi from `start` and `belief` up to the trace's end or the first step no state
    explains; fills `route` for the stretch and returns where it stopped."""
    n = len(trace)
    with np.errstate(divide="ignore"):
        delta = np.log(belief)
    checkpoints, edges = [delta.copy()], [start]
    bp = np.empty((size, arrays.n_states), dtype=np.int32)
    t, stop = start, n
    while t < n:
        b = min(size, n - t)
        failed = viterbi_pass(
            arrays.row_ptr, arrays.dst, log_val, arrays.n_states, trace.actions[t : t + b],
            log_lik(t, t + b), arrays.combo, delta, bp[:b],
        )
        if failed >= 0:
            stop = t + failed
            if failed:
                edges.append(stop)
            break
        t += b
        edges.append(t)
        checkpoints.append(delta.copy())
    if len(edges) < 2:
        return stop
    state = -1
    for k in range(len(edges) - 2, -1, -1):
        a, z = edges[k], edges[k + 1]
        d = checkpoints[k].copy()
        viterbi_pass(
            arrays.row_ptr, arrays.dst, log_val, arrays.n_states, trace.actions[a:z],
            log_lik(a, z), arrays.combo, d, bp[: z - a],
        )
        if state < 0:  # the last block: start from the best final state
            state = int(np.argmax(d))
        for step in range(z - a - 1, -1, -1):
            route[a + step] = state
            state = int(bp[step, state])
    return stop


def log_likelihood_per_step(pomdp: Pomdp, params: ModelParams, trace: Trace) -> float:
    """How probable the model makes a trace: mean log p(reports_t | earlier), explained steps."""
    ll = filtered(pomdp, params, trace)["log_likelihood"]
    return float(np.nanmean(ll)) if np.isfinite(ll).any() else -math.inf


def prune_model(
    pomdp: Pomdp, params: ModelParams, mass: float = 1e-3
) -> tuple[Pomdp, ModelParams]:
    """Drop the chains of each group's lowest and highest lengths while together they have
    less than `mass` of its probability; the rest of the distribution is renormalised.
    A range whose top was dropped is closed: stretching the new top's self-transition over
    lengths just ruled out would take probability from the lengths that stay."""
    bounds, lengths = {}, {}
    for group, b in pomdp.bounds.items():
        p = np.asarray(params.lengths[group], dtype=float)
        lo, hi = 0, len(p) - 1
        while lo < hi and p[: lo + 1].sum() < mass / 2:
            lo += 1
        while hi > lo and p[hi:].sum() < mass / 2:
            hi -= 1
        open_ended = b.open_ended and hi == len(p) - 1
        lmax = b.lmin + hi
        kept = p[lo : hi + 1]
        bounds[group] = LengthBounds(b.lmin + lo, lmax, open_ended)
        lengths[group] = kept / kept.sum()
    pruned = compile_pomdp(pomdp.topomap, bounds, q=pomdp.q, corridor_model=pomdp.corridor_model)
    return pruned, ModelParams(lengths, params.sensor, params.actuator)


def localization_table(pomdp: Pomdp, params: ModelParams, trace: Trace, run_id: str):
    """The `localization` table of one log: filtered belief and Viterbi route per step."""
    from pipeline.model.params import Action
    from pipeline.tables import make_table
    from pipeline.model.topomap import Heading

    index = PlaceIndex(pomdp)
    f = filtered(pomdp, params, trace)
    route = decoded(pomdp, params, trace)
    names = np.array([*index.names, None], dtype=object)
    kinds = np.array([*index.kinds, None], dtype=object)
    headings = np.array([h.name for h in Heading] + [None], dtype=object)
    actions = np.array([a.label for a in Action], dtype=object)

    def described(place: np.ndarray, state: np.ndarray, known: np.ndarray) -> dict[str, list]:
        safe_state = np.where(known, state, 0)
        position = index.position_m[safe_state]
        return {
            "kind": kinds[np.where(known, place, -1)].tolist(),
            "place": names[np.where(known, place, -1)].tolist(),
            "position_m": [float(p) if k and np.isfinite(p) else None for k, p in zip(known, position)],
            "heading": headings[np.where(known, index.heading[safe_state], -1)].tolist(),
        }

    on = f["place"] >= 0
    online = described(f["place"], f["state"], on)
    routed = route >= 0
    path = described(index.place[np.where(routed, route, 0)], route, routed)
    n = len(trace)
    columns = {
        "run_id": [run_id] * n, "log_id": [trace.name] * n, "step": list(range(n)),
        "t_ns": trace.t_ns.tolist(), "action": actions[trace.actions].tolist(),
        **{f"filter_{k}": v for k, v in online.items()},
        "filter_probability": [float(p) if k else None for k, p in zip(on, f["probability"])],
        "filter_entropy_bits": [float(e) if k else None for k, e in zip(on, f["entropy_bits"])],
        **{f"route_{k}": v for k, v in path.items()},
    }
    return make_table("localization", columns)
