import math

import numpy as np
import pytest

from sim3d.flight import Budget, BudgetExceededError, FlightConfig, FlightError, FlightModel


@pytest.fixture
def model() -> FlightModel:
    return FlightConfig(max_speed_mps=2.0, max_accel_mps2=2.0).build()


def test_leg_time_trapezoid(model):
    # 1 s to reach 2 m/s over 1 m, 8 m cruise in 4 s, 1 s braking over 1 m.
    assert model.leg_time(10.0) == pytest.approx(6.0)
    assert isinstance(model.leg_time(10.0), float)


def test_leg_time_triangle(model):
    # Half the leg accelerating: 0.5 m = a t^2 / 2 -> t = sqrt(1/2), twice.
    assert model.leg_time(1.0) == pytest.approx(2 * math.sqrt(0.5))


def test_leg_time_at_the_switch_point_is_continuous(model):
    # v^2 / a = 2 m: both formulas give 2 s.
    assert model.full_speed_distance_m == 2.0
    assert model.leg_time(2.0) == pytest.approx(2.0)
    assert model.leg_time(2.0 - 1e-9) == pytest.approx(2.0)


def test_leg_time_vectorised(model):
    t = model.leg_time(np.array([[0.0, 1.0], [2.0, 10.0]]))
    assert t.shape == (2, 2)
    np.testing.assert_allclose(t, [[0.0, math.sqrt(2)], [2.0, 6.0]])


def test_leg_time_rejects_negative_and_nan(model):
    with pytest.raises(FlightError, match="non-negative"):
        model.leg_time(-1.0)
    with pytest.raises(FlightError, match="finite"):
        model.leg_time(np.array([1.0, np.nan]))


def test_reach_inverts_leg_time(model):
    d = np.array([0.0, 0.5, 1.0, 2.0, 10.0, 123.4])
    np.testing.assert_allclose(model.reach(model.leg_time(d)), d, atol=1e-12)
    assert model.reach(6.0) == pytest.approx(10.0)


def test_path_time_stops_at_every_vertex(model):
    straight = np.array([[0, 0, 20], [10, 0, 20.0]])
    via = np.array([[0, 0, 20], [5, 0, 20], [10, 0, 20.0]])
    assert model.path_time(straight) == pytest.approx(6.0)
    # Two 5 m legs: 2.5 s + 1 s each.
    assert model.path_time(via) == pytest.approx(7.0)
    # A climb counts like horizontal flight: 1 m up then 10 m east.
    assert model.path_time(np.array([[0, 0, 20], [0, 0, 21], [10, 0, 21.0]])) == pytest.approx(
        math.sqrt(2) + 6.0
    )
    assert model.path_time(np.array([[1.0, 2.0, 3.0]])) == 0.0


def test_path_time_rejects_bad_shapes(model):
    with pytest.raises(FlightError, match=r"\(N, 3\)"):
        model.path_time(np.zeros((4, 2)))
    with pytest.raises(FlightError, match="non-finite"):
        model.path_time(np.array([[0, 0, 0], [np.inf, 0, 0]]))


def test_other_limits_scale_times():
    fast = FlightConfig(max_speed_mps=5.0, max_accel_mps2=1.0).build()
    # v^2 / a = 25 m: a 100 m leg takes 100 / 5 + 5 / 1 = 25 s; a 4 m leg 2 sqrt(4) = 4 s.
    assert fast.leg_time(100.0) == pytest.approx(25.0)
    assert fast.leg_time(4.0) == pytest.approx(4.0)


@pytest.mark.parametrize(
    "fields, match",
    [
        ({"max_speed_mps": 0.0}, "max_speed_mps"),
        ({"max_accel_mps2": -1.0}, "max_accel_mps2"),
        ({"clearance_m": float("nan")}, "clearance_m"),
        ({"min_altitude_m": 60.0, "max_altitude_m": 10.0}, "min_altitude_m < max_altitude_m"),
    ],
)
def test_config_refuses_bad_values(fields, match):
    with pytest.raises(FlightError, match=match):
        FlightConfig(**fields)


def test_config_defaults():
    c = FlightConfig()
    assert (c.max_speed_mps, c.max_accel_mps2) == (2.0, 2.0)
    assert (c.min_altitude_m, c.max_altitude_m, c.clearance_m) == (10.0, 60.0, 5.0)


def test_budget_charges_and_refuses_overdraw():
    b = Budget(10.0)
    assert b.charge(6.0) == pytest.approx(4.0)
    assert (b.spent_s, b.remaining_s) == (6.0, 4.0)
    assert b.fits(4.0) and not b.fits(4.5)
    with pytest.raises(BudgetExceededError, match="4.500 s exceeds the budget: 4.000 s"):
        b.charge(4.5)
    assert b.spent_s == 6.0  # a refused charge spends nothing
    assert b.charge(4.0) == 0.0
    assert b.spent_s == 10.0


def test_budget_spending_exactly_what_is_left_never_overdraws():
    b = Budget(1.0)
    for _ in range(10):
        b.charge(b.remaining_s * 0.3)
    b.charge(b.remaining_s)
    assert b.remaining_s == 0.0 and b.spent_s <= b.total_s


@pytest.mark.parametrize("total", [-1.0, float("nan"), float("inf")])
def test_budget_refuses_bad_totals(total):
    with pytest.raises(FlightError, match="finite number of seconds >= 0"):
        Budget(total)


@pytest.mark.parametrize("seconds", [-0.5, float("nan")])
def test_budget_refuses_bad_charges(seconds):
    with pytest.raises(FlightError, match="a charge must be"):
        Budget(5.0).charge(seconds)
