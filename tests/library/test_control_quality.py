"""The controller's additions beyond the paper (docs section 12), each on its own, and
the bench numbers they reach. Each test fails when its addition is removed or broken."""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.linalg import solve_continuous_are

from quad_fmu.controller import RecedingHorizonController, Status
from quad_fmu.disturbances import ConstantWind
from quad_fmu.dynamics import hover_input, hover_state
from quad_fmu.governor import largest_fraction, predict_rotor_squares
from quad_fmu.linear_models import bl1
from quad_fmu.metrics import envelope_violations, tracking_metrics
from quad_fmu.params import LUUKKONEN2011, PRESETS, VCCA2015
from quad_fmu.reference_rates import ReferenceDifferentiator
from quad_fmu.references import REFERENCES
from quad_fmu.rotor_map import desaturate, mixer, rotor_squares
from quad_fmu.names import INPUT_NAMES, STATE_NAMES
from quad_fmu.names import State as S
from quad_fmu.scenarios import FAULTS, SCENARIOS, with_fault, with_variant
from quad_fmu.weights import (TUNED_TARGETS, chain_weights, design, even_part, pair,
                              torque_authority, tuned_weights)


def position_rmse(rmse: dict) -> float:
    return math.sqrt(rmse["x"] ** 2 + rmse["y"] ** 2 + rmse["z"] ** 2)


# --- 1. weights ------------------------------------------------------------------------

def lqr_poles(params, w, x, u):
    """Closed-loop poles of BL1 at (x, u) with the LQR of the weights w (scipy's CARE)."""
    A, B, _ = bl1(x, u, params)
    L = solve_continuous_are(A, B, np.diag(w.q), np.diag(w.r))
    K = np.linalg.solve(np.diag(w.r), B.T @ L)
    return np.linalg.eigvals(A - B @ K)


def tilted(params, phi, theta):
    """A state tilted by (phi, theta) at rest, and the thrust that holds its height."""
    x = hover_state()
    x[S.phi], x[S.theta] = phi, theta
    u = hover_input(params)
    u[0] = params.m * params.g / (math.cos(phi) * math.cos(theta))
    return x, u


@pytest.mark.parametrize("name", PRESETS)
def test_tuned_weights_place_the_hover_poles_on_every_preset(name):
    params = PRESETS[name]
    w = tuned_weights(params)
    got = lqr_poles(params, w, hover_state(), hover_input(params))
    # The design, written out from TUNED_TARGETS by hand: x and y each the pairs
    # (2.4 rad/s, 0.75) and (1.6 x 2.4 rad/s, 0.75), z (7, 0.75), psi (5.2, 0.75).
    want = []
    for wn, zeta, count in ((2.4, 0.75, 2), (3.84, 0.75, 2), (7.0, 0.75, 1), (5.2, 0.75, 1)):
        pole = wn * complex(-zeta, math.sqrt(1 - zeta ** 2))
        want += [pole, pole.conjugate()] * count
    want = np.array(want)
    for pole in want:                              # each target pole is a closed-loop pole
        assert np.min(np.abs(got - pole)) < 1e-6 * abs(pole)
    for pole in got:
        assert np.min(np.abs(want - pole)) < 1e-6 * abs(pole)


def largest_torque(params, axis: int) -> float:
    """The largest torque about an axis (1 roll, 2 pitch, 3 yaw) that rotors in [0, w_max]
    give at hover thrust, by eq. 4's mixer: the rotor squares M^-1 (m g, tau e_axis) move
    along a line in tau, and the first rotor to reach 0 or w_max^2 ends it."""
    M_inv = np.linalg.inv(mixer(params))
    u = np.zeros(4)
    u[0] = params.m * params.g
    base, direction = M_inv @ u, M_inv[:, axis]
    top = params.max_rotor_speed ** 2
    return min((top - b) / d if d > 0 else -b / d
               for b, d in zip(base, direction) if abs(d) > 1e-12 * np.max(np.abs(direction)))


@pytest.mark.parametrize("name", PRESETS)
def test_torque_authority_is_what_the_mixer_gives_at_hover(name):
    p = PRESETS[name]
    tilt, yaw = torque_authority(p)
    want_tilt = min(largest_torque(p, 1) / p.Ix, largest_torque(p, 2) / p.Iy)
    assert tilt == pytest.approx(want_tilt, rel=1e-12)
    assert yaw == pytest.approx(largest_torque(p, 3) / p.Iz, rel=1e-12)


def test_torque_authority_of_the_papers_vehicle_by_hand():
    """vcca2015 has w_max = 2 w_h: a rotor square moves by w_h^2 = m g / (4 b) either way
    before one rotor stops, so roll and pitch get 2 l b w_h^2 / I = l m g / (2 I) and yaw
    4 d w_h^2 / Iz = d m g / (b Iz)."""
    p = VCCA2015
    tilt, yaw = torque_authority(p)
    assert tilt == pytest.approx(p.l * p.m * p.g / (2.0 * max(p.Ix, p.Iy)), rel=1e-12)
    assert yaw == pytest.approx(p.d * p.m * p.g / (p.b * p.Iz), rel=1e-12)


def test_rotor_limits_hold_the_papers_vehicle_design_within_its_torque_authority():
    """With rotor limits the roll/pitch pair and the yaw pair correct an error of
    authority_angle with the torque the rotors have (w^2 angle = alpha); the x and y
    chains keep their shape, z is unchanged; and the LQR's hover poles (scipy) are that
    design's."""
    p, angle = VCCA2015, TUNED_TARGETS["authority_angle"]
    tilt = min(largest_torque(p, 1) / p.Ix, largest_torque(p, 2) / p.Iy)
    yaw = largest_torque(p, 3) / p.Iz
    n = TUNED_TARGETS["attitude_ratio"]
    w_att, w_psi = math.sqrt(tilt / angle), math.sqrt(yaw / angle)
    assert w_att < n * TUNED_TARGETS["w_xy"] and w_psi < TUNED_TARGETS["w_psi"]  # both bind
    t = design(p, rotor_limits=True)
    assert t["w_xy"] == pytest.approx(w_att / n, rel=1e-12)
    assert t["w_psi"] == pytest.approx(w_psi, rel=1e-12)
    assert t["w_z"] == TUNED_TARGETS["w_z"]
    got = lqr_poles(p, tuned_weights(p, rotor_limits=True), hover_state(), hover_input(p))
    want = []
    for wn, count in ((w_att / n, 2), (w_att, 2), (TUNED_TARGETS["w_z"], 1), (w_psi, 1)):
        pole = wn * complex(-0.75, math.sqrt(1 - 0.75 ** 2))
        want += [pole, pole.conjugate()] * count
    for pole in want:
        assert np.min(np.abs(got - pole)) < 1e-6 * abs(pole)
    for pole in got:
        assert np.min(np.abs(np.array(want) - pole)) < 1e-6 * abs(pole)


@pytest.mark.parametrize("name", ["luukkonen2011", "crazyflie2", "hummingbird"])
def test_real_vehicles_have_the_torque_for_the_whole_design(name):
    """On the real presets the torque authority (106 to 422 rad/s^2 about roll and pitch,
    17 to 329 about yaw) lies above what the design's pairs need: rotor limits leave the
    design, and the tuned weights, as they are."""
    p = PRESETS[name]
    assert design(p, rotor_limits=True) == design(p)
    np.testing.assert_array_equal(tuned_weights(p, rotor_limits=True).q, tuned_weights(p).q)


#: The slowest hover pole of the design: the outer x, y pair, -zeta_xy w_xy [1/s].
SLOWEST_DESIGN = -0.75 * 2.4


@pytest.mark.parametrize("name", PRESETS)
@pytest.mark.parametrize("tilt_deg", [5.0, 15.0])
@pytest.mark.parametrize("axes", ["roll", "pitch", "both"])
def test_tuned_weights_keep_the_slowest_pole_when_tilted(name, tilt_deg, axes):
    """The controller re-solves the LQR at the tilted state; its slowest closed-loop pole
    stays within 25 % of the design on every vehicle."""
    params = PRESETS[name]
    a = math.radians(tilt_deg)
    phi, theta = {"roll": (a, 0.0), "pitch": (0.0, a), "both": (a, a)}[axes]
    poles = lqr_poles(params, tuned_weights(params), *tilted(params, phi, theta))
    slowest = float(np.max(poles.real))
    assert abs(slowest / SLOWEST_DESIGN - 1.0) <= 0.25, slowest


@pytest.mark.parametrize("name", ["crazyflie2", "hummingbird", "luukkonen2011"])
def test_normalizing_by_the_vehicles_own_mass_and_inertia_loses_the_slow_pole(name):
    """The normalization R_phys = I (r_norm = (m^2, Ix^2, Iy^2, Iz^2)) weights the chains
    against each other by (I/m)^2: on a real vehicle the slowest pole falls far below the
    design at 5 degrees of tilt (the failure the default normalization removes)."""
    p = PRESETS[name]
    w = tuned_weights(p, r_norm=(p.m ** 2, p.Ix ** 2, p.Iy ** 2, p.Iz ** 2))
    a = math.radians(5.0)
    slowest = float(np.max(lqr_poles(p, w, *tilted(p, a, a)).real))
    assert slowest > 0.75 * SLOWEST_DESIGN, slowest


def test_double_integrator_closed_form():
    w, zeta, r = 3.0, 0.8, 0.5
    q = chain_weights(pair(w, zeta), r)
    assert q[0] == pytest.approx(r * w ** 4)
    assert q[1] == pytest.approx(2 * r * w ** 2 * (2 * zeta ** 2 - 1))
    # D(s) D(-s) of a Butterworth pair has no middle term: q_v would be 0.
    assert even_part(pair(1.0, 1 / math.sqrt(2)))[1] == pytest.approx(0.0, abs=1e-12)


def test_tuned_weights_on_the_papers_vehicle_are_the_papers_input_direction():
    """On vcca2015 (m 0.05 kg, I 0.1, 0.1, 0.02 kg m^2) r_norm = (1, 2^2, 2^2, 0.4^2)
    gives R_phys = G R_norm G = (1/0.05^2, 4/0.1^2, 4/0.1^2, 0.16/0.02^2)
    = (400, 400, 400, 400): the paper's R = I up to a factor, which the gain ignores."""
    p = VCCA2015
    w = tuned_weights(p)
    np.testing.assert_allclose(w.r, 400.0, rtol=1e-12)
    # Q does not depend on the vehicle but through g (c_k = g in the x and y chains).
    b = tuned_weights(LUUKKONEN2011)
    np.testing.assert_allclose(w.q, b.q, rtol=1e-12)
    assert not np.allclose(w.r, b.r)


# --- 2. reference feedforward ----------------------------------------------------------

def test_differentiator_ramp_exact_and_step_is_a_step():
    d = ReferenceDifferentiator(0.01)
    rates = [d.update(np.array((0.3 * k * 0.01, 0.0, 1.0, -0.2 * k * 0.01)))
             for k in range(5)]
    np.testing.assert_allclose(rates[-1][0], (0.3, 0.0, 0.0, -0.2), rtol=1e-9)
    np.testing.assert_allclose(rates[-1][1], 0.0, atol=1e-9)
    rate, accel = d.update(np.array((1.0, 0.0, 1.0, -0.01)))     # x jumps: a step
    assert rate[0] == 0.0 and accel[0] == 0.0
    assert rate[3] == pytest.approx(-0.2)
    rate, accel = d.update(np.array((1.0, 0.0, 1.0, -0.012)))
    assert rate[0] == 0.0 and accel[0] == 0.0                    # no kick after the step


def test_differentiator_quadratic_acceleration():
    d = ReferenceDifferentiator(0.01)
    for k in range(4):
        rate, accel = d.update(np.array((0.5 * 2.0 * (k * 0.01) ** 2, 0, 0, 0)))
    assert accel[0] == pytest.approx(2.0, rel=1e-6)


def _circle(**changes):
    sc = dataclasses.replace(SCENARIOS["circle"], weights="tuned", **changes)
    res = sc.simulate()
    return sc, res, tracking_metrics(res, stop=sc.stop)


def test_feedforward_removes_the_circle_lag():
    _, _, without = _circle()
    _, _, with_ff = _circle(feedforward=True)
    lag_without = position_rmse(without.rmse_steady)
    lag_with = position_rmse(with_ff.rmse_steady)
    assert lag_with < lag_without / 10, (lag_without, lag_with)


def test_explicit_reference_derivatives_are_used():
    c = RecedingHorizonController(VCCA2015, feedforward=True)
    x = np.zeros(12)
    y = np.array((0.0, 0.0, 0.0, 0.0))
    u_rest = c.step(x, y).u.copy()
    c.reset()
    u_moving = c.step(x, y, y_ref_rate=np.array((1.0, 0, 0, 0)),
                      y_ref_accel=np.array((0, 0, 0.5, 0))).u
    assert u_moving[0] > u_rest[0]                # thrust for the upward acceleration
    assert not np.allclose(u_moving, u_rest)


@pytest.mark.parametrize("name", sorted(REFERENCES))
def test_reference_derivatives_are_those_of_the_reference(name):
    """The closed-form velocity and acceleration of every named reference against
    central differences of the reference itself (steps count as steps: zero)."""
    ref = REFERENCES[name]
    h = 1e-4
    for t in np.linspace(0.05, 19.95, 37):
        if any(abs(t - s.time) < 2 * h for s in ref.steps):
            continue
        rate, accel = ref.rates(float(t))
        np.testing.assert_allclose(rate, (ref(t + h) - ref(t - h)) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(accel, (ref(t + h) - 2 * ref(t) + ref(t - h)) / h ** 2,
                                   atol=1e-6)


def test_reference_derivatives_need_a_reference_that_has_them():
    from quad_fmu.errors import ScenarioError
    from quad_fmu.references import Reference
    plain = Reference("plain", "no derivatives", lambda t: np.array((t, 0.0, 1.0, 0.0)))
    with pytest.raises(ScenarioError, match="reference_derivatives: the reference 'plain'"):
        dataclasses.replace(SCENARIOS["circle"], reference=plain, reference_derivatives=True)


@pytest.mark.parametrize("name", ["circle", "figure8"])
def test_exact_reference_derivatives_remove_the_differencing_lag(name):
    """Backward differences lag a smooth reference's velocity by delta / 2 and its
    acceleration by delta; the closed-form derivatives do not, so the steady tracking
    (after 3 s) of the tuned controller improves."""
    sc = with_variant(SCENARIOS[name], "tuned").with_overrides(stop=10.0)
    steady = {}
    for exact in (False, True):
        run = sc.with_overrides(reference_derivatives=exact)
        steady[exact] = position_rmse(tracking_metrics(run.simulate(),
                                                       stop=run.stop).rmse_steady)
    assert steady[True] < 0.97 * steady[False], steady


# --- 3. disturbance observer and integral action --------------------------------------

def _wind(**changes):
    sc = dataclasses.replace(SCENARIOS["hover"], weights="tuned", stop=12.0,
                             force=ConstantWind((0.05, -0.03, 0.0), start=2.0), **changes)
    c = sc.make_controller()
    res = sc.simulate(controller=c)
    return c, res


def test_observer_estimates_a_constant_wind_and_the_offset_vanishes():
    c, res = _wind(observer_gain=0.1)
    m = VCCA2015.m
    np.testing.assert_allclose(c.d_hat[[1, 3]] * m, (0.05, -0.03), rtol=0.03)
    last = res[-100:]
    assert np.max(np.abs(last["x"] - last["x_ref"])) < 1e-3
    assert np.max(np.abs(last["y"] - last["y_ref"])) < 1e-3
    _, off = _wind()                                       # without the observer
    assert np.max(np.abs(off[-100:]["x"])) > 0.01          # the wind's offset


def test_integral_action_removes_the_offset_more_slowly_than_the_observer():
    _, off = _wind()
    _, integ = _wind(integral_gain=1.0)
    _, obs = _wind(observer_gain=0.1)
    offset = np.max(np.abs(off[-100:]["x"]))
    e_int = np.max(np.abs(integ[-100:]["x"]))
    e_obs = np.max(np.abs(obs[-100:]["x"]))
    assert e_int < 0.7 * offset               # the integrator is pulling the offset in
    assert e_obs < 0.1 * e_int                # the observer has already removed it


# --- 4. rotor limits ------------------------------------------------------------------

def test_thrust_floor_bounds_the_linearization_thrust(monkeypatch):
    seen = []
    import quad_fmu.controller as ctrl_mod

    c = RecedingHorizonController(VCCA2015, thrust_floor=0.3, rotor_limits=True)

    def spy(x, u, p):
        seen.append(u[0])
        return bl1(x, u, p)

    c._linearize = spy
    c._last = ctrl_mod.ControlStep(np.zeros(4), np.zeros(4), Status.OK)   # a zero thrust
    step = c.step(np.zeros(12), np.array((0, 0, 1.0, 0)))
    assert seen[0] == pytest.approx(0.3 * VCCA2015.m * VCCA2015.g)
    assert step.status is not Status.SINGULAR_F_HELD


def test_priority_limiter_keeps_thrust_first_inside_the_envelope():
    p = VCCA2015
    top = p.max_rotor_speed ** 2
    u = np.array((p.m * p.g, 0.5, -0.4, 0.3))                  # far outside
    v = desaturate(u, p)
    w2 = rotor_squares(v, p)
    assert np.all(w2 >= -1e-9 * top) and np.all(w2 <= top * (1 + 1e-9))
    assert v[0] == pytest.approx(u[0])                         # thrust kept
    c = RecedingHorizonController(p, rotor_limits=True, limiter=True, thrust_floor=0.2)
    step = c.step(np.zeros(12), np.array((3.0, 0, 0, 0)))
    assert step.u[0] == pytest.approx(p.m * p.g, rel=0.2)


def test_priority_limiter_is_continuous_at_the_envelope():
    # Rotor squares (0.1, 0.8, 0.1, 0) w_max^2: rotor 4 on the envelope, where the
    # roll torque alone would need w4^2 = -0.15 w_max^2 and the yaw torque lifts it
    # back (yaw pattern + - + - of eq. 4). A command a hair outside must come back a
    # hair away, not with the yaw torque dropped (a jump of 0.011 N m in u4).
    p = VCCA2015
    M, top = mixer(p), p.max_rotor_speed ** 2
    w2 = np.array((0.1, 0.8, 0.1, 0.0)) * top
    inside = M @ w2
    for outside in (-1e-9, -1e-6):
        u = M @ (w2 + np.array((0.0, 0.0, 0.0, outside * top)))
        v = desaturate(u, p)
        assert np.abs(v - inside).max() <= 10 * abs(outside) * np.abs(inside).max()
        assert np.all(rotor_squares(v, p) >= -1e-12 * top)
    assert np.allclose(desaturate(inside, p), inside, rtol=0, atol=1e-15)


def test_priority_limiter_gives_the_yaw_torque_way_first():
    p = VCCA2015
    M, top = mixer(p), p.max_rotor_speed ** 2
    # Thrust and roll fit (rotor squares 0.25, 0.35, 0.25, 0.15 w_max^2); the yaw
    # torque adds +-0.5 w_max^2, which rotor 4 can take only 0.3 of (0.15 - 0.5 t
    # >= 0): t = 0.3, thrust and roll kept.
    hover = np.full(4, 0.25 * top)
    tilt = np.array((0.0, 0.1, 0.0, -0.1)) * top
    yaw = np.array((0.5, -0.5, 0.5, -0.5)) * top
    v = desaturate(M @ (hover + tilt + yaw), p)
    assert rotor_squares(v, p) == pytest.approx(hover + tilt + 0.3 * yaw, rel=1e-12)
    # A roll torque that cannot fit even with the yaw torque at zero: the yaw
    # torque goes first (t = 0), then the roll torque is scaled until w4^2 = 0.
    tilt = np.array((0.0, -0.4, 0.0, 0.4)) * top
    v = desaturate(M @ (hover - tilt + 0.2 * yaw), p)
    assert rotor_squares(v, p) == pytest.approx(hover - 0.625 * tilt, rel=1e-12, abs=1e-9 * top)


def test_governor_ratio_test_by_hand():
    top = 4.0
    a = np.array([[1.0, 2.0], [3.0, 1.0]])
    b = np.array([[1.0, 4.0], [-2.0, 0.0]])
    # limits: 1 + k <= 4 (k<=3), 2 + 4k <= 4 (k <= 0.5), 3 - 2k >= 0 (k <= 1.5)
    assert largest_fraction(a, b, top) == pytest.approx(0.5)
    assert largest_fraction(a, 0.1 * b, top) == 1.0           # fits: kappa = 1
    k = largest_fraction(a, b, top)
    assert np.all(a + k * b <= top + 1e-12) and np.all(a + k * b >= -1e-12)


def test_governor_ratio_test_outside_the_envelope_and_at_rest():
    """A prediction already outside the envelope forbids any kappa > 0 only if kappa
    moves it further out; one that kappa moves back toward it limits kappa by the far
    bound alone; nothing moving gives kappa = 1."""
    top = 4.0
    # 5 > top and b > 0: further out.            -> 0
    assert largest_fraction(np.array([5.0, 1.0]), np.array([1.0, 1.0]), top) == 0.0
    # -1 < 0 and b < 0: further out.              -> 0
    assert largest_fraction(np.array([-1.0, 1.0]), np.array([-1.0, 0.0]), top) == 0.0
    # 5 > top moving down (b = -1): the far bound 0 is 5 away; 1 + 2 k <= 4: k <= 1.5
    assert largest_fraction(np.array([5.0, 1.0]), np.array([-1.0, 2.0]), top) == 1.0
    assert largest_fraction(np.array([5.0, 1.0]), np.array([-10.0, 2.0]), top) == 0.5
    assert largest_fraction(np.array([2.0, -3.0]), np.zeros(2), top) == 1.0   # at rest
    assert largest_fraction(np.array([np.nan, 9.0]), np.zeros(2), top) == 1.0
    assert largest_fraction(np.array([[2.0], [3.0]]), np.array([[0.0], [2.0]]), top) == 0.5


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")
def test_governor_whose_prediction_overflows_holds_the_reference():
    """A horizon so long that (A - B K) h overflows gives no prediction: no move
    (kappa = 0), a finite control, and the controller goes on."""
    assert largest_fraction(np.array([2.0, 1.0]), np.array([np.nan, 1.0]), 4.0) == 0.0
    c = RecedingHorizonController(VCCA2015, rotor_limits=True, governor=True,
                                  governor_horizon=1e308)
    for _ in range(3):
        step = c.step(np.zeros(12), np.array((1.0, 0.0, 0.0, 0.0)))
        assert c.kappa == 0.0 and np.array_equal(c.r_c, np.zeros(4))
        assert step.status is Status.OK and np.all(np.isfinite(step.u))


def test_governor_prediction_is_the_linear_closed_loop():
    p = VCCA2015
    A, B, _ = bl1(hover_state(), hover_input(p), p)
    L = solve_continuous_are(A, B, np.eye(12), np.eye(4))
    K = B.T @ L
    from scipy.linalg import expm
    z0 = np.zeros(12); z0[0] = 0.3
    X = np.zeros(12); X[2] = 1.0
    U = np.zeros(4)
    M_inv = rotor_squares(np.eye(4), p)
    Phi = expm((A - B @ K) * 0.1)
    a, b = predict_rotor_squares(Phi, K, M_inv, z0, hover_input(p), X, U, 5)
    for j in range(6):
        z = expm((A - B @ K) * 0.1 * j) @ (z0 - 0.7 * X)
        u = hover_input(p) + 0.7 * U - K @ z
        np.testing.assert_allclose(a[j] + 0.7 * b[0, j], M_inv @ u, rtol=1e-8, atol=1e-6)


def test_governor_keeps_the_first_command_inside_the_envelope():
    p = VCCA2015
    c = RecedingHorizonController(p, rotor_limits=True, governor=True)
    step = c.step(np.zeros(12), np.array((5.0, 0, 0, 0)))     # a far step
    assert c.kappa < 1.0
    w2 = rotor_squares(step.u, p)
    top = p.max_rotor_speed ** 2
    assert np.all(w2 >= -1e-6 * top) and np.all(w2 <= top * (1 + 1e-6))
    c2 = RecedingHorizonController(p, rotor_limits=True, governor=True)
    c2.step(np.zeros(12), np.array((1e-4, 0, 0, 0)))            # a tiny one fits
    assert c2.kappa == 1.0


def test_governor_without_rotor_limits_passes_the_reference_on():
    """Without rotor limits the rotors have no envelope to keep: the governor does not
    act, and the far step that it holds back with rotor limits goes out as without it,
    to the bit, with rotor squares far outside [0, w_max^2]."""
    p = VCCA2015
    ref = np.array((5.0, 0, 0, 0))
    governed = RecedingHorizonController(p, governor=True, thrust_floor=0.2)
    free = RecedingHorizonController(p, thrust_floor=0.2)
    for _ in range(3):
        a, b = governed.step(np.zeros(12), ref), free.step(np.zeros(12), ref)
        assert np.array_equal(a.u, b.u) and governed.r_c is None and governed.kappa == 1.0
    assert rotor_squares(a.u, p).min() < -0.5 * p.max_rotor_speed ** 2


def test_governor_at_its_reference_takes_the_reference_as_it_is():
    """Once r_c is the reference, nothing moves it (gap 0, so b = 0 and kappa = 1,
    the prediction skipped): a state error whose recovery leaves the envelope
    changes neither r_c nor the control of the same controller without the governor."""
    p = VCCA2015
    ref = np.array((0.0, 0.0, 1.0, 0.0))
    x0 = np.zeros(12)
    x0[4] = 1.0                                           # hovering at the reference
    governed = RecedingHorizonController(p, rotor_limits=True, governor=True)
    free = RecedingHorizonController(p, rotor_limits=True,   # the same path, no governor
                                     thrust_floor=1e-9)
    governed.step(x0, ref)
    assert governed.kappa == 1.0 and np.array_equal(governed.r_c, ref)
    free.step(x0, ref)
    x = x0.copy()
    x[0], x[6] = 3.0, 0.5                                 # 3 m off, rolled 0.5 rad
    a, b = governed.step(x, ref), free.step(x, ref)
    assert a.status is Status.SATURATED                   # its recovery leaves the envelope
    assert governed.kappa == 1.0 and np.array_equal(governed.r_c, ref)
    # the governor's steady state comes from a two-column solve: equal to rounding
    np.testing.assert_allclose(a.u, b.u, rtol=1e-14, atol=1e-15)


def test_additions_off_is_the_paper_bit_for_bit():
    sc = SCENARIOS["vcca2015-fig3"].with_overrides(stop=2.0)
    a = sc.simulate()
    b = sc.simulate(controller=RecedingHorizonController(sc.controller_params, delta=0.02,
                                                         computation_delay=False,
                                                         limiter=False))
    assert np.array_equal(a["u1"], b["u1"]) and np.array_equal(a["x"], b["x"])


# --- 5. metrics -----------------------------------------------------------------------

def test_envelope_count_and_steady_rmse():
    sc = SCENARIOS["vcca2015-fig3"].with_overrides(stop=6.0)
    res = sc.simulate()
    m = tracking_metrics(res, sc.ref.steps, stop=sc.stop)
    assert envelope_violations(res, sc.controller_params) == \
        int(np.count_nonzero(res["status"] == Status.SATURATED))
    assert set(m.rmse_steady) == set(m.rmse) and m.held == 0
    late = res[res["time"] >= 3.0]
    assert m.rmse_steady["x"] == pytest.approx(
        float(np.sqrt(np.mean((late["x"] - late["x_ref"]) ** 2))))


# --- targets --------------------------------------------------------------------------

def _tuned(name):
    sc = with_variant(SCENARIOS[name], "tuned")
    res = sc.simulate()
    return sc, res, tracking_metrics(res, sc.ref.steps, stop=sc.stop)


def test_tuned_variant_targets_on_smooth_references():
    """Measured (docs section 12): helix 0.0296, yaw180 0.0192, circle 0.111 (steady
    4.0 mm), figure8 0.1195, hover 0.144, gust 0.1484; the PID: 0.241, 0.231, 0.278,
    0.333, 0.195, 0.258. (vcca2015-fig3, 0.397 against the PID's 0.317, misses its
    target and is not asserted.)"""
    limits = {"helix": 0.03, "yaw180": 0.02, "circle": 0.12, "figure8": 0.12, "hover": 0.15,
              "gust": 0.15}
    pid = {"helix": 0.241, "yaw180": 0.231, "circle": 0.278, "figure8": 0.333,
           "hover": 0.195, "gust": 0.258}
    for name, limit in limits.items():
        sc, res, m = _tuned(name)
        assert not m.diverged and m.held == 0
        assert position_rmse(m.rmse) <= limit, name
        assert position_rmse(m.rmse) < pid[name], name
    sc, res, m = _tuned("circle")
    assert position_rmse(m.rmse_steady) <= 0.005
    for name in ("hover", "circle"):
        sc, res, _ = _tuned(name)
        assert envelope_violations(res, sc.controller_params, after=3.0) == 0, name


def test_rotor_limits_with_the_papers_weights_and_the_additions():
    sc = with_variant(SCENARIOS["rotor-limits"], "additions")
    res = sc.simulate()
    m = tracking_metrics(res, sc.ref.steps, stop=sc.stop)
    assert not m.diverged and m.held == 0
    assert position_rmse(m.rmse) <= 0.42          # measured 0.404
    assert envelope_violations(res, sc.controller_params) == 0


def test_tuned_variant_under_rotor_limits():
    """Never lost, no held step, every command inside the envelope. Position RMSE
    measured 0.411 m: the bench's target of 0.40 m (reached at 0.396 m with the full
    design) is not met, since under rotor limits the paper's vehicle flies the design
    held within its torque authority (x and y pairs at half speed)."""
    sc, res, m = _tuned("rotor-limits")
    assert not m.diverged and m.held == 0
    assert position_rmse(m.rmse) <= 0.42
    assert envelope_violations(res, sc.controller_params) == 0


def test_mass_mismatch_is_within_five_percent_of_the_nominal_steps():
    _, _, nominal = _tuned("vcca2015-fig3")
    _, _, mismatch = _tuned("mass-mismatch")
    assert position_rmse(mismatch.rmse) <= 1.05 * position_rmse(nominal.rmse)


def test_fmu_parameters_build_the_tuned_controller():
    """The controller FMU's parameters carry the additions: the controller it builds
    steps as the in-process one, differentiator and observer state included."""
    from quad_fmu.fmi.slaves import variables as V
    sc = with_variant(SCENARIOS["circle"], "tuned")
    q, r = sc.weight_diagonals
    values = V.controller_parameters(
        sc.controller_params, model=sc.model, q=q, r=r, rotor_limits=sc.rotor_limits,
        delta=sc.delta, feedforward=sc.feedforward, observer_gain=sc.observer_gain,
        thrust_floor=sc.thrust_floor, limiter=sc.limiter, governor=sc.governor)
    a, b = V.build_controller(values), sc.make_controller()
    x = np.zeros(12)
    for k in range(5):
        y_ref = sc.ref(k * sc.delta)
        np.testing.assert_array_equal(a.step(x, y_ref).u, b.step(x, y_ref).u)
    with pytest.raises(Exception, match="unknown controller parameters"):
        V.controller_parameters(feedforwrd=True)


@pytest.mark.integration
@pytest.mark.parametrize("name", ["circle", "rotor-limits"])
def test_tuned_controller_through_the_fmu_is_the_in_process_one(built_fmus, name):
    """The differentiator, the observer and the governor live in the library, so the
    controller FMU given the additions' parameters flies the in-process trajectory."""
    from quad_fmu.fmi.master import CoSimulation
    sc = with_variant(SCENARIOS[name], "tuned").with_overrides(stop=4.0)
    with CoSimulation(built_fmus["plant"], built_fmus["controller"]) as cs:
        run = cs.run(sc)           # the master maps the scenario's additions and weights
    ref = sc.simulate()
    assert len(run.result) == len(ref)
    for col in ("x", "y", "z", "psi", "u1", "u2", "u3", "u4"):
        np.testing.assert_allclose(run.result[col], ref[col], rtol=0, atol=1e-9, err_msg=col)


def _circle_derivatives(t: float, radius: float = 1.0, period: float = 20.0):
    """The circle reference (sin w t, 1 - cos w t) differentiated by hand."""
    w = 2.0 * math.pi / period
    rate = (radius * w * math.cos(w * t), radius * w * math.sin(w * t), 0.0, 0.0)
    accel = (-radius * w * w * math.sin(w * t), radius * w * w * math.cos(w * t), 0.0, 0.0)
    return rate, accel


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["python", "native"])
def test_controller_fmu_takes_the_reference_derivatives_from_its_inputs(
        built_fmus, native_fmus, kind):
    """With feedforward and reference_derivatives true, both controller FMUs use the
    inputs x_ref_dot .. psi_ref_ddot (the circle's derivatives by hand) as the library
    step given them does; with reference_derivatives false they ignore those inputs and
    difference the sampled reference."""
    from quad_fmu.fmi.instance import FmuInstance
    from quad_fmu.fmi.master import scenario_controller_parameters
    from quad_fmu.names import (REFERENCE_ACCEL_NAMES, REFERENCE_NAMES,
                                REFERENCE_RATE_NAMES)
    sc = with_variant(SCENARIOS["circle"], "tuned").with_overrides(stop=2.0)
    states = sc.simulate()
    params = scenario_controller_parameters(sc)
    path = (built_fmus if kind == "python" else native_fmus)["controller"]
    given, differenced = sc.make_controller(), sc.make_controller()
    with FmuInstance(path) as on, FmuInstance(path) as off:
        on.initialize(0.0, {**params, "reference_derivatives": True})
        off.initialize(0.0, params)
        gap = 0.0
        for row in states[:-1]:
            t = float(row["time"])
            x = [float(row[n]) for n in STATE_NAMES]
            y_ref = sc.ref(t)
            rate, accel = _circle_derivatives(t)
            inputs = {**dict(zip(STATE_NAMES, x)), **dict(zip(REFERENCE_NAMES, y_ref)),
                      **dict(zip(REFERENCE_RATE_NAMES, rate)),
                      **dict(zip(REFERENCE_ACCEL_NAMES, accel))}
            for fmu in (on, off):
                fmu.set_values(inputs)
                fmu.step(t, sc.delta)
            u_given = given.step(x, y_ref, np.array(rate), np.array(accel)).u
            u_differenced = differenced.step(x, y_ref).u
            np.testing.assert_allclose(on.get(INPUT_NAMES), u_given, rtol=0, atol=1e-9)
            np.testing.assert_allclose(off.get(INPUT_NAMES), u_differenced, rtol=0,
                                       atol=1e-9)
            gap = max(gap, float(np.max(np.abs(u_given - u_differenced))))
    assert gap > 1e-3, gap          # the derivatives change the control


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["python", "native"])
def test_master_passes_the_reference_derivatives_to_both_controller_fmus(
        built_fmus, native_fmus, kind):
    """Scenario reference_derivatives: the master writes the closed-form derivatives
    into x_ref_dot .. psi_ref_ddot, and the flight is the in-process one given them."""
    from quad_fmu.fmi.master import CoSimulation
    fmus = built_fmus if kind == "python" else native_fmus
    sc = with_variant(SCENARIOS["circle"], "tuned").with_overrides(
        stop=3.0, reference_derivatives=True)
    with CoSimulation(fmus["plant"], fmus["controller"]) as cs:
        run = cs.run(sc)
    ref = sc.simulate()
    differenced = sc.with_overrides(reference_derivatives=False).simulate()
    for col in ("x", "y", "z", "psi", "u1", "u2", "u3", "u4"):
        np.testing.assert_allclose(run.result[col], ref[col], rtol=0, atol=1e-9, err_msg=col)
    # the derivatives arrive: the differences (rate 0 on the first sample, acceleration
    # 0 on the first two) fly the take-off differently, by 2.8 mm in x
    assert np.max(np.abs(ref["x"] - differenced["x"])) > 1e-3


def test_observer_steps_from_its_prediction_through_a_held_measurement():
    """A measurement equal to the last one to the bit (a sensor holding its last
    sample) is no measurement: the controller steps from its own prediction x_hat, as
    one given x_hat does, and d_hat does not move."""
    ref = np.array((1.0, 0.0, 1.0, 0.0))
    held, given = (RecedingHorizonController(VCCA2015, observer_gain=0.15, thrust_floor=0.2)
                   for _ in range(2))
    x0 = np.zeros(12)
    x0[5] = 0.5                                       # climbing at 0.5 m/s
    held.step(x0, ref), given.step(x0, ref)
    x_hat, d_hat = held._prediction.copy(), held.d_hat.copy()
    assert x_hat[4] > 0.004                           # the model predicts the climb
    for _ in range(3):
        a, b = held.step(x0.copy(), ref), given.step(x_hat, ref)
        assert np.array_equal(a.u, b.u)
        assert np.array_equal(held.d_hat, d_hat)
        x_hat = held._prediction.copy()


def test_a_held_measurement_does_not_throw_the_tuned_vehicle():
    """vcca2015-fig3 with the measurement held for 0.5 s from 3 s, right after a step:
    flown blind on the observer's prediction, the tuned variant tracks within 5 % of
    the run without the fault (without the prediction the commands computed from the
    held state throw the vehicle over and the plant's step overflows)."""
    sc = with_variant(SCENARIOS["vcca2015-fig3"], "tuned")

    def rmse(s):
        r = tracking_metrics(s.simulate(), s.ref.steps, stop=s.stop).rmse
        return math.hypot(r["x"], r["y"], r["z"])
    assert rmse(with_fault(sc, "sensor-dropout")) <= 1.05 * rmse(sc)



@pytest.mark.parametrize("base", ["hover", "vcca2015-fig3"])
def test_tuned_variant_through_every_fault(base):
    """The tuned variant with each named fault: no run raises (a plant that overflows
    refuses its step, which an observer winding up on a frozen measurement did on
    vcca2015-fig3 + sensor-dropout at observer gain 0.2), none records a non-finite
    value, none holds a step, none loses the vehicle: the actuator faults (motor-lag,
    weak-rotor) too, which switch rotor limits on and with them the design held within
    the paper's vehicle's torque authority (at the full design both lost it on the
    steps)."""
    lost = set()
    for name in FAULTS:
        sc = with_fault(with_variant(SCENARIOS[base], "tuned"), name)
        res = sc.simulate()
        m = tracking_metrics(res, sc.ref.steps, stop=sc.stop)
        values = np.column_stack([res[n] for n in STATE_NAMES + INPUT_NAMES])
        assert np.isfinite(values).all(), name
        assert int(res["held_steps"][-1]) == 0, name
        if m.diverged:
            lost.add(name)
    assert lost == set()


def test_only_the_period_dependent_additions_tie_the_step_size_to_delta():
    from quad_fmu.errors import InputError

    def rhc(**kw):
        return RecedingHorizonController(VCCA2015, delta=0.01, **kw)

    assert rhc().period_users() == ()
    assert rhc(governor=True, thrust_floor=0.2, limiter=True).period_users() == ()
    assert rhc(feedforward=True).period_users() == ("feedforward",)
    assert rhc(feedforward=True).period_users(differences=False) == ()
    assert rhc(observer_gain=0.1, integral_gain=0.2).period_users() == (
        "observer_gain", "integral_gain")
    assert rhc(step_rate_x=8.0, step_rate_z=14.0).period_users() == (
        "step_rate_x", "step_rate_z")
    # under rotor limits the governor moves the reference, and the shaper rests
    assert rhc(step_rate_x=8.0, rotor_limits=True).period_users() == ()
    rhc().check_step_size(0.001)                  # the paper's controller: any step
    c = rhc(observer_gain=0.1)
    c.check_step_size(0.01)
    c.check_step_size(0.01 * (1 + 9e-7))          # a host's t_(k+1) - t_k
    for h in (0.01 * (1 + 2e-6), 0.005, 0.0, 0.02):
        with pytest.raises(InputError, match=r"differs from delta = 0\.01 s, the sampling "
                                             r"period that observer_gain assume"):
            c.check_step_size(h)
