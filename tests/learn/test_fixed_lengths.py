"""Fixed lengths: the map pinned at given lengths, only sensor and actuator models learned."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.errors import ModelError
from pipeline.learn.fixed_lengths import fix_lengths, score_lengths
from pipeline.model.params import LengthBounds
from pipeline.settings import LearnSettings
from pipeline.sim.sampling import sample_traces
from tests.helpers import tied_map, two_corridor_map


def test_fixing_pins_every_group_and_drops_its_guesses():
    topomap = fix_lengths(tied_map(), {"c1": 6, "c2": 6})
    (group,) = topomap.groups
    assert (group.min_m, group.max_m, group.sketch_m, group.xy_m) == (6, 6, None, None)


@pytest.mark.parametrize("lengths", [{"c1": 6, "c2": 5}, {"c1": 6}])
def test_unequal_or_missing_lengths_are_refused(lengths):
    with pytest.raises(ModelError):
        fix_lengths(tied_map(), lengths)


def test_the_true_lengths_explain_sampled_traces_better_than_wrong_ones():
    topomap = two_corridor_map()
    truth = {"c1": 7, "c2": 4}
    rng = np.random.default_rng(3)
    traces = [s.trace for s in sample_traces(topomap, truth, rng, n_traces=2, coverage=3)]
    settings = LearnSettings(use_xy=False)
    right = score_lengths(topomap, traces, truth, settings)
    assert right.pomdp.bounds["c1"] == LengthBounds(7, 7, open_ended=False)
    for wrong in ({"c1": 6, "c2": 4}, {"c1": 7, "c2": 6}, {"c1": 4, "c2": 7}):
        assert score_lengths(topomap, traces, wrong, settings).log_likelihood < right.log_likelihood
