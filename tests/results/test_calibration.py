"""Reliability bins and the Brier score: a hand-worked answer and a calibrated sample."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.results.calibration import calibration


def test_hand_worked_bins_and_brier():
    cal = calibration([0.1, 0.5, 0.95, 1.0, 0.92], [False, True, True, True, False], edges=(0, 0.5, 0.9, 1))
    assert [b.count for b in cal.bins] == [1, 1, 3]
    assert [b.right for b in cal.bins] == [0, 1, 2]
    assert cal.bins[2].mean_probability == pytest.approx((0.95 + 1.0 + 0.92) / 3)
    assert cal.brier == pytest.approx((0.01 + 0.25 + 0.0025 + 0.0 + 0.8464) / 5)


def test_a_calibrated_forecaster_is_right_as_often_as_it_says(rng):
    p = rng.uniform(0, 1, 20_000)
    right = rng.uniform(0, 1, p.size) < p
    cal = calibration(p, right)
    for b in cal.bins:
        assert b.right_share == pytest.approx(b.mean_probability, abs=0.03)
    # An overconfident one (says 0.95 where it is right half the time) is caught.
    over = calibration(np.full(1000, 0.95), rng.uniform(0, 1, 1000) < 0.5)
    assert over.bins[-1].right_share < 0.6 and over.brier > 0.2


def test_mismatched_lengths_are_refused():
    with pytest.raises(ValueError, match="3 probabilities but 2 outcomes"):
        calibration([0.1, 0.2, 0.3], [True, False])
