"""The map check's budget, counted in E-step work rather than in seconds.

A budget of wall-clock time made the check's answer depend on the machine's load: a run
checked twice, or beside another job, could score fewer edits and find something else.
Work is counted in forward transition-steps (a forward pass over S steps of a model with
T transitions costs T * S), from each model's size and the number of steps, so that the
same run is given the same edits to score on any machine, loaded or not, with any number
of cores; it is close to time on one core (about 1.4 ns a transition-step here).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TypeVar

from pipeline.check.evidence import map_threads

__all__ = [
    "EM_ITERATION_WORK",
    "FLOOR_WORK",
    "FRESH_ITERATION_WORK",
    "Work",
    "check_budget",
    "in_order",
    "learning_work",
]

_In = TypeVar("_In")
_Out = TypeVar("_Out")

EM_ITERATION_WORK = 3.0
"""Forward passes one Baum-Welch iteration costs (forward, backward and the counts)."""
FRESH_ITERATION_WORK = 4.0
"""Forward passes a GROW-BW iteration costs, its rounds' compiling included."""
FLOOR_WORK = 7e9
"""The least budget, forward transition-steps: about 5 s on two cores. A short log's
forward scores are cheap; a budget of its learning's second or two would cut the
shortlist before the right edit (a re-headed corridor on koenig96 went unscored)."""


def learning_work(transition_iterations: float, steps: int) -> float:
    """The E-step work of Baum-Welch over `steps` steps, forward transition-steps, from its
    rounds' transitions times their EM iterations, summed (`grow_bw.transition_iterations`)."""
    return EM_ITERATION_WORK * steps * float(transition_iterations)


def check_budget(learned_work: float | None) -> float | None:
    """The check's budget for a run whose learning did `learned_work` (None: not recorded,
    no budget): as much, at least `FLOOR_WORK`."""
    return None if learned_work is None else max(learned_work, FLOOR_WORK)


@dataclass
class Work:
    """The check's work so far against its budget (None: no budget), forward
    transition-steps."""

    budget: float | None
    done: float = 0.0

    def within(self, share: float) -> bool:
        """Whether the work done is still below `share` of the budget."""
        return self.budget is None or self.done < share * self.budget


def in_order(
    fn: Callable[[_In], _Out],
    items: Sequence[_In],
    workers: int,
    work: Work,
    cost: Callable[[_Out], float],
    may_start: Callable[[int], bool],
    kept: Callable[[int, _Out], None] | None = None,
) -> list[tuple[_In, _Out]]:
    """`fn` over `items` on `workers` threads, a wave at a time, with the results kept in
    order while `may_start(k)` holds for the k-th item, each one's `cost` counted (and
    `kept(k, result)` told) as it is kept: the decision for an item rests on the results
    of those before it alone, so that the same items are kept on any number of cores (a
    wave's results past the first refused item are dropped)."""
    out: list[tuple[_In, _Out]] = []
    for k in range(0, len(items), max(1, workers)):
        if not may_start(k):
            break
        wave = items[k : k + max(1, workers)]
        for j, (item, result) in enumerate(zip(wave, map_threads(fn, wave, workers), strict=True)):
            if j and not may_start(k + j):
                return out
            out.append((item, result))
            work.done += cost(result)
            if kept is not None:
                kept(k + j, result)
    return out
