"""The step shaper (quad_fmu.step_shaper) against the chain of four lags integrated by
scipy, and in the controller: what it changes, and where it must change nothing."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from quad_fmu.controller import RecedingHorizonController
from quad_fmu.errors import ParameterError
from quad_fmu.params import VCCA2015
from quad_fmu.scenarios import SCENARIOS, with_variant
from quad_fmu.step_shaper import StepShaper, shaped_step

RATE = 6.0


def _chain(t_end: float, rate: float = RATE):
    """Four lags z_1' = a (1 - z_1), z_k' = a (z_(k-1) - z_k) from rest, by scipy."""
    def f(_t, z):
        return rate * (np.concatenate(([1.0], z[:-1])) - z)
    return solve_ivp(f, (0.0, t_end), np.zeros(4), rtol=1e-12, atol=1e-14,
                     dense_output=True)


def test_the_shaped_step_is_the_response_of_four_lags():
    sol = _chain(3.0)
    for t in np.linspace(0.0, 3.0, 31):
        value, rate, accel = shaped_step(t, RATE)
        assert value == pytest.approx(sol.sol(t)[3], abs=1e-10)
        # its derivatives, by central differences of the closed-form value
        h = 1e-4
        v = [shaped_step(t + k * h, RATE)[0] if t + k * h >= 0 else 0.0 for k in (-1, 0, 1)]
        assert rate == pytest.approx((v[2] - v[0]) / (2 * h), abs=1e-6)
        if t > 2 * h:
            assert accel == pytest.approx((v[2] - 2 * v[1] + v[0]) / h ** 2, abs=2e-4)
    assert shaped_step(-0.1, RATE) == (0.0, 0.0, 0.0)
    assert shaped_step(40.0, RATE)[0] == pytest.approx(1.0, abs=1e-12)


def _ref(t: float) -> np.ndarray:
    """x steps to 1 at 0.5 s, to 1.5 at 0.8 s; z steps to -2 at 0.3 s; y ramps slowly."""
    x = 0.0 + (t >= 0.5) * 1.0 + (t >= 0.8) * 0.5
    return np.array([x, 0.02 * t, -2.0 * (t >= 0.3), 0.0])


def test_the_shaper_flies_each_step_as_the_shaped_step_and_passes_the_rest():
    delta = 0.01
    shaper = StepShaper(delta, (RATE, RATE, 10.0, 0.0), step_threshold=0.05)
    for k in range(200):
        t = k * delta
        o, o_rate, o_accel = shaper.update(_ref(t))
        # what is left of each step: the size less the shaped step since its time
        want_x = sum(d * (1.0 - shaped_step(t - t0 + 1e-12, RATE)[0]) if t >= t0 - 1e-9 else 0.0
                     for t0, d in ((0.5, 1.0), (0.8, 0.5)))
        want_z = -2.0 * (1.0 - shaped_step(t - 0.3 + 1e-12, 10.0)[0]) if t >= 0.3 - 1e-9 else 0.0
        assert o[0] == pytest.approx(want_x, abs=1e-9), t
        assert o[2] == pytest.approx(want_z, abs=1e-9), t
        assert o[1] == 0.0 and o[3] == 0.0          # a ramp is no step; psi has no step
        rate_x = sum(d * shaped_step(t - t0 + 1e-12, RATE)[1] if t >= t0 - 1e-9 else 0.0
                     for t0, d in ((0.5, 1.0), (0.8, 0.5)))
        accel_x = sum(d * shaped_step(t - t0 + 1e-12, RATE)[2] if t >= t0 - 1e-9 else 0.0
                      for t0, d in ((0.5, 1.0), (0.8, 0.5)))
        # o = y - r, so o' = -r' (the reference is constant between its steps)
        assert -o_rate[0] == pytest.approx(rate_x, abs=1e-7), t
        assert -o_accel[0] == pytest.approx(accel_x, abs=1e-5), t


def test_a_rate_of_zero_leaves_the_steps_alone_and_bad_rates_are_refused():
    shaper = StepShaper(0.01, (0.0, 0.0, 0.0, 0.0), 0.05)
    assert not shaper.shapes
    shaper.update(np.zeros(4))
    assert not shaper.update(np.ones(4))[0].any()
    for name, value in (("step_rate_x", -1.0), ("step_rate_z", math.nan),
                        ("step_rate_psi", math.inf), ("step_rate_y", 1.0001e4)):
        with pytest.raises(ParameterError, match=name):
            RecedingHorizonController(VCCA2015, **{name: value})


def test_the_fastest_rate_at_the_longest_period_flies_a_step_as_a_step():
    """a delta far beyond 1 / a: exp(-a delta) underflows and the chain forgets a step
    within one sample (no overflow of (a delta)^k); the step is then flown unshaped."""
    np.testing.assert_array_equal(StepShaper(1e300, (1e4,) * 4, 0.05)._entries[0],
                                  [0.0, 0.0, 0.0, 0.0])
    c = RecedingHorizonController(VCCA2015, feedforward=True, step_rate_x=1e4, delta=1e3)
    plain = RecedingHorizonController(VCCA2015, feedforward=True, delta=1e3)
    for k, y in enumerate((np.zeros(4), np.array([1.0, 0, 0, 0]), np.array([1.0, 0, 0, 0]))):
        u, u_plain = c.step(_x(k), y).u, plain.step(_x(k), y).u
        assert np.isfinite(u).all()
    # the sample after the step: flown unshaped (to the rounding of the Riccati warm
    # start, whose history differs by the sample of the step)
    np.testing.assert_allclose(u, u_plain, rtol=1e-9, atol=1e-12)


def _x(k: int) -> np.ndarray:
    x = np.zeros(12)
    x[0], x[4] = 0.01 * math.sin(k), -0.02 * k / 50
    return x


def test_at_the_jump_the_shaped_controller_flies_the_old_reference():
    shaped = RecedingHorizonController(VCCA2015, feedforward=True, step_rate_x=RATE)
    plain = RecedingHorizonController(VCCA2015, feedforward=True)
    before, after = np.zeros(4), np.array([1.0, 0.0, 0.0, 0.0])
    for k in range(5):
        np.testing.assert_array_equal(shaped.step(_x(k), before).u, plain.step(_x(k), before).u)
    # the step: the shaped controller still holds the level before it, bit for bit
    np.testing.assert_array_equal(shaped.step(_x(5), after).u, plain.step(_x(5), before).u)
    # and then moves toward the new level, by less than the controller taking the step
    step = RecedingHorizonController(VCCA2015, feedforward=True)
    for k in range(6):
        step.step(_x(k), before if k < 5 else after)
    u_shaped, u_step = shaped.step(_x(6), after).u, step.step(_x(6), after).u
    u_held = plain.step(_x(6), before).u
    assert 0.0 < abs(u_shaped[2] - u_held[2]) < 0.1 * abs(u_step[2] - u_held[2])


def test_under_rotor_limits_the_shaper_rests():
    sc = with_variant(SCENARIOS["rotor-limits"], "tuned")
    shaped = sc.simulate()
    plain = sc.simulate(controller=dataclasses.replace(
        sc.make_controller(), step_rate_x=0.0, step_rate_y=0.0, step_rate_z=0.0,
        step_rate_psi=0.0))
    assert sc.step_rates != (0.0,) * 4
    for name in ("x", "y", "u1", "u2", "u3"):
        np.testing.assert_array_equal(shaped[name], plain[name])


def _position_rmse(sc, res) -> float:
    R = sc.ref.sample(res["time"])
    e = np.column_stack([res[n] for n in ("x", "y", "z")]) - R[:, :3]
    return float(np.sqrt((e ** 2).sum(axis=1).mean()))


def test_step_shaping_lifts_the_tuned_steps_without_rotor_limits():
    sc = with_variant(SCENARIOS["vcca2015-fig3"], "tuned")
    shaped = _position_rmse(sc, sc.simulate())
    plain = _position_rmse(sc, sc.simulate(controller=dataclasses.replace(
        sc.make_controller(), step_rate_x=0.0, step_rate_y=0.0)))
    assert shaped <= 0.28 < 0.29 < plain
    # a smooth reference has no step: the circle is flown as without the shaper
    circle = with_variant(SCENARIOS["circle"], "tuned")
    a = circle.simulate()
    b = circle.simulate(controller=dataclasses.replace(
        circle.make_controller(), step_rate_x=0.0, step_rate_y=0.0))
    np.testing.assert_array_equal(a["x"], b["x"])


def test_a_state_taken_during_a_shaped_step_continues_bit_for_bit():
    """get_state during the x step (the chain under way), set_state on a fresh
    controller of the same parameters: the same commands from there on."""
    sc = with_variant(SCENARIOS["vcca2015-fig3"], "tuned").with_overrides(stop=3.0)
    rows = sc.simulate()
    X = np.column_stack([rows[n] for n in ("x", "x_dot", "y", "y_dot", "z", "z_dot", "phi",
                                           "phi_dot", "theta", "theta_dot", "psi",
                                           "psi_dot")])
    Y = np.column_stack([rows[n] for n in ("x_ref", "y_ref", "z_ref", "psi_ref")])
    a = sc.make_controller()
    for k in range(150):                      # the x step at 1 s is half flown at 1.5 s
        a.step(X[k], Y[k])
    assert any(abs(v) > 0.1 for v in np.ravel(a.get_state()["additions"][7][1]))
    b = sc.make_controller()
    b.set_state(a.get_state())
    for k in range(150, 300):
        np.testing.assert_array_equal(a.step(X[k], Y[k]).u, b.step(X[k], Y[k]).u)
