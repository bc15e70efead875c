"""The settings objects: options as enums that still compare as strings, every value checked
once when the settings are made, one source of every default."""

from __future__ import annotations

import inspect

import pytest

from pipeline.errors import GrowbwError
from pipeline.model.pomdp import compile_pomdp
from pipeline.settings import Algorithm, CorridorModel, EStepMode, GrowSettings, LearnSettings, SettingsError
from pipeline.sim.sampling import true_model


def test_strings_become_members_that_still_compare_as_strings():
    settings = LearnSettings(algorithm="bw", e_step="checkpoint", corridor_model="linear")
    assert settings.algorithm is Algorithm.BW and settings.algorithm == "bw"
    assert settings.e_step is EStepMode.CHECKPOINT and settings.e_step == "checkpoint"
    assert settings.corridor_model is CorridorModel.LINEAR and f"{settings.corridor_model}" == "linear"
    assert settings.cap_m == 14 and LearnSettings().cap_m == 50


def test_repr_is_that_of_plain_strings_so_run_ids_do_not_change():
    assert "algorithm='grow-bw'" in repr(LearnSettings())
    assert "e_step='window'" in repr(LearnSettings(e_step="window"))
    assert repr(LearnSettings(corridor_model=CorridorModel.LINEAR)) == repr(LearnSettings(corridor_model="linear"))


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: LearnSettings(algorithm="em"), "--algorithm: 'em' is not one of grow-bw, bw"),
        (lambda: LearnSettings(e_step="disk"), "--e-step: 'disk' is not one of memory, checkpoint, window"),
        (lambda: LearnSettings(corridor_model="spiral"), "--corridor-model: 'spiral' is not one of parallel, linear"),
        (lambda: LearnSettings(min_m=6, max_m=5), "--max-m 5 is below --min-m 6"),
        (lambda: LearnSettings(sensor_prior=-1.0), "sensor_prior: -1.0 is negative"),
        (lambda: GrowSettings(q=1.0), r"--loop-probability \(Q\): 1.0 must be strictly between 0 and 1"),
        (lambda: GrowSettings(z=-2), r"--grow-by-m \(Z\): -2 is negative"),
    ],
)
def test_a_bad_value_is_a_user_error_naming_the_option(make, message):
    with pytest.raises(SettingsError, match=message) as caught:
        make()
    assert isinstance(caught.value, GrowbwError)  # the CLI makes it one line, exit 2


def test_one_default_q():
    default_q = GrowSettings().q
    assert inspect.signature(compile_pomdp).parameters["q"].default == default_q
    assert inspect.signature(true_model).parameters["q"].default == default_q
