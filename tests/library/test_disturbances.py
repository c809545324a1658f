"""Unit tier: disturbances, sensor models and faults (no FMI)."""
import math

import numpy as np
import pytest

from quad_fmu.disturbances import ConstantWind, GustPulse, SensorModel, Turbulence
from quad_fmu.errors import ParameterError, ScenarioError
from quad_fmu.metrics import tracking_metrics
from quad_fmu.scenarios import FAULTS, scenario, with_fault


def test_gust_pulse_shape():
    g = GustPulse(force=(0.1, 0.05, 0.0), start=5.0, end=7.0, ramp=0.5)
    assert not g(4.9).any() and not g(7.1).any()
    np.testing.assert_allclose(g(6.0), (0.1, 0.05, 0.0))
    np.testing.assert_allclose(g(5.25), (0.05, 0.025, 0.0))


def test_constant_wind_starts_when_told():
    w = ConstantWind((0.05, -0.03, 0.0), start=2.0)
    assert not w(1.99).any()
    np.testing.assert_array_equal(w(2.0), (0.05, -0.03, 0.0))


def test_turbulence_is_seeded_held_per_period_and_has_its_statistics():
    a, b = Turbulence(seed=3), Turbulence(seed=3)
    times = np.arange(0, 200, 0.01)
    fa = np.array([a(t) for t in times])
    np.testing.assert_array_equal(fa, np.array([b(t) for t in times]))
    for t in (150.0, 3.0, 0.0, 199.99):             # out of order: the same values
        np.testing.assert_array_equal(b(t), fa[int(round(t / 0.01))])
    np.testing.assert_array_equal(a(1.234), a(1.2301))        # held over the period
    other = Turbulence(seed=4)
    assert not np.array_equal(fa, np.array([other(t) for t in times]))
    np.testing.assert_allclose(fa.std(axis=0), (0.03, 0.03, 0.01), rtol=0.15)
    lag = 50                                                   # 0.5 s = tau
    corr = np.corrcoef(fa[:-lag, 0], fa[lag:, 0])[0, 1]
    assert corr == pytest.approx(math.exp(-1), abs=0.1)


def test_sensor_noise_is_seeded_and_dropout_freezes():
    x = np.arange(12.0)
    m1, m2 = SensorModel((0.1,) * 12, seed=5).make(), SensorModel((0.1,) * 12, seed=5).make()
    np.testing.assert_array_equal(m1(0.0, x), m2(0.0, x))
    assert not np.array_equal(m1(0.01, x), x)
    d = SensorModel(dropout=(1.0, 2.0)).make()
    before = d(0.99, x)
    np.testing.assert_array_equal(d(1.5, x + 1.0), before)
    np.testing.assert_array_equal(d(2.0, x + 2.0), x + 2.0)
    with pytest.raises(ParameterError, match="noise_std must be 12 finite values"):
        SensorModel((math.nan,) * 12)


@pytest.mark.parametrize("name", list(FAULTS))
def test_every_fault_runs_without_exception_or_nan(name):
    sc = with_fault(scenario("hover"), name)
    ctrl = sc.make_controller()
    res = sc.simulate(ctrl)
    for col in ("x", "y", "z", "psi", "u1", "u2", "u3", "u4"):
        assert np.all(np.isfinite(res[col])), col
    m = tracking_metrics(res, sc.ref.steps, stop=sc.stop)
    assert not m.diverged, name


def test_fault_changes_reach_plant_and_controller():
    sc = with_fault(scenario("hover"), "mismatch+30")
    assert sc.controller_params.m == pytest.approx(1.3 * sc.plant_params.m)
    sc = with_fault(scenario("hover"), "weak-rotor")
    plant = sc.make_plant()
    np.testing.assert_allclose(plant.actuator.w_max, sc.plant_params.max_rotor_speed * np.array(
        [0.5, 1, 1, 1]))
    with pytest.raises(ScenarioError, match="unknown fault 'nope'"):
        with_fault(scenario("hover"), "nope")


def test_same_noisy_scenario_twice_is_bit_identical():
    sc = with_fault(with_fault(scenario("hover"), "sensor-noise"), "wind-turbulence")
    a, b = sc.simulate(), sc.simulate()
    assert a.tobytes() == b.tobytes()
