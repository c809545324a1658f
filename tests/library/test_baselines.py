"""The baselines at the receding-horizon controller's design poles, on every vehicle.

The hover poles are those of the continuous-time closed loop x_dot = f(x, u(x)) (the
controller's law evaluated without delay or sampling, through its ``command``
method), linearized by central differences (step 1e-6) at a hover away from the
origin and yawed, so that the position and yaw offsets and the rotation of the
horizontal chains by psi are part of what is checked. Their eigenvalues are compared
with the roots (numpy.roots) of the design polynomials built here from
:func:`quad_fmu.weights.pair` and :data:`quad_fmu.weights.TUNED_TARGETS`; measured
errors are about 1e-10 relative, the tolerance is 1e-7.

The tracking runs are in process (:func:`quad_fmu.simulate.simulate` with the
scenario's plant), the reference's closed-form derivatives passed explicitly
(``Scenario.simulate`` passes them to the receding-horizon controller only).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quad_fmu.baselines import (CascadedPID, HoverLQR, SE3Control, design_polynomials,
                                rotation_matrix)
from quad_fmu.controller import Status
from quad_fmu.dynamics import f
from quad_fmu.errors import ParameterError
from quad_fmu.metrics import envelope_violations, tracking_metrics
from quad_fmu.names import State as S
from quad_fmu.params import PRESETS
from quad_fmu.rotor_map import u_from_rotor_speeds
from quad_fmu.scenarios import SCENARIOS, on_vehicle
from quad_fmu.simulate import simulate
from quad_fmu.weights import TUNED_TARGETS, pair, tuned_weights

#: The hover the closed loops are linearized at: (x, y, z, psi) [m, m, m, rad].
Y_HOVER = np.array((0.5, -0.3, 1.0, 0.4))
ZERO4 = np.zeros(4)
POSITION = [S.x, S.y, S.z]
EULER = [S.phi, S.theta, S.psi]
EULER_RATES = [S.phi_dot, S.theta_dot, S.psi_dot]
POLE_TOLERANCE = 1e-7
OTHER_TARGETS = {"w_xy": 3.0, "zeta_xy": 0.6, "attitude_ratio": 2.0, "w_z": 5.0,
                 "zeta_z": 0.9, "w_psi": 4.0, "zeta_psi": 1.1}


def hover_state(y_hover: np.ndarray = Y_HOVER) -> np.ndarray:
    x = np.zeros(12)
    x[[S.x, S.y, S.z, S.psi]] = y_hover
    return x


def jacobian(fun, z0: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """Central-difference Jacobian of fun at z0."""
    cols = []
    for i in range(len(z0)):
        dz = np.zeros(len(z0))
        dz[i] = h
        cols.append((fun(z0 + dz) - fun(z0 - dz)) / (2.0 * h))
    return np.column_stack(cols)


def expected_poles(targets: dict, integral_ratio: float | None = None) -> np.ndarray:
    """Roots of D_xy (twice), D_z, D_psi; with the PID's integrator, D_xy (s + r w_xy)
    and D_z (s + r w_z)."""
    t = {**TUNED_TARGETS, **targets}
    D_xy = np.convolve(pair(t["w_xy"], t["zeta_xy"]),
                       pair(t["attitude_ratio"] * t["w_xy"], t["zeta_xy"]))
    D_z, D_psi = pair(t["w_z"], t["zeta_z"]), pair(t["w_psi"], t["zeta_psi"])
    if integral_ratio is not None:
        D_xy = np.convolve(D_xy, (1.0, integral_ratio * t["w_xy"]))
        D_z = np.convolve(D_z, (1.0, integral_ratio * t["w_z"]))
    return np.concatenate([np.roots(D_xy), np.roots(D_xy), np.roots(D_z), np.roots(D_psi)])


def pole_errors(eigenvalues: np.ndarray, expected: np.ndarray) -> np.ndarray:
    """|expected - nearest unmatched eigenvalue| / |expected|, one per expected root."""
    assert len(eigenvalues) == len(expected)
    left = list(eigenvalues)
    errors = []
    for e in expected:
        i = int(np.argmin([abs(e - v) for v in left]))
        errors.append(abs(e - left.pop(i)) / abs(e))
    return np.array(errors)


def assert_poles(J: np.ndarray, expected: np.ndarray, what: str) -> None:
    eig = np.linalg.eigvals(J)
    err = pole_errors(eig, expected)
    assert err.max() < POLE_TOLERANCE, (
        f"{what}: hover poles {np.sort_complex(eig)} are not the design poles "
        f"{np.sort_complex(expected)} (worst relative error {err.max():.2e})")


# --- 1. the design ---------------------------------------------------------------------

@pytest.mark.parametrize("name", PRESETS)
def test_design_polynomials_are_the_tuned_weights_poles(name):
    w = tuned_weights(PRESETS[name])
    D = design_polynomials()
    for chain, key in (("x", "xy"), ("y", "xy"), ("z", "z"), ("psi", "psi")):
        assert np.allclose(np.sort_complex(np.roots(D[key])), w.poles[chain], rtol=1e-12), chain


def test_rotation_matrix_is_the_models_convention():
    """R = Rz(psi) Ry(theta) Rx(phi) (scipy's intrinsic ZYX); its third column is the
    thrust direction of eq. 5."""
    p = PRESETS["hummingbird"]
    rng = np.random.default_rng(3)
    for _ in range(10):
        phi, theta, psi = rng.uniform(-1.2, 1.2, 3)
        R = rotation_matrix(phi, theta, psi)
        assert np.allclose(R, Rotation.from_euler("ZYX", (psi, theta, phi)).as_matrix(),
                           atol=1e-14)
        x = np.zeros(12)
        x[EULER] = phi, theta, psi
        xdot = f(x, np.array((p.m, 0.0, 0.0, 0.0)), p)       # thrust 1 N per kg
        accel = xdot[[S.x_dot, S.y_dot, S.z_dot]] + (0.0, 0.0, p.g)
        assert np.allclose(accel, R[:, 2], atol=1e-14)


def test_unknown_or_bad_targets_are_refused():
    p = PRESETS["crazyflie2"]
    for cls in (SE3Control, CascadedPID):
        with pytest.raises(ParameterError, match=r"unknown design target\(s\) \['w_x'\]"):
            cls(p, w_x=2.0)
        with pytest.raises(ParameterError, match="w_z must be positive and finite"):
            cls(p, w_z=-1.0)
        with pytest.raises(ParameterError, match="delta must be positive"):
            cls(p, 0.0)
        with pytest.raises(ParameterError, match="w_max must be positive"):
            cls(p, w_max=-5.0)
    with pytest.raises(ParameterError, match="integral_ratio must be positive"):
        CascadedPID(p, integral_ratio=0.0)
    # The LQR's input-weight lengths place no pole: accepted, and nothing changes.
    assert SE3Control(p, tilt_length=3.0).kR.tolist() == SE3Control(p).kR.tolist()


# --- 2. hover poles on every vehicle ---------------------------------------------------

@pytest.mark.parametrize("targets", [{}, OTHER_TARGETS], ids=["tuned", "other"])
@pytest.mark.parametrize("name", PRESETS)
def test_se3_hover_poles_are_the_design_poles(name, targets):
    p = PRESETS[name]
    c = SE3Control(p, **targets)
    x0 = hover_state()

    def loop(x):
        return f(x, c.command(x, Y_HOVER, ZERO4, ZERO4).u, p)

    assert np.abs(loop(x0)).max() < 1e-12, "hover at the reference is not an equilibrium"
    assert_poles(jacobian(loop, x0), expected_poles(targets), f"SE3Control on {name}")


@pytest.mark.parametrize("targets, ratio", [({}, 0.5), (OTHER_TARGETS, 0.3)],
                         ids=["tuned", "other"])
@pytest.mark.parametrize("name", PRESETS)
def test_pid_hover_poles_are_the_design_poles_and_its_integrators(name, targets, ratio):
    """The PID's loop has 15 states: the 12 of the vehicle and its three integrators
    xi (``integral``), xi_dot = r - p."""
    p = PRESETS[name]
    c = CascadedPID(p, integral_ratio=ratio, **targets)
    z0 = np.concatenate((hover_state(), np.zeros(3)))

    def loop(z):
        c.integral = z[12:]
        u = c.command(z[:12], Y_HOVER, ZERO4, ZERO4)
        return np.concatenate((f(z[:12], u, p), Y_HOVER[:3] - z[POSITION]))

    assert np.abs(loop(z0)).max() < 1e-12, "hover at the reference is not an equilibrium"
    assert_poles(jacobian(loop, z0), expected_poles(targets, ratio), f"CascadedPID on {name}")


@pytest.mark.parametrize("name", PRESETS)
def test_hover_lqr_with_the_tuned_weights_has_the_design_poles(name):
    """At psi = 0 only: its gain is designed there once and does not turn with the
    yaw (at psi = 0.4 the x and y poles move by up to 60 %, the z and yaw ones do not)."""
    p = PRESETS[name]
    w = tuned_weights(p)
    c = HoverLQR(p, w.q, w.r)
    y_hover = Y_HOVER * (1.0, 1.0, 1.0, 0.0)
    x0 = hover_state(y_hover)

    def loop(x):
        return f(x, c.step(x, y_hover).u, p)

    assert np.abs(loop(x0)).max() < 1e-9, "hover at the reference is not an equilibrium"
    assert_poles(jacobian(loop, x0), expected_poles({}), f"HoverLQR on {name}")


# --- 3. the inversion to this model's inputs -------------------------------------------

def _body_rates(eta: np.ndarray, eta_dot: np.ndarray, eta_ddot: np.ndarray, t: float,
                h: float = 1e-5) -> np.ndarray:
    """Omega at time t along eta(t) = eta + eta_dot t + eta_ddot t^2 / 2, from
    Omega^ = R' R_dot with scipy's rotation matrices (independent of the code)."""
    def R(s):
        phi, theta, psi = eta + eta_dot * s + 0.5 * eta_ddot * s * s
        return Rotation.from_euler("ZYX", (psi, theta, phi)).as_matrix()
    S_hat = R(t).T @ (R(t + h) - R(t - h)) / (2.0 * h)
    return np.array((S_hat[2, 1], S_hat[0, 2], S_hat[1, 0]))


@pytest.mark.parametrize("name", PRESETS)
def test_se3_torques_give_the_attitude_laws_angular_acceleration(name):
    """Away from hover (tilted, turning): the torques through eq. 5 (with its gyroscopic
    terms) give the body angular acceleration alpha that the attitude law asks for, and
    the thrust is F_des . R e3."""
    p = PRESETS[name]
    c = SE3Control(p)
    rng = np.random.default_rng(11)
    for _ in range(10):
        x = np.zeros(12)
        x[POSITION] = rng.uniform(-1.0, 1.0, 3)
        x[[S.x_dot, S.y_dot, S.z_dot]] = rng.uniform(-1.0, 1.0, 3)
        x[EULER] = rng.uniform(-0.6, 0.6, 3)
        x[EULER_RATES] = rng.uniform(-3.0, 3.0, 3)
        y_ref, rate, accel = rng.uniform(-1.0, 1.0, (3, 4))
        cmd = c.command(x, y_ref, rate, accel)
        xdot = f(x, cmd.u, p)
        eta, eta_dot, eta_ddot = x[EULER], x[EULER_RATES], xdot[EULER_RATES]
        assert np.allclose(eta_ddot, cmd.euler_accel, rtol=1e-12, atol=1e-9)
        h = 1e-4
        omega_dot = (_body_rates(eta, eta_dot, eta_ddot, h)
                     - _body_rates(eta, eta_dot, eta_ddot, -h)) / (2.0 * h)
        assert np.allclose(omega_dot, cmd.alpha, rtol=1e-6, atol=1e-5), \
            f"body angular acceleration {omega_dot} is not the commanded {cmd.alpha}"
        R = Rotation.from_euler("ZYX", x[EULER][::-1]).as_matrix()
        specific = xdot[[S.x_dot, S.y_dot, S.z_dot]] + (0.0, 0.0, p.g)
        assert math.isclose(p.m * float(specific @ R[:, 2]), float(cmd.force @ R[:, 2]),
                            rel_tol=1e-12), "the thrust is not F_des . R e3"


def test_se3_desired_tilt_is_limited():
    """A force that tilts more than tilt_max, or points down (above the reference and
    braking), asks for a tilt of tilt_max toward it, never a flip."""
    p = PRESETS["hummingbird"]
    c = SE3Control(p, tilt_max=0.5)
    for z, x_ref in ((0.0, 30.0), (5.0, 0.5), (5.0, 0.0)):
        x = np.zeros(12)
        x[S.z] = z
        x[S.z_dot] = 2.0 if z > 0 else 0.0
        cmd = c.command(x, np.array((x_ref, 0.0, 0.0, 0.0)), ZERO4, ZERO4)
        tilt = math.acos(cmd.R_des[2, 2])
        assert tilt <= 0.5 + 1e-12, tilt
        if x_ref > 0.0:
            assert tilt == pytest.approx(0.5) and cmd.R_des[0, 2] > 0.0
        else:
            assert tilt == 0.0
    above = np.zeros(12)
    above[S.z], above[S.z_dot] = 5.0, 2.0
    unlimited = SE3Control(p, tilt_max=math.pi).command(above, np.zeros(4), ZERO4, ZERO4)
    assert unlimited.R_des[2, 2] < 0.0, "without the limit the desired attitude flips"


# --- 4. tracking the circle ------------------------------------------------------------

def circle_run(preset: str, controller_for, derivatives: bool = True,
               limits: bool = False):
    """The circle scenario on a vehicle (limits: its rotor limits and motor lag,
    :func:`quad_fmu.scenarios.on_vehicle`), in process; (scenario, result, metrics)."""
    base = SCENARIOS["circle"]
    sc = on_vehicle(base, preset) if limits else dataclasses.replace(base, preset=preset)
    c = controller_for(sc)
    res = simulate(c, sc.ref, plant=sc.make_plant(), delta=sc.delta, stop=sc.stop,
                   algorithm=sc.algorithm, reference_derivatives=sc.ref.rates
                   if derivatives else None)
    return sc, res, tracking_metrics(res, sc.ref.steps, stop=sc.stop)


def position_rmse(rmse: dict) -> float:
    return math.sqrt(rmse["x"] ** 2 + rmse["y"] ** 2 + rmse["z"] ** 2)


def error_after(res: np.ndarray, t0: float) -> float:
    late = res["time"] >= t0
    e = [res[n][late] - res[f"{n}_ref"][late] for n in ("x", "y", "z")]
    return float(np.max(np.sqrt(sum(v * v for v in e))))


@pytest.mark.parametrize("name", ["hummingbird", "crazyflie2"])
def test_se3_tracks_the_circle(name):
    """Measured: position RMSE after the take-off (3 s) 3.4 mm on both (the same
    normalized loop), largest error after 10 s 3.4 mm, yaw RMSE below 1e-5 rad."""
    _, res, m = circle_run(name, lambda sc: SE3Control(sc.controller_params, sc.delta))
    assert not m.diverged
    assert position_rmse(m.rmse_steady) < 0.005, m.rmse_steady
    assert error_after(res, 10.0) < 0.005
    assert m.rmse_steady["psi"] < 1e-4


def test_se3_feedforward_matters():
    """hummingbird, circle, RMSE after 3 s: 3.4 mm with the closed-form derivatives,
    3.5 mm with the differenced reference, 0.319 m without feedforward."""
    def se3(**kw):
        return lambda sc: SE3Control(sc.controller_params, sc.delta, **kw)
    closed = position_rmse(circle_run("hummingbird", se3())[2].rmse_steady)
    differenced = position_rmse(circle_run("hummingbird", se3(), derivatives=False)[2]
                                .rmse_steady)
    without = position_rmse(circle_run("hummingbird", se3(feedforward=False))[2].rmse_steady)
    assert closed < 0.05 * without, (closed, without)
    assert closed <= differenced < 1.2 * closed, (closed, differenced)


def test_pid_feedforward_and_integrators_on_the_circle():
    """hummingbird, circle: RMSE after 3 s 15.4 mm with feedforward (its integrators
    unwind from the take-off at w_i = 1.2 rad/s), 0.125 m without; after 10 s its
    integrators leave 1.0 mm, less than SE(3)'s 3.4 mm (the tilt rate is fed forward
    by neither)."""
    def pid(**kw):
        return lambda sc: CascadedPID(sc.controller_params, sc.delta, **kw)
    _, res, m = circle_run("hummingbird", pid())
    _, _, m_without = circle_run("hummingbird", pid(feedforward=False))
    assert not m.diverged
    assert position_rmse(m.rmse_steady) < 0.2 * position_rmse(m_without.rmse_steady)
    assert error_after(res, 10.0) < 0.002


@pytest.mark.parametrize("cls", [SE3Control, CascadedPID])
def test_the_yaw_turn_is_fed_forward(cls):
    """hummingbird, yaw180 (psi through pi in 5 s, psi_ddot up to 0.62 rad/s^2, while
    flying 2 m): measured largest yaw error 1.1e-3 rad for both (without the yaw
    acceleration's feedforward about psi_ddot / w_psi^2 = 0.02 rad), largest position
    error 40 mm."""
    sc = dataclasses.replace(SCENARIOS["yaw180"], preset="hummingbird")
    res = simulate(cls(sc.controller_params, sc.delta), sc.ref, plant=sc.make_plant(),
                   delta=sc.delta, stop=sc.stop, reference_derivatives=sc.ref.rates)
    m = tracking_metrics(res, stop=sc.stop)
    assert not m.diverged
    assert m.max_error["psi"] < 0.003, m.max_error
    assert m.max_position_error < 0.06, m.max_position_error


# --- 5. rotor limits --------------------------------------------------------------------

@pytest.mark.parametrize("cls, limit", [(SE3Control, 0.006), (CascadedPID, 0.03)])
def test_baselines_fly_the_circle_within_the_crazyflies_rotor_limits(cls, limit):
    """Crazyflie, its rotor limits (w_max 2500 rad/s, 1.4 x hover) and motor lag (72 ms):
    every command sent is producible. Measured RMSE after 3 s: SE3 3.9 mm, PID 19.8 mm."""
    sc, res, m = circle_run("crazyflie2", lambda sc: cls(sc.controller_params, sc.delta,
                                                         rotor_limits=True), limits=True)
    assert sc.rotor_limits and sc.tau_motor == pytest.approx(0.072)
    assert not m.diverged
    assert np.any(res["status"] == Status.SATURATED), "the take-off should meet the limits"
    assert envelope_violations(res, sc.controller_params) == 0
    assert position_rmse(m.rmse_steady) < limit, m.rmse_steady


@pytest.mark.parametrize("cls", [SE3Control, CascadedPID, HoverLQR])
def test_rotor_limits_clip_to_the_given_w_max(cls):
    p = PRESETS["hummingbird"]
    w_max = 1.2 * p.hover_speed
    c = cls(p, rotor_limits=True, w_max=w_max)
    x = np.zeros(12)
    x[S.phi_dot] = 3.0                              # a roll rate to stop, 2 m below
    step = c.step(x, np.array((0.0, 0.0, 2.0, 0.3)))
    assert step.status is Status.SATURATED
    assert np.all(step.w <= w_max + 1e-9) and np.all(step.w >= 0.0)
    assert np.allclose(step.u, u_from_rotor_speeds(step.w, p))
    free = cls(p, rotor_limits=False, w_max=w_max).step(x, np.array((0.0, 0.0, 2.0, 0.3)))
    assert free.status is Status.SATURATED and not np.allclose(free.u, step.u)


def test_hover_lqr_feedforward_on_the_circle():
    """hummingbird, tuned weights, RMSE after 3 s: 3.7 mm with feedforward, 0.32 m
    without."""
    def lqr(feedforward):
        def make(sc):
            w = tuned_weights(sc.controller_params)
            return HoverLQR(sc.controller_params, w.q, w.r, feedforward=feedforward)
        return make
    with_ff = position_rmse(circle_run("hummingbird", lqr(True))[2].rmse_steady)
    without = position_rmse(circle_run("hummingbird", lqr(False))[2].rmse_steady)
    assert with_ff < 0.005 and without > 0.1, (with_ff, without)
