import numpy as np
import pytest
from tensegrity.rigs import open_trials
from tensegrity.trial import (
    FunctionTrials,
    PlainYawRule,
    StrikeRule,
    TrialError,
    TrialResult,
    result_from_positions,
)


def feed(rule, yaws):
    for i, yaw in enumerate(yaws):
        if rule.update(yaw):
            return i
    return None


def test_strike_rule_stops_after_more_than_three_net_strikes():
    assert feed(StrikeRule(), [1.2] * 10) == 3  # the 4th sample over the limit
    # strikes decay by one per sample under the limit
    assert feed(StrikeRule(), [1.2, 1.2, 1.2, 0.0, 1.2, 1.2, 0.0, 0.0]) == 5
    assert feed(StrikeRule(), [1.2, 0.0] * 20) is None
    assert feed(StrikeRule(), [-1.5] * 4) == 3  # the sign of the yaw does not matter


def test_plain_rule_stops_at_the_first_sample_over():
    assert feed(PlainYawRule(), [0.1, 0.9, 1.01]) == 2
    assert feed(PlainYawRule(), [1.0, -1.0]) is None


def test_result_from_positions_is_planar_distance_over_three_seconds():
    r = result_from_positions(np.array([0, 0, 5.0]), np.array([3.0, 4.0, 9.0]), True, 1.2)
    assert r.distance_cm == 5.0 and r.speed_cm_s == pytest.approx(5 / 3)
    assert r.stopped_on_yaw and r.duration_s == 1.2


def test_results_refuse_nonsense():
    with pytest.raises(TrialError, match="speed_cm_s"):
        TrialResult(float("nan"), 1.0, 3.0, False)
    with pytest.raises(TrialError, match="distance_cm"):
        TrialResult(1.0, -1.0, 3.0, False)


def test_function_trials_and_robot_specs():
    src = open_trials("function:hartmann3", seed=0)
    assert isinstance(src, FunctionTrials)
    r = src.run(np.array([0.114614, 0.555649, 0.852547]), 0)
    assert r.speed_cm_s == pytest.approx(3.86278, abs=1e-5)
    with pytest.raises(ValueError, match="unknown robot"):
        open_trials("mars-rover", seed=0)
    with pytest.raises(ValueError, match="has no test function 'nope'"):
        open_trials("function:nope", seed=0)
    with pytest.raises(ValueError, match="needs a name"):
        open_trials("function:", seed=0)


def test_robot_spec_names_match_the_implementations():
    from tensegrity.learn.functions import FUNCTIONS as IMPLEMENTED
    from tensegrity.robots import FUNCTIONS, SIM_VARIANTS
    from tensegrity.sim.model import VARIANTS

    assert set(IMPLEMENTED) == set(FUNCTIONS) and VARIANTS == SIM_VARIANTS
