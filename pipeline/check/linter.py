"""`check_map`: does a map fit the traces a run learned from, and where not?

1. Votes (`pipeline.check.votes`) under the run's learned model say where the logs point
   at the map: openings seen where it has walls, walls where it has openings, forward
   moves where it has no corridor, stretches off the map that leave and come back at one
   side of one node.
2. Each vote above a small count proposes edits (an opening added or removed, a dead-end
   corridor added, a corridor re-headed, a bound dropped); each edit is scored by the
   log-likelihood the edited map reaches in a few EM iterations from the learned model,
   against the map as it is given the same iterations (`pipeline.check.evidence`), in bits.
   A corridor's `sketch_m` is a prior, not structure: its evidence is the Bayes factor of
   the learned lengths under a uniform prior against under the sketch's.
3. A model learned against a map broken at one place may have folded the logs onto part
   of the map, leaving regions never visited, where neither votes nor warm-started
   scores see the break. Unless the strongest warm finding already makes the map fit,
   the edits in such a fold's region, nearest its edge first, are scored again with
   their maps learned afresh (`_fold_candidates`), as are the hard bounds the learned
   lengths press against where nothing folded.
4. Findings are the edits above the threshold, strongest first, one per place.
5. `map_mismatch`: the learned model explains the logs better than its definite building
   (one length per corridor, actions as reliable as the factory's) by more than it explains
   its own samples of that building so, by `MISMATCH_BITS` (`pipeline.check.fit`), with
   the map as it is and with the best single edit.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from pipeline.check.budget import EM_ITERATION_WORK, FRESH_ITERATION_WORK, Work, in_order, learning_work
from pipeline.check.edits import (
    AddOpening,
    AddSpur,
    DropSketch,
    MapEdit,
    RelaxBounds,
    RemoveCorridor,
    RemoveOpening,
    SetHeading,
    edited_map,
)
from pipeline.check.evidence import (
    BITS,
    Fit,
    carry_over,
    fit_map,
    forward_score,
    map_threads,
    side_class_combo,
    side_class_scores,
    with_side_classes,
)
from pipeline.check.findings import CheckResult, Finding
from pipeline.check.fit import DEFINITE_SPREAD_M, DefiniteTest, definite_test
from pipeline.check.thresholds import needs_bits
from pipeline.check.votes import Votes, collect_votes
from pipeline.errors import MapError
from pipeline.learn import grow_bw
from pipeline.learn.estep import default_workers
from pipeline.learn.inference import ModelArrays, model_arrays
from pipeline.model.params import (
    LengthBounds,
    ModelParams,
    Report,
    Sensor,
    SensorClass,
    factory_sensor_model,
)
from pipeline.model.pomdp import Pomdp, compile_pomdp
from pipeline.model.topomap import Heading, TopoMap
from pipeline.model.traces import Trace
from pipeline.settings import LearnSettings

__all__ = ["MISMATCH_BITS", "CheckSettings", "check_map"]

MISMATCH_BITS = 5.0
"""Evidence `map_mismatch` needs: what the logs gain from the learned model over its
definite building beyond its own samples' gain; at most 0.3 bits on correct maps (README)."""


@dataclass(frozen=True)
class CheckSettings:
    """iterations: EM iterations per scored map; max_candidates: edits scored at most;
    min_votes: expected count a vote needs to propose an edit."""

    threshold_bits: float | None = None
    """Evidence every finding needs, bits; None: each kind's calibrated threshold
    (`pipeline.check.thresholds`)."""
    iterations: int = 3
    max_candidates: int = 10
    min_votes: float = 1.0
    spur_nats: float = 3.0
    """Complexity of a new corridor (a length distribution more), nats."""
    budget_work: float | None = None
    """E-step work the check may do, forward transition-steps (`pipeline.check.budget`;
    `growbw learn` gives it its learning's, at least `FLOOR_WORK`): the shortlist
    forward-scores candidates, most voted first, until 60 % of it, EM scores the rest
    until 90 % (three always are; until 25 % where edits are to be learned afresh,
    which start until 90 %), then the fit test. None: no budget."""
    mismatch_bits: float = MISMATCH_BITS
    mismatch_samples: int = 6
    """Samples of the learned model's definite building the logs are compared with."""
    mismatch_edits: int = 3
    """The best single edits each of which must leave the mismatch standing."""
    fold_candidates: int = 24
    """Edits of a fold (or bounds pressed on) learned afresh at most (`_fold_candidates`)."""


@dataclass(frozen=True)
class _Candidate:
    kind: str
    place: str
    side: Heading | None
    edit: MapEdit
    votes: float
    detail: str
    sites: frozenset[tuple[str, str]]
    relaxed: dict[str, LengthBounds] | None = None
    complexity_nats: float = 0.0


def _fresh_name(existing: set[str], base: str) -> str:
    name, k = base, 2
    while name in existing:
        name, k = f"{base}{k}", k + 1
    return name


def _side_class(pomdp: Pomdp, node_index: int, side: int) -> int:
    return int(pomdp.locations.side_class[node_index, side])


def _structure_candidates(pomdp: Pomdp, votes: Votes, s: CheckSettings, everything: bool = False) -> list[_Candidate]:
    """The edits of the map's structure the votes propose (with `everything`, every single
    edit, ordered by its votes: a mislearned model may have put the robot elsewhere, so that
    no vote falls where the map is wrong)."""
    topomap = pomdp.topomap
    names = list(topomap.nodes)
    corridor_index = {name: k for k, name in enumerate(topomap.corridors)}
    taken = set(topomap.nodes) | set(topomap.corridors)
    least = -np.inf if everything else s.min_votes
    out: list[_Candidate] = []
    for i, node in enumerate(names):
        exits = topomap.exits(node)
        for side in Heading:
            cls = _side_class(pomdp, i, side)
            site = frozenset({(node, side.name)})
            opened, seen = votes.side_open[i, side], votes.side_seen[i, side]
            forward, back = votes.blocked_forward[i, side], votes.left_and_back[i, side]
            if cls == SensorClass.WALL:
                if opened >= least + 1 or back >= least:
                    out.append(_Candidate(
                        "missing_opening", node, side, AddOpening(node, side), opened + back + 0.01 * seen,
                        f"the side sensors reported an opening {opened:.1f} times in {seen:.1f} "
                        f"readings at {node} side {side.name}, where the map has a wall", site))
                if forward >= least or back >= least or opened >= least + 2:
                    spur_node = _fresh_name(taken, f"{node}{side.name}")
                    spur = _fresh_name(taken | {spur_node}, f"{node.lower()}{side.name.lower()}")
                    out.append(_Candidate(
                        "unmapped_passage", node, side, AddSpur(node, side, spur_node, spur),
                        forward + back + 0.5 * opened + 0.01 * seen,
                        f"the robot drove off {node} towards {side.name}, where the map has no "
                        f"corridor ({forward + back:.1f} times by the learned model)", site,
                        complexity_nats=s.spur_nats))
                    for heading, corridor in _reheadings(topomap, node, side):
                        c = topomap.corridors[corridor]
                        sites = frozenset({(c.start, heading.name), (c.end, heading.opposite.name),
                                           (c.start, c.heading.name), (c.end, c.heading.opposite.name)})
                        out.append(_Candidate(
                            "wrong_heading", corridor, heading, SetHeading(corridor, heading), forward + back,
                            f"the robot's turns enter {corridor} at {node} facing {side.name}, "
                            f"but the map has it leave {c.start} heading {c.heading.name}", sites))
                continue
            unused = cls == SensorClass.CORRIDOR and votes.corridor_steps[corridor_index[exits[side]]] < 1.0
            walled_in_logs = seen >= s.min_votes + 1 and opened <= 0.2 * seen
            if (cls == SensorClass.DOOR or unused) and (everything or walled_in_logs):
                edit: MapEdit = RemoveOpening(node, side) if cls == SensorClass.DOOR else RemoveCorridor(exits[side])
                out.append(_Candidate(
                    "extra_opening", node, side, edit, seen - opened,
                    f"every pass saw a wall at {node} side {side.name} ({seen:.1f} readings, "
                    f"{opened:.1f} of an opening), where the map has "
                    + ("an opening" if cls == SensorClass.DOOR else f"corridor {exits[side]}"), site))
    return out


def _reheadings(topomap: TopoMap, node: str, side: Heading) -> list[tuple[Heading, str]]:
    """Corridors at `node` that could leave it towards `side` instead, with the heading
    that makes them do so (from their `from` node)."""
    out = []
    for corridor in topomap.exits(node).values():
        c = topomap.corridors[corridor]
        heading = side if c.start == node else side.opposite
        if heading != c.heading:
            out.append((heading, corridor))
    return out


def _relaxed_bounds(pomdp: Pomdp, edit: RelaxBounds, settings: LearnSettings) -> dict[str, LengthBounds]:
    """The bounds a group gets with `edit`: a max_m dropped lets it grow 12 m past the
    old bound (open-ended); a min_m dropped lets it go down to the settings' min_m."""
    b = pomdp.bounds[pomdp.topomap.group_of(edit.corridor).name]
    if edit.key == "max_m":
        return {edit.corridor: LengthBounds(b.lmin, min(settings.cap_m, b.lmax + 12), open_ended=True)}
    return {edit.corridor: LengthBounds(settings.min_m, b.lmax, b.open_ended)}


def _holding(topomap: TopoMap, corridor: str, key: str) -> tuple[str, ...]:
    """The other corridors of `corridor`'s equal-length group with a `key` bound."""
    return tuple(
        name for name in topomap.group_of(corridor).corridors
        if name != corridor and getattr(topomap.corridors[name], key) is not None
    )


_PRESSED_VOTES = 100.0
"""The votes of a bound the learned lengths press against (p > 0.3 at it): more than
any structural edit's, so that it is forward-scored first in the shortlist."""


def _bound_candidates(fit: Fit, settings: LearnSettings) -> list[_Candidate]:
    """Once per length group and bound: a hard bound the learned lengths pile up against,
    or a hard max_m they stay below (a learner held below the true length may settle on a
    shorter one and explain the longer passes by stalls, so that nothing presses on the
    bound)."""
    out = []
    topomap, pomdp = fit.pomdp.topomap, fit.pomdp
    relaxed: set[tuple[str, str]] = set()  # an edit relaxes its whole group
    for name, c in topomap.corridors.items():
        group = topomap.group_of(name)
        b = pomdp.bounds[group.name]
        pmf = np.asarray(fit.params.lengths[group.name], dtype=float)
        if c.max_m is not None and not b.open_ended and b.lmax == c.max_m and (group.name, "max_m") not in relaxed:
            pressed = pmf[-1] > 0.3
            relaxed.add((group.name, "max_m"))
            edit = RelaxBounds(name, "max_m", _holding(topomap, name, "max_m"))
            out.append(_Candidate(
                "length_conflict", name, None, edit, (_PRESSED_VOTES if pressed else 0.0) + float(pmf[-1]),
                f"the learned length of {name} " + ("presses against" if pressed else "is held by")
                + f" its max_m {c.max_m} (p = {pmf[-1]:.2f} at the bound)",
                frozenset({(name, "max_m")}), relaxed=_relaxed_bounds(pomdp, edit, settings)))
        if (c.min_m is not None and b.lmin == c.min_m and pmf[0] > 0.3 and c.min_m > settings.min_m
                and (group.name, "min_m") not in relaxed):
            relaxed.add((group.name, "min_m"))
            edit = RelaxBounds(name, "min_m", _holding(topomap, name, "min_m"))
            out.append(_Candidate(
                "length_conflict", name, None, edit, _PRESSED_VOTES + float(pmf[0]),
                f"the learned length of {name} presses against its min_m {c.min_m} "
                f"(p = {pmf[0]:.2f} at the bound)", frozenset({(name, "min_m")}),
                relaxed=_relaxed_bounds(pomdp, edit, settings)))
    return out


def _sketch_findings(fit: Fit, settings: LearnSettings) -> list[Finding]:
    """A sketch_m the learned lengths contradict beyond its spread (20 %, at least 1 m):
    the likelihood ratio, in bits, of the traversals at the learned length against at the
    best length within the spread, each traversal of the group counting as one
    observation of its length with the learned distribution's spread."""
    out = []
    topomap, pomdp = fit.pomdp.topomap, fit.pomdp
    for group in topomap.groups:
        if group.sketch_m is None:
            continue
        b = pomdp.bounds[group.name]
        pmf = np.maximum(np.asarray(fit.params.lengths[group.name], dtype=float), 1e-4)
        n = min(fit.length_counts.get(group.name, 0.0) / 2.0, 50.0)  # both directions counted
        if n < 1.0:
            continue
        lengths = b.lengths
        spread = max(1.0, 0.2 * group.sketch_m)
        near = np.abs(lengths - group.sketch_m) <= spread
        if b.open_ended and group.sketch_m + spread >= b.lmax:
            near[-1] = True
        k = int(np.argmax(pmf))
        if near[k] or not near.any():
            continue
        bits = n * math.log2(pmf[k] / pmf[near].max())
        learned = int(lengths[k])
        for name in group.corridors:
            sketch = topomap.corridors[name].sketch_m
            if sketch is None:
                continue
            out.append(Finding(
                "length_conflict", name, None, bits,
                f"learned {learned} m (p = {pmf[k]:.2f}) from {n:.0f} traversal(s), sketched "
                f"{sketch:g} m: beyond its 20 % spread", DropSketch(name, learned).describe(),
                DropSketch(name, learned), frozenset({(name, "sketch_m")})))
    return out


def _score(
    candidate: _Candidate, base: Fit, traces: Sequence[Trace], settings: LearnSettings, s: CheckSettings
) -> tuple[Finding, Fit] | None:
    """The candidate's finding, its evidence from a few EM iterations of the edited map."""
    try:
        new_map = _candidate_map(base.pomdp.topomap, candidate.edit)
    except MapError:
        return None
    bounds, params = carry_over(base.pomdp, base.params, new_map, settings, candidate.relaxed)
    fit = fit_map(new_map, bounds, params, traces, settings, s.iterations)
    if isinstance(candidate.edit, AddSpur):
        group = new_map.group_of(candidate.edit.corridor).name
        if fit.length_counts.get(group, 0.0) < 0.5:  # never driven: an opening, not a passage
            return None
    return _finding(candidate, fit, base.score), fit


def _finding(candidate: _Candidate, fit: Fit, reference: float, how: str = "") -> Finding:
    """The candidate's finding: the edited map's fit against `reference` (nats), in bits,
    less the edit's complexity."""
    bits = (fit.score - reference - candidate.complexity_nats) * BITS
    return Finding(
        candidate.kind, candidate.place, candidate.side.name if candidate.side is not None else None,
        bits, candidate.detail + how, candidate.edit.describe(), candidate.edit, candidate.sites,
    )


def _fold_edge(topomap: TopoMap, corridor_steps: np.ndarray) -> dict[str, int]:
    """The nodes where corridors the learned model drove meet corridors it never drove
    (distance 0), and the nodes of the region never driven, each with its distance in
    corridors from such a meeting.

    A model learned against a map broken at one place can fold the logs onto part of the
    map (a re-headed corridor cuts a straight hallway in two; a max_m too short leaves the
    far half with nowhere to be; a spur left off the map makes the robot's trip up it
    look like a trip up another spur, with the hallway taken the other way round), so
    that whole regions are never visited and the votes and warm-started scores see
    nothing wrong where the map is. The break is then at the fold's edge, or in the
    region never visited, nearest the edge most often."""
    index = {name: k for k, name in enumerate(topomap.corridors)}
    driven = {name: corridor_steps[k] >= 1.0 for name, k in index.items()}
    edge = {
        node: 0 for node in topomap.nodes
        if len({driven[c] for c in topomap.exits(node).values()}) == 2
    }
    frontier = list(edge)
    while frontier:
        reached = []
        for node in frontier:
            for c in topomap.exits(node).values():
                corridor = topomap.corridors[c]
                other = corridor.end if corridor.start == node else corridor.start
                if not driven[c] and other not in edge:
                    edge[other] = edge[node] + 1
                    reached.append(other)
        frontier = reached
    return edge


_FOLD_ORDER = {SetHeading: 0, RelaxBounds: 0, AddSpur: 1, RemoveCorridor: 1, AddOpening: 2, RemoveOpening: 2}
"""Which edits to learn afresh first: those that change where the corridors go (what
folds a model) before those that change only what the sensors should see."""


def _fold_candidates(
    candidates: Sequence[_Candidate], topomap: TopoMap, corridor_steps: np.ndarray, most: int
) -> list[_Candidate]:
    """The edits in a fold's region never driven, and the hard bounds, in the order worth
    learning them afresh: nearest the edge first, and at each distance re-headings and
    bounds before passages before openings (an edit ranks by its distance in corridors
    plus 0, 1 or 2), then by votes; openings only within a corridor of the edge.

    Without a fold, the hard bounds that the learned lengths press against: a model
    learned under a max_m too short has bent its actuator model to the short length (the
    robot's surplus metres explained as slips), so that a warm start from it stays at the
    bound once the bound is dropped, and only a fresh learn sees the longer length."""
    edge = _fold_edge(topomap, corridor_steps)
    if not edge:
        pressed = [c for c in candidates if isinstance(c.edit, RelaxBounds) and c.votes >= _PRESSED_VOTES]
        return sorted(pressed, key=lambda c: -c.votes)[:most]

    def distance(c: _Candidate) -> int | None:
        if isinstance(c.edit, RelaxBounds):
            return 0
        near = [edge[n] for n, _ in c.sites if n in edge]
        return min(near) if near else None

    ranked: dict[MapEdit, tuple[tuple[int, int, float], _Candidate]] = {}
    for c in candidates:
        d, order = distance(c), _FOLD_ORDER.get(type(c.edit), 3)
        if d is None or (d > 1 and order >= 2) or not _valid(topomap, c.edit):
            continue
        ranked[c.edit] = ((d + order, order, -c.votes), c)
    return [c for _, c in sorted(ranked.values(), key=lambda rc: rc[0])[:most]]


def _valid(topomap: TopoMap, edit: MapEdit) -> bool:
    """A re-heading onto a side that is taken is no edit (the others are checked when built)."""
    if not isinstance(edit, SetHeading):
        return True
    try:
        _candidate_map(topomap, edit)
    except MapError:
        return False
    return True


def _fresh_fit(topomap: TopoMap, traces: Sequence[Trace], settings: LearnSettings, s: CheckSettings) -> tuple[Fit, float]:
    """The map learned from scratch (one GROW-BW run, as `learn` starts, to a looser
    tolerance and at most 20 iterations a call), then given the same few EM iterations
    every scored map gets; and the work it took."""
    quick = replace(settings, tol=max(settings.tol, 0.1), iterations=min(settings.iterations, 20))
    learned = grow_bw.learn(topomap, traces, quick)
    fit = fit_map(topomap, learned.pomdp.bounds, learned.params, traces, settings, s.iterations)
    steps = sum(len(t) for t in traces)
    done = FRESH_ITERATION_WORK / EM_ITERATION_WORK * learning_work(learned.transition_iterations, steps)
    return fit, done + _fit_work(fit, steps, s)


def _fit_work(fit: Fit, steps: int, s: CheckSettings) -> float:
    """The work of the few EM iterations a scored map gets (all of them, whether or not
    they converged sooner: the budget counts what was allowed, the same on any machine)."""
    return learning_work(fit.pomdp.n_transitions * s.iterations, steps)


def _score_fold(
    folded: Sequence[_Candidate], base: Fit, traces: Sequence[Trace], settings: LearnSettings,
    s: CheckSettings, work: Work, workers: int,
) -> list[tuple[Finding, Fit]]:
    """The fold's candidate edits scored with their maps learned afresh, `workers` at a
    time, against the better of the run's model and the map as it is learned afresh
    alike (so that a fresh start's luck is not credited to an edit; it is learned first,
    beside the first edit); started until 90 % of the budget, or until one of them makes
    the map fit (`_settles`)."""
    topomap = base.pomdp.topomap
    reference: float | None = None
    settled = False

    def learn_afresh(candidate: _Candidate | None) -> tuple[Fit | None, float]:
        try:
            new_map = topomap if candidate is None else edited_map(topomap, [candidate.edit])
        except MapError:
            return None, 0.0
        return _fresh_fit(new_map, traces, settings, s)

    def found(candidate: _Candidate, fit: Fit) -> Finding:
        assert reference is not None
        return _finding(candidate, fit, reference, " (the edited map learned afresh)")

    tasks: list[_Candidate | None] = [None, *folded]

    def keep(k: int, got: tuple[Fit | None, float]) -> None:
        """Record the k-th task's fit as it is kept, in order."""
        nonlocal reference, settled
        fit, _ = got
        candidate = tasks[k]
        if fit is None:
            return
        if candidate is None:
            reference = max(base.score, fit.score)
        elif reference is not None and not settled:
            settled = _settles(found(candidate, fit), fit, traces, settings, s, workers)

    learned = in_order(
        learn_afresh, tasks, workers, work, cost=lambda got: got[1],
        may_start=lambda k: k == 0 or (work.within(0.9) and not settled), kept=keep,
    )
    if reference is None:
        return []
    return [(found(c, fit), fit) for c, (fit, _) in learned[1:] if c is not None and fit is not None]


def _candidate_map(topomap: TopoMap, edit: MapEdit) -> TopoMap:
    """The edited map; a re-headed corridor without the round trip through a spec and
    `parse_map` (the shortlist builds many), a MapError where the new sides are taken."""
    if not isinstance(edit, SetHeading):
        return edited_map(topomap, [edit])
    c = topomap.corridors[edit.corridor]
    for node, side in ((c.start, edit.heading), (c.end, edit.heading.opposite)):
        if topomap.exits(node).get(side, edit.corridor) != edit.corridor or side in topomap.nodes[node].openings:
            raise MapError(f"{topomap.source}: corridors.{edit.corridor}: side {side.name} of {node} is taken")
    corridors = {**topomap.corridors, edit.corridor: replace(c, heading=edit.heading)}
    return replace(topomap, corridors=corridors)


def _proxy_changes(topomap: TopoMap, edit: MapEdit) -> dict[tuple[int, int], int] | None:
    """The side classes an edit changes at nodes, where that is all it changes to the
    sensors (a removed corridor's transitions aside); None where it changes more (a new
    spur: its gain is that the robot can drive into it, which its side class alone
    does not show)."""
    index = {name: i for i, name in enumerate(topomap.nodes)}
    if isinstance(edit, AddOpening):
        return {(index[edit.node], int(edit.side)): SensorClass.DOOR}
    if isinstance(edit, RemoveOpening):
        return {(index[edit.node], int(edit.side)): SensorClass.WALL}
    if isinstance(edit, RemoveCorridor):
        c = topomap.corridors[edit.corridor]
        return {(index[c.start], int(c.heading)): SensorClass.WALL,
                (index[c.end], int(c.heading.opposite)): SensorClass.WALL}
    return None


def _shortlisting(k: int, work: Work, s: CheckSettings) -> bool:
    """Whether the shortlist forward-scores its k-th edit (most voted first): the first
    `max_candidates` always, the rest until 60 % of the budget."""
    return k < s.max_candidates or work.within(0.6)


_SIDE_BATCH = 16
"""Openings' models filtered side by side in one sweep of the transitions (4x fewer
seconds a model than one by one, on the hospital's 7,000 states; more gains little)."""


def _side_scores_within_reach(
    ordered: Sequence[_Candidate], changes_of: dict[MapEdit, dict[tuple[int, int], int] | None], base: Fit,
    arrays: ModelArrays, traces: Sequence[Trace], s: CheckSettings, work: Work, workers: int,
) -> dict[MapEdit, float]:
    """The forward scores of the openings' edits (`_proxy_changes`) that the shortlist's
    budget will likely reach (every edit counted as one forward pass of the run's model),
    computed side by side (`side_class_scores`) in batches over `workers` threads. The
    shortlist still counts each edit's work as its own pass, so the edits it scores, and
    their scores, are those of scoring them one by one."""
    steps = sum(len(t) for t in traces)
    ahead, reach = Work(work.budget, work.done), 0
    for k, _ in enumerate(ordered):
        if not _shortlisting(k, ahead, s):
            break
        ahead.done += base.pomdp.n_transitions * steps
        reach = k + 1
    edits = [c.edit for c in ordered[:reach] if changes_of[c.edit] is not None]
    combos = {e: side_class_combo(base.pomdp, changes_of[e] or {}) for e in edits}
    size = min(_SIDE_BATCH, max(1, -(-len(edits) // max(1, workers))))
    batches = [edits[i : i + size] for i in range(0, len(edits), size)]
    scored = map_threads(lambda batch: side_class_scores(arrays, [combos[e] for e in batch], traces), batches, workers)
    return {e: float(x) for batch, scores in zip(batches, scored, strict=True) for e, x in zip(batch, scores, strict=True)}


def _shortlist(
    candidates: Sequence[_Candidate], base: Fit, traces: Sequence[Trace], settings: LearnSettings,
    s: CheckSettings, work: Work, workers: int = 1,
) -> list[_Candidate]:
    """The edits worth a few EM iterations, best first: by the forward log-likelihood of
    the traces with the learned parameters carried over (an opening's edit only changes
    what the sensors should see, so the model's transitions are kept for it), the most
    voted scored first, until 60 % of the budget (`max_candidates` always are)."""
    unique = list({c.edit: c for c in candidates}.values())
    if len(unique) <= s.max_candidates:
        return unique
    arrays = model_arrays(base.pomdp, base.params)
    base_score = forward_score(arrays, traces)
    topomap = base.pomdp.topomap
    steps = sum(len(t) for t in traces)
    work.done += base.pomdp.n_transitions * steps

    ordered = sorted(unique, key=lambda c: -c.votes)
    changes_of = {c.edit: _proxy_changes(topomap, c.edit) for c in ordered}
    side_scores = _side_scores_within_reach(ordered, changes_of, base, arrays, traces, s, work, workers)

    def proxy_gain(candidate: _Candidate) -> tuple[float | None, float]:
        """The candidate's gain (None: no such map) and the work of scoring it (a
        forward pass, whether or not it was filtered side by side with others)."""
        changes = changes_of[candidate.edit]
        if changes is not None:
            score = side_scores.get(candidate.edit)
            if score is None:
                score = forward_score(with_side_classes(base.pomdp, arrays, changes), traces)
            transitions = base.pomdp.n_transitions
        else:
            try:
                new_map = _candidate_map(topomap, candidate.edit)
            except MapError:
                return None, 0.0
            bounds, params = carry_over(base.pomdp, base.params, new_map, settings, candidate.relaxed)
            pomdp = compile_pomdp(new_map, bounds, q=settings.grow.q, corridor_model=settings.corridor_model)
            score = forward_score(model_arrays(pomdp, params), traces)
            transitions = pomdp.n_transitions
        return score - base_score - candidate.complexity_nats + 1e-3 * candidate.votes, float(transitions * steps)

    scored = in_order(
        proxy_gain, ordered, workers, work, cost=lambda got: got[1], may_start=lambda k: _shortlisting(k, work, s),
    )
    gains = sorted(((got[0], c) for c, got in scored if got[0] is not None), key=lambda g: -g[0])
    return [c for _, c in gains[: s.max_candidates]]


def wall_openings(fit: Fit) -> tuple[float, float, float]:
    """How often the side sensors report an opening beside what the map says is a wall:
    (expected readings beside walls, the learned rate, the evidence in bits that the rate
    is above the factory model's). Information only: it no longer decides `map_mismatch`,
    because a real building's unmapped doors raise it as much as another building's map
    does (the ACES log: 11.3 % on its own map, 11.0 % on the hospital's)."""
    wall, opening = int(SensorClass.WALL), [int(Report.SMALL), int(Report.MEDIUM), int(Report.LARGE)]
    counts = fit.sensor_counts[[int(Sensor.LEFT), int(Sensor.RIGHT)], wall, :]
    n = float(counts.sum())
    k = float(counts[:, opening].sum())
    p0 = float(factory_sensor_model()[int(Sensor.LEFT), wall, opening].sum())
    if n <= 0:
        return 0.0, 0.0, 0.0
    p1 = min(max(k / n, 1e-12), 1 - 1e-12)
    if p1 <= p0:
        return n, p1, 0.0
    nats = k * math.log(p1 / p0) + (n - k) * math.log((1 - p1) / (1 - p0))
    return n, p1, nats * BITS


def _reaches_threshold(finding: Finding, s: CheckSettings) -> bool:
    """Whether a finding reaches both the user's threshold and its kind's calibrated one
    (a lower `--threshold` lists more, but does not let a weak edit stop the search)."""
    return finding.evidence_bits >= max(needs_bits(finding.kind, s.threshold_bits), needs_bits(finding.kind))


def _settles(finding: Finding, fit: Fit, traces: Sequence[Trace], settings: LearnSettings, s: CheckSettings, workers: int) -> bool:
    """Whether a finding undoes a fold: it reaches its calibrated threshold, its edited
    map's model drives every corridor, and it drops a bound (the bound was what held the
    lengths) or its edited map passes the fit test (`_mismatch`'s). A finding that leaves
    a region undriven or the map unfit may itself be the fold's doing (the robot put
    where it was not: a wall seen where the map has a door; a spur added one node from
    the missing one, which the fit test passes)."""
    if not _reaches_threshold(finding, s):
        return False
    if min(fit.length_counts.values(), default=0.0) < 0.5:
        return False
    if isinstance(finding.edit, RelaxBounds):  # its lengths start spread: the fit test cannot judge it (`_mismatch`)
        return True
    test = definite_test(fit.pomdp, fit.params, traces, s.mismatch_samples, settings.seed, workers, keep_one_group=False)
    return test.excess_bits < s.mismatch_bits


def _settled(
    fitted: Sequence[tuple[Finding, Fit]], traces: Sequence[Trace], settings: LearnSettings,
    s: CheckSettings, workers: int,
) -> bool:
    """Whether the strongest warm finding undoes the fold (`_settles`): else the fold's
    edits are learned afresh."""
    above = [(f, fit) for f, fit in fitted if _reaches_threshold(f, s)]
    if not above:
        return False
    finding, fit = max(above, key=lambda ff: ff[0].evidence_bits)
    return _settles(finding, fit, traces, settings, s, workers)


def _mismatch(
    fit_test: DefiniteTest, base: Fit, edited: Sequence[Fit], traces: Sequence[Trace],
    settings: LearnSettings, s: CheckSettings, workers: int = 1, found: Sequence[Fit] = (),
) -> Finding | None:
    """`map_mismatch` when the logs need the learned model's spread lengths and unreliable
    actions beyond its own samples by `mismatch_bits`, with the map as it is and with each
    of the `mismatch_edits` best single edits (a map broken at one place needs them until
    that place is fixed); or, where the map as it is passes, with each of the best edited
    maps of the findings, `found` (a fix that leaves the map unfit is no fix: on the check
    matrix every single error's best edit left at most 0.5 bits, another building's map 9
    bits or more). An edited map gets no corridor let be: one local fix is what a broken
    map is allowed, and the edit is it."""
    as_it_is = fit_test.excess_bits >= s.mismatch_bits
    if not as_it_is and not found:
        return None
    least = math.inf
    tested = sorted(edited if as_it_is else found, key=lambda f: -f.score)[: s.mismatch_edits]
    for fit in tested:
        test = definite_test(fit.pomdp, fit.params, traces, s.mismatch_samples, settings.seed, workers, keep_one_group=False)
        least = min(least, test.excess_bits)
        if least < s.mismatch_bits:
            return None
    steps = base.steps + base.dropped
    tried = len(tested)
    beyond = (
        f"{fit_test.excess_bits:.0f} bits beyond them even with {fit_test.one_group}'s learned lengths kept"
        if fit_test.one_group else f"{fit_test.excess_bits:.0f} bits beyond them"
    )
    return Finding(
        "map_mismatch", "", None, fit_test.excess_bits if as_it_is else least,
        f"the learned model explains the logs {fit_test.data_bits:.0f} bits better than its definite "
        f"building does (one length per corridor, within {DEFINITE_SPREAD_M} m; actions as reliable as "
        f"the factory's), its own samples of that building {float(np.median(fit_test.sample_bits)):.0f} bits, "
        + beyond
        + " (" + (f"at least {least:.0f} bits beyond them with each of the best {tried} single "
        f"edit(s){'' if as_it_is else ' the findings make'}; " if tested else "")
        + f"{base.dropped} of {steps} steps no state explains): no alignment "
        "of the logs with this map explains them as well as the model explains its own samples",
        "check that this is the map of the building (and floor) the logs were recorded in",
    )


def _given_stronger(
    findings: Sequence[Finding], fit_of: dict[MapEdit, Fit], base: Fit, traces: Sequence[Trace],
    settings: LearnSettings, s: CheckSettings,
) -> list[Finding]:
    """The findings, each after the first scored again on the map with the stronger
    findings' edits applied, and kept where it still reaches its threshold.

    Every edit was scored on the map as it is, whose model a break may have bent
    elsewhere too (a max_m too short makes a door beyond it look walled); given the
    stronger edits, an effect of the break no longer counts as a finding of its own, and
    `--fix` applies only edits that still explain something once the others are made."""
    kept = list(findings[:1])
    top = findings[0].edit if findings else None
    first = fit_of.get(top) if top is not None else None
    current = first or base
    applied: list[MapEdit] = [top] if top is not None and first is not None else []
    for f in findings[1:]:
        if f.edit is None or f.edit not in fit_of:  # a sketch: a prior, not the structure
            kept.append(f)
            continue
        try:
            new_map = edited_map(base.pomdp.topomap, [*applied, f.edit])
        except MapError:
            continue
        relaxed = _relaxed_bounds(current.pomdp, f.edit, settings) if isinstance(f.edit, RelaxBounds) else None
        bounds, params = carry_over(current.pomdp, current.params, new_map, settings, relaxed)
        fit = fit_map(new_map, bounds, params, traces, settings, s.iterations)
        complexity = s.spur_nats if isinstance(f.edit, AddSpur) else 0.0
        bits = (fit.score - current.score - complexity) * BITS
        if bits >= needs_bits(f.kind, s.threshold_bits):
            kept.append(replace(f, evidence_bits=bits, detail=f"{f.detail} ({bits:.0f} bits given the edits above)"))
            applied.append(f.edit)
            current = fit
    return kept


_SPUR_END_BITS = 2.0
"""What an opening at a found spur's end must gain: the spur is already a finding, and its
end one of four shapes (a dead end, or an opening ahead, left or right), log2(4) bits to
choose among them. A door seen once from the front gains only 3-4 bits in the spur's few
warm iterations (7 once the fixed map is learned)."""


def _with_spur_ends(
    findings: Sequence[Finding], fit_of: dict[MapEdit, Fit], traces: Sequence[Trace],
    settings: LearnSettings, s: CheckSettings, workers: int,
) -> list[Finding]:
    """The findings, each new spur given the opening at its end that the logs see (ahead,
    left or right: a stairwell's door), where it gains `_SPUR_END_BITS` on the spur alone;
    `fit_of` learns the enriched edits' fits. Without it `--fix` draws the spur as a dead
    end, and the check of the fixed map asks for the door."""
    out: list[Finding] = []
    for f in findings:
        edit = f.edit
        spur = fit_of.get(edit) if isinstance(edit, AddSpur) else None
        if not isinstance(edit, AddSpur) or spur is None:
            out.append(f)
            continue
        tries = [replace(edit, end_openings=(edit.side.turned(turn),)) for turn in (0, 1, -1)]

        def fit_of_edit(e: AddSpur, spur: Fit = spur) -> Fit | None:
            try:
                new_map = edited_map(spur.pomdp.topomap, [AddOpening(e.new_node, e.end_openings[0])])
            except MapError:
                return None
            bounds, params = carry_over(spur.pomdp, spur.params, new_map, settings)
            return fit_map(new_map, bounds, params, traces, settings, s.iterations)

        scored = [(e, g) for e, g in zip(tries, map_threads(fit_of_edit, tries, workers), strict=True) if g is not None]
        best = max(scored, key=lambda eg: eg[1].score, default=None)
        gain = -math.inf if best is None else (best[1].score - spur.score) * BITS
        if best is None or gain < _SPUR_END_BITS:
            out.append(f)
            continue
        enriched, fit = best
        fit_of[enriched] = fit
        out.append(replace(
            f, evidence_bits=f.evidence_bits + gain, edit=enriched, suggestion=enriched.describe(),
            detail=f"{f.detail} ({gain:.0f} bits of them for the opening {enriched.end_openings[0].name} at its end)",
        ))
    return out


def _distinct(findings: Sequence[Finding]) -> list[Finding]:
    """Strongest first; a finding whose sites a stronger one already explains is dropped."""
    out: list[Finding] = []
    used: set[tuple[str, str]] = set()
    places: set[tuple[str, str | None]] = set()
    for f in sorted(findings, key=lambda f: -f.evidence_bits):
        if f.sites & used or (f.place, f.heading) in places:
            continue
        out.append(f)
        used |= f.sites
        places.add((f.place, f.heading))
    return out


def check_map(
    pomdp: Pomdp,
    params: ModelParams,
    logs: Sequence[Trace],
    settings: LearnSettings | None = None,
    check: CheckSettings | None = None,
) -> CheckResult:
    """Check the map `pomdp` was compiled from against the logs a run learned from, with the
    run's learned parameters (see the module docstring)."""
    started = time.perf_counter()
    settings = settings or LearnSettings()
    s = check or CheckSettings()
    workers = settings.workers or default_workers()  # the fits and scores side by side
    if sum(len(t) for t in logs) < 50_000:  # short traces: threads within a fit would cost more than they save
        settings = replace(settings, workers=1)
    traces = [p for log in logs for p in log.usable_pieces()]
    topomap = pomdp.topomap
    steps = sum(len(t) for t in traces)
    base = fit_map(topomap, pomdp.bounds, params, traces, settings, s.iterations)
    work = Work(s.budget_work, _fit_work(base, steps, s))
    votes = collect_votes(base.pomdp, base.params, logs)
    everything = _structure_candidates(base.pomdp, votes, s, everything=True) + _bound_candidates(base, settings)
    candidates = _shortlist(everything, base, traces, settings, s, work, workers)
    fitted: list[tuple[Finding, Fit]] = []  # each scored edit with its fitted map
    folded = _fold_candidates(everything, topomap, votes.corridor_steps, s.fold_candidates)

    def score_warm(k: int, share: float) -> int:
        """Score the shortlist from its k-th edit until `share` of the budget (three
        always are); the next unscored edit."""
        scored = in_order(
            lambda c: _score(c, base, traces, settings, s), candidates[k:], workers, work,
            cost=lambda got: 0.0 if got is None else _fit_work(got[1], steps, s),
            may_start=lambda j: k + j < 3 or work.within(share),
        )
        fitted.extend(got for _, got in scored if got is not None)
        return k + len(scored)

    # with a fold, warm scores get a quarter of the budget and the fresh learns the rest,
    # unless a warm finding already makes the map fit (else it may be the fold's doing)
    k = score_warm(0, 0.25 if folded else 0.9)
    if folded and not _settled(fitted, traces, settings, s, workers):
        fitted += _score_fold(folded, base, traces, settings, s, work, workers)
    else:
        score_warm(k, 0.9)
    ranked = _distinct([f for f, _ in fitted] + _sketch_findings(base, settings))
    fit_of: dict[MapEdit, Fit] = {}  # an edit scored warm and afresh: its better fit
    for f, fit in fitted:
        if f.edit is not None and (f.edit not in fit_of or fit.score > fit_of[f.edit].score):
            fit_of[f.edit] = fit
    fits = [fit for _, fit in fitted]
    findings = _given_stronger(
        [f for f in ranked if f.evidence_bits >= needs_bits(f.kind, s.threshold_bits)], fit_of, base, traces, settings, s,
    )
    findings = _with_spur_ends(findings, fit_of, traces, settings, s, workers)

    _, rate, _ = wall_openings(base)
    fit_test = definite_test(base.pomdp, base.params, traces, s.mismatch_samples, settings.seed, workers)
    late = not work.within(0.9)
    mismatch = _mismatch(
        fit_test, base, fits, traces, settings, replace(s, mismatch_edits=1) if late else s, workers,
        found=[fit_of[f.edit] for f in findings if f.edit in fit_of and not isinstance(f.edit, RelaxBounds)],
    )  # a dropped bound's lengths start spread over the freed range: three iterations leave them so
    if mismatch is not None:
        findings = [mismatch]
    unused = tuple(
        name for k, name in enumerate(topomap.corridors) if votes.corridor_steps[k] < 1.0
    )
    return CheckResult(
        findings=tuple(findings),
        candidates=tuple(ranked),
        unused_corridors=unused,
        threshold_bits=s.threshold_bits,
        nats_per_step=base.nats_per_step,
        wall_open_rate=rate,
        mismatch_bits=fit_test.excess_bits,
        seconds=time.perf_counter() - started,
    )

