"""map_mismatch: the logs against the learned model's definite building, calibrated by the
model's own samples of the logs' actions (pipeline.check.fit)."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from pipeline.check import MISMATCH_BITS, check_map
from pipeline.check.fit import DEFINITE_SPREAD_M, definite_model, definite_test, sample_like
from pipeline.learn.grow_bw import learn
from pipeline.learn.inference import model_arrays, unexplained_steps
from pipeline.model.params import ModelParams, factory_actuator_model, factory_sensor_model
from pipeline.model.topomap import load_map, parse_map
from pipeline.model.traces import NO_READING, Trace
from pipeline.model.truth import load_truth
from pipeline.settings import LearnSettings
from pipeline.sim.sampling import sample_traces, true_model
from tests.helpers import EXAMPLES, SPUR_BUILDING, SPUR_TRUTH

SEED = 7
TRUTH = SPUR_TRUTH
BUILDING = SPUR_BUILDING
SETTINGS = LearnSettings(seed=SEED, workers=1, iterations=30)


def _building():
    return parse_map(copy.deepcopy(BUILDING), source="test.yaml")


def _own_traces(seed: int = SEED) -> list[Trace]:
    rng = np.random.default_rng(seed)
    return [s.trace for s in sample_traces(_building(), TRUTH, rng, n_traces=2, coverage=8)]


def _example_traces(name: str, seed: int = SEED) -> list[Trace]:
    topomap = load_map(EXAMPLES / name / "map.yaml")
    truth = load_truth(EXAMPLES / name / "truth.csv", topomap)
    rng = np.random.default_rng(seed)
    return [s.trace for s in sample_traces(topomap, dict(truth), rng, n_traces=1, coverage=1)]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_samples_do_what_the_robot_did(seed: int) -> None:
    """Each sample has the log's actions, every step doable and explained by the model, and
    a silent sensor wherever the log's was."""
    pomdp, params = true_model(_building(), TRUTH)
    log = _own_traces(seed)[0]
    reports = log.reports.copy()
    reports[:: 5, 1] = NO_READING
    log = Trace(log.name, log.actions, reports)
    arrays = model_arrays(pomdp, params)
    samples = sample_like(arrays, [log], 3, np.random.default_rng(seed))
    assert len(samples) == 3
    for (sample,) in samples:
        assert np.array_equal(sample.actions, log.actions)
        assert np.array_equal(sample.reports == NO_READING, reports == NO_READING)
        assert unexplained_steps(arrays, sample) == (0, 1)
    assert not np.array_equal(samples[0][0].reports, samples[1][0].reports)


def test_definite_model_keeps_the_likely_lengths_and_reliable_actions() -> None:
    pomdp, _ = true_model(_building(), TRUTH)
    rng = np.random.default_rng(SEED)
    lengths = {g: rng.dirichlet(np.ones(12)) for g in ("ab", "bc", "cd", "bs")}
    sloppy = np.array([[0.8, 0.1, 0.05, 0.05], [0.025, 0.005, 0.01, 0.96], [0.3, 0.6, 0.05, 0.05]])
    definite = definite_model(ModelParams(lengths=lengths, sensor=factory_sensor_model(), actuator=sloppy))
    for group, pmf in lengths.items():
        near = np.abs(np.arange(12) - int(np.argmax(pmf))) <= DEFINITE_SPREAD_M
        assert definite.lengths[group].sum() == pytest.approx(1.0)
        assert np.all(definite.lengths[group][~near] == 0)
        assert np.allclose(definite.lengths[group][near], pmf[near] / pmf[near].sum())
    factory = factory_actuator_model()
    assert np.allclose(definite.actuator[[0, 2]], factory[[0, 2]])  # made as reliable as the factory's
    assert np.allclose(definite.actuator[1], sloppy[1])  # already as reliable: kept


def test_the_true_model_needs_nothing_beyond_its_samples() -> None:
    traces = _own_traces()
    pomdp, params = true_model(_building(), TRUTH)
    assert abs(definite_test(pomdp, params, traces).excess_bits) < 1.0


def test_a_correct_map_is_no_mismatch() -> None:
    traces = _own_traces()
    result = learn(_building(), traces, SETTINGS)
    check = check_map(result.pomdp, result.params, traces, SETTINGS)
    assert check.mismatch_bits < MISMATCH_BITS
    assert "map_mismatch" not in [f.kind for f in check.findings]


@pytest.mark.parametrize("other", ["hospital", "koenig96", "square"])
def test_another_buildings_log_is_a_map_mismatch(other: str) -> None:
    """A log of an example building against the small test building's map."""
    logs = _example_traces(other)
    result = learn(_building(), logs, SETTINGS)
    check = check_map(result.pomdp, result.params, logs, SETTINGS)
    assert [f.kind for f in check.findings] == ["map_mismatch"]
    top = check.findings[0]
    assert top.place == "" and top.heading is None and top.evidence_bits >= MISMATCH_BITS


def test_one_corridor_taken_at_two_lengths_is_no_mismatch() -> None:
    """A corridor some passes take 4 m longer (a door the sketch joins into it, a robot
    turning back short of a dead end) needs its spread on the right map too; on a long log
    that need alone would pass any fixed threshold, so it is left out as one corridor's."""
    rng = np.random.default_rng(SEED)
    building = _building()
    traces = [s.trace for s in sample_traces(building, TRUTH, rng, n_traces=2, coverage=8)]
    traces += [s.trace for s in sample_traces(building, {**TRUTH, "bc": TRUTH["bc"] + 4}, rng, n_traces=2, coverage=8)]
    result = learn(building, traces, SETTINGS)
    test = definite_test(result.pomdp, result.params, traces)
    assert test.data_bits - float(np.median(test.sample_bits)) > MISMATCH_BITS  # the fixed threshold alone: fooled
    assert test.one_group == "bc"
    assert test.excess_bits < MISMATCH_BITS
    check = check_map(result.pomdp, result.params, traces, SETTINGS)
    assert "map_mismatch" not in [f.kind for f in check.findings]


@pytest.fixture(scope="module")
def fits():
    """The test building learned from its own log and from the hospital's, each given
    the check's 3 EM iterations: (fit, logs) by name."""
    from pipeline.check.evidence import fit_map

    out = {}
    for name, logs in (("own", _own_traces()), ("other", _example_traces("hospital"))):
        learned = learn(_building(), logs, SETTINGS)
        out[name] = fit_map(_building(), learned.pomdp.bounds, learned.params, logs, SETTINGS, 3), logs
    return out


def test_findings_that_leave_the_map_unfit_are_no_fix(fits) -> None:
    """Where the map as it is passes the fit test but edits were found, `map_mismatch`
    stands when the best edited maps still fail it (another building's log, whose
    "findings" fix nothing) and not where they fit (the map's own log)."""
    from pipeline.check.fit import DefiniteTest
    from pipeline.check.linter import CheckSettings, _mismatch

    passing = DefiniteTest(0.0, (0.0,) * 6)
    s = CheckSettings()
    other, other_logs = fits["other"]
    own, own_logs = fits["own"]
    found = _mismatch(passing, other, [other], other_logs, SETTINGS, s, found=[other])
    assert found is not None and found.kind == "map_mismatch" and found.evidence_bits >= MISMATCH_BITS
    assert _mismatch(passing, other, [other], other_logs, SETTINGS, s, found=[]) is None
    assert _mismatch(passing, own, [own], own_logs, SETTINGS, s, found=[own]) is None


def test_a_warm_finding_settles_a_fold_only_where_its_map_fits(fits) -> None:
    """With a fold, the edits in its region are learned afresh unless the strongest warm
    finding's edited map passes the fit test (or drops a bound): a finding on a map that
    still fails may be the fold's own doing."""
    from pipeline.check.edits import AddOpening, RelaxBounds
    from pipeline.check.findings import Finding
    from pipeline.check.linter import CheckSettings, _settled
    from pipeline.model.topomap import Heading

    s = CheckSettings()

    def finding(edit, bits: float = 20.0) -> Finding:
        return Finding("missing_opening", "A", "N", bits, "", edit.describe(), edit, frozenset({("A", "N")}))

    opening = AddOpening("A", Heading.N)
    for name, settles in (("own", True), ("other", False)):
        fit, logs = fits[name]
        assert _settled([(finding(opening), fit)], logs, SETTINGS, s, 1) is settles, name
    other, other_logs = fits["other"]
    assert _settled([(finding(RelaxBounds("ab", "max_m", ())), other)], other_logs, SETTINGS, s, 1)
    own, own_logs = fits["own"]
    assert not _settled([(finding(opening, bits=1.0), own)], own_logs, SETTINGS, s, 1)  # no finding: nothing settled
    assert not _settled([], own_logs, SETTINGS, s, 1)
