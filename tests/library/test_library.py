"""Unit tier: the quad_fmu library on its own (no FMI)."""
import dataclasses
import math
import re
import warnings

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from quad_fmu import (HoverLQR, InputError, ParameterError, RecedingHorizonController, Status,
                      VCCA2015, LUUKKONEN2011, VehicleParams, f, hover_input, reference,
                      rotor_speeds_from_u, simulate, tracking_metrics, u_from_rotor_speeds)
from quad_fmu.checks import all_finite
from quad_fmu.dynamics import hover_state
from quad_fmu.rotor_map import mixer, rotor_squares
from quad_fmu.linear_models import MODELS, bl1, bl2, output_matrix, sdc
from quad_fmu.names import N_STATES, STATE_NAMES, State
from quad_fmu.plant import Actuator, Plant
from quad_fmu.references import REFERENCES
from quad_fmu.riccati import solve_care_schur

P = VCCA2015


def random_point(rng):
    x = rng.normal(size=N_STATES)
    x[[State.phi, State.theta]] *= 0.5
    u = hover_input(P) + rng.normal(size=4) * np.array([0.2, 0.05, 0.05, 0.05])
    return x, u


def F_matrix(A, B):
    C = output_matrix()
    return np.block([[A, B], [C, np.zeros((4, 4))]])


# --- parameters -----------------------------------------------------------------------

def test_presets_are_the_papers_and_luukkonens_vehicles():
    assert (P.b, P.l, P.d, P.m, P.g, P.Ix, P.Iy, P.Iz) == (
        2.98e-6, 0.3, 1.14e-7, 0.05, 9.81, 0.1, 0.1, 0.02)
    assert LUUKKONEN2011.m == 0.468 and LUUKKONEN2011.Iz == 8.801e-3
    assert P.hover_speed == pytest.approx(202.85, abs=0.01)
    assert LUUKKONEN2011.hover_speed == pytest.approx(620.6, abs=0.1)
    assert P.max_rotor_speed == pytest.approx(2 * P.hover_speed)


@pytest.mark.parametrize("name", ["b", "l", "d", "m", "Ix", "Iy", "Iz", "w_max"])
@pytest.mark.parametrize("value", [0.0, -1.0])
def test_non_positive_parameter_is_refused_by_name(name, value):
    with pytest.raises(ParameterError, match=rf"^{name} must be positive, got {value}"):
        P.replace(**{name: value})


@pytest.mark.parametrize("name", ["b", "l", "d", "m", "g", "Ix", "Iy", "Iz", "w_max"])
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_non_finite_parameter_is_refused_by_name(name, value):
    with pytest.raises(ParameterError, match=rf"^{name} must be finite"):
        P.replace(**{name: value})


def test_no_gravity_needs_a_rotor_limit_of_its_own():
    """g <= 0 is a vehicle with no hover: a zero-gravity plant flies with its w_max given,
    and the default limit (2 x the hover speed, then 0) is refused naming g."""
    for g in (0.0, -9.81):
        with pytest.raises(ParameterError, match=r"^g must be positive for the default "
                                                 r"rotor-speed limit w_max = 2 x the hover"):
            Plant(P.replace(g=g))
    plant = Plant(P.replace(g=0.0, w_max=400.0))
    assert plant.actuator.w_max.tolist() == [400.0] * 4


def test_w_max_must_exceed_hover_speed():
    with pytest.raises(ParameterError, match="w_max must exceed the hover rotor speed 202.853"):
        P.replace(w_max=150.0)


def test_parameter_that_is_not_a_number():
    with pytest.raises(ParameterError, match="m must be a number, got 'heavy'"):
        VehicleParams(b=1, l=1, d=1, m="heavy", g=9.81, Ix=1, Iy=1, Iz=1)


# --- dynamics and rotor map -----------------------------------------------------------

def test_f_is_zero_at_hover():
    assert np.array_equal(f(hover_state(), hover_input(P), P), np.zeros(N_STATES))


def test_external_force_accelerates_by_f_over_m():
    xd = f(hover_state(), hover_input(P), P, np.array([0.1, -0.2, 0.05]))
    assert xd[State.x_dot] == pytest.approx(0.1 / P.m)
    assert xd[State.y_dot] == pytest.approx(-0.2 / P.m)
    assert xd[State.z_dot] == pytest.approx(0.05 / P.m)


def test_rotor_map_round_trips():
    rng = np.random.default_rng(1)
    for _ in range(20):
        w = rng.uniform(50.0, 400.0, size=4)
        u = u_from_rotor_speeds(w, P)
        w_back, saturated = rotor_speeds_from_u(u, P)
        assert not saturated
        np.testing.assert_allclose(w_back, w, rtol=1e-12)


def test_rotor_map_at_hover_gives_hover_speed():
    w, sat = rotor_speeds_from_u(hover_input(P), P)
    np.testing.assert_allclose(w, P.hover_speed, rtol=1e-12)
    assert not sat


def test_rotor_map_clips_and_reports_saturation():
    u = np.array([P.m * P.g, 0.0, 0.0, 0.8])    # a yaw torque the rotors cannot give
    assert rotor_squares(u, P).min() < 0
    w, saturated = rotor_speeds_from_u(u, P)
    assert saturated and np.all(w >= 0.0) and np.all(w <= P.max_rotor_speed)
    w, saturated = rotor_speeds_from_u(np.array([10 * P.m * P.g, 0, 0, 0]), P)
    assert saturated and np.allclose(w, P.max_rotor_speed)


def test_a_command_on_the_envelope_is_saturated_only_beyond_rounding():
    """Four rotors at w_max^2 (1 + eps): inside for eps within the status' tolerance
    (where the governor puts commands, and the last bit would decide), saturated beyond
    (the C port's tolerance: test_native.py)."""
    top = P.max_rotor_speed ** 2
    M = mixer(P)
    for eps, expected in ((0.0, False), (1e-12, False), (-1e-12, False), (1e-7, True)):
        _, saturated = rotor_speeds_from_u(M @ np.full(4, top * (1.0 + eps)), P)
        assert saturated is expected, eps
    _, saturated = rotor_speeds_from_u(M @ np.array([-1e-12 * top, top, top, top]), P)
    assert not saturated
    _, saturated = rotor_speeds_from_u(M @ np.array([-1e-7 * top, top, top, top]), P)
    assert saturated
    _, saturated = rotor_speeds_from_u(np.array([math.nan, 0.0, 0.0, 0.0]), P)
    assert saturated


def test_all_finite_agrees_with_numpy_where_the_sum_overflows_or_cancels():
    """The fast test sums the entries: finite entries whose sum overflows are still
    finite, inf - inf is not, and a NaN anywhere is not."""
    cases = ([1.0, 2.0], [1e308, 1e308], [-1e308, -1e308, 1e308], [math.inf, -math.inf],
             [0.0, math.nan], [math.nan, 1e308], [1.0, math.inf], [-math.inf], [],
             [5e-324, -0.0])
    for values in cases:
        v = np.array(values, dtype=float)
        assert all_finite(v) is bool(np.isfinite(v).all()), values


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=4, max_size=4),
       st.booleans())
def test_actuator_rotor_speeds_are_the_clipped_square_roots(u, limits):
    """The actuator's speeds for any command, against NumPy's clip and sqrt of M^-1 u
    (without a floating-point warning, also where M^-1 u overflows)."""
    act = Actuator(P, rotor_limits=limits, w_max=P.max_rotor_speed * np.array([1, 0.9, 1, 0.8]))
    u = np.array(u)
    with np.errstate(all="ignore"):
        w2 = rotor_squares(u, P)
        top = np.square(act.w_max) if limits else np.inf
        expected = np.sqrt(np.clip(w2, 0.0, top))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        act.command(u)
    np.testing.assert_array_equal(act.w, expected)


# --- linear models --------------------------------------------------------------------

def test_bl1_matches_central_finite_differences():
    rng = np.random.default_rng(42)
    for _ in range(10):
        x, u = random_point(rng)
        A, B, _ = bl1(x, u, P)
        for j in range(N_STATES):
            h = 1e-6 * max(1.0, abs(x[j]))
            dx = np.zeros(N_STATES)
            dx[j] = h
            fd = (f(x + dx, u, P) - f(x - dx, u, P)) / (2 * h)
            np.testing.assert_allclose(A[:, j], fd, rtol=1e-6, atol=1e-6 * np.abs(fd).max(),
                                       err_msg=f"column {STATE_NAMES[j]}")
        for j in range(4):
            h = 1e-6 * max(1.0, abs(u[j]))
            du = np.zeros(4)
            du[j] = h
            fd = (f(x, u + du, P) - f(x, u - du, P)) / (2 * h)
            np.testing.assert_allclose(B[:, j], fd, rtol=1e-6, atol=1e-9, err_msg=f"u{j + 1}")


@pytest.mark.parametrize("name", ["BL2", "SDC"])
def test_linear_models_are_exact_at_the_linearization_point(name):
    # BL2 and SDC fix e = -g e_z, so A x + B u + e == f(x, u) is a property of the
    # factorization (BL1 defines e = f - A x - B u: see the two tests below).
    rng = np.random.default_rng(7)
    for _ in range(20):
        x, u = random_point(rng)
        A, B, e = MODELS[name](x, u, P)
        np.testing.assert_allclose(A @ x + B @ u + e, f(x, u, P), rtol=0, atol=1e-12)


def test_bl1_affine_term_at_hover_is_minus_g_in_z_dot():
    # At hover x = 0, so e = f - B u = -B[:, 0] m g; B[z_dot, 0] = cos 0 cos 0 / m is
    # the only non-zero thrust entry: e = -g in the z_dot row, zero elsewhere.
    expected = np.zeros(N_STATES)
    expected[State.z_dot] = -P.g
    np.testing.assert_allclose(bl1(hover_state(), hover_input(P), P).e, expected,
                               rtol=0, atol=1e-15)


def test_bl1_prediction_error_is_second_order_in_the_distance():
    # A first-order Taylor model: |f(x + dx, u + du) - (A (x + dx) + B (u + du) + e)|
    # shrinks 4x when (dx, du) is halved (a wrong e leaves an O(1) error, ratio 1;
    # a wrong A or B an O(h) error, ratio 2).
    rng = np.random.default_rng(11)
    for _ in range(10):
        x, u = random_point(rng)
        A, B, e = bl1(x, u, P)
        dx, du = rng.normal(size=N_STATES), rng.normal(size=4) * np.array([0.2, 0.05, 0.05, 0.05])

        def error(h):
            xh, uh = x + h * dx, u + h * du
            return np.linalg.norm(f(xh, uh, P) - (A @ xh + B @ uh + e))

        ratio = error(1e-2) / error(5e-3)
        assert 3.8 < ratio < 4.2, ratio


def test_bl1_literal_drops_the_affine_term():
    x, u = random_point(np.random.default_rng(3))
    A, B, e = bl1(x, u, P, literal=True)
    assert not e.any()
    np.testing.assert_array_equal(A, bl1(x, u, P).A)


def test_bl2_makes_F_singular_and_sdc_bl1_do_not():
    x0, u0 = hover_state(), hover_input(P)
    A, B, _ = bl2(x0, u0, P)
    assert np.linalg.matrix_rank(F_matrix(A, B)) < 16
    for model in (bl1, sdc):
        A, B, _ = model(x0, u0, P)
        assert np.linalg.cond(F_matrix(A, B)) < 1e3
        sol = solve_care_schur(A, B, np.eye(12), np.eye(4))
        assert np.all(np.linalg.eigvals(A - B @ sol.K).real < 0), model.__name__


# --- controller -----------------------------------------------------------------------

def test_controller_holds_hover_at_hover():
    c = RecedingHorizonController()
    step = c.step(hover_state(), np.zeros(4))
    assert step.status is Status.OK
    np.testing.assert_allclose(step.u, hover_input(P), atol=1e-12)
    np.testing.assert_allclose(step.w, P.hover_speed, rtol=1e-9)


def test_bl2_controller_holds_and_reports_singular_F():
    c = RecedingHorizonController(model="BL2")
    step = c.step(hover_state(), np.array([1.0, 0.0, 0.0, 0.0]))
    assert step.status is Status.SINGULAR_F_HELD
    np.testing.assert_array_equal(step.u, hover_input(P))
    assert c.diagnostics.singular_F == 1 and c.diagnostics.held == 1
    assert not math.isfinite(c.diagnostics.cond_F) or c.diagnostics.cond_F > 1e12


def test_riccati_refuses_an_unstabilizable_pair():
    from quad_fmu.riccati import RiccatiError, RiccatiSolver
    A = np.diag([1.0, -1.0])                 # the unstable mode gets no input
    B = np.array([[0.0], [1.0]])
    with pytest.raises(RiccatiError):
        solve_care_schur(A, B, np.eye(2), np.eye(1))
    solver = RiccatiSolver(np.eye(2), np.eye(1))
    solver.warm = np.eye(2)
    with pytest.raises(RiccatiError):
        solver.solve(A, B)


def test_controller_holds_when_riccati_fails(monkeypatch):
    from quad_fmu.riccati import RiccatiError, RiccatiSolver

    def fail(self, A, B):
        raise RiccatiError("no stabilizing solution")

    c = RecedingHorizonController()
    c.step(hover_state(), np.array([0.1, 0, 0, 0]))
    held = c.last.u.copy()
    monkeypatch.setattr(RiccatiSolver, "solve", fail)
    step = c.step(hover_state(), np.array([1.0, 0, 0, 0]))
    assert step.status is Status.RICCATI_FAILED_HELD
    np.testing.assert_array_equal(step.u, held)
    assert c.diagnostics.riccati_failed == 1 and c.diagnostics.held == 1


def test_newton_riccati_matches_schur():
    from quad_fmu.riccati import RiccatiSolver
    rng = np.random.default_rng(5)
    solver = RiccatiSolver(np.eye(12), np.eye(4))
    x, u = hover_state(), hover_input(P)
    for _ in range(20):
        x = x + 0.02 * rng.normal(size=12)
        A, B, _ = bl1(x, u, P)
        fast = solver.solve(A, B)
        ref = solve_care_schur(A, B, np.eye(12), np.eye(4))
        # Newton stops at a relative residual of 1e-10: L to about 1e-9 of Schur's.
        np.testing.assert_allclose(fast.L, ref.L, rtol=1e-8, atol=1e-9 * np.abs(ref.L).max())
        np.testing.assert_allclose(fast.K, ref.K, rtol=1e-8, atol=1e-9 * np.abs(ref.K).max())
        assert fast.residual <= solver.tol
    assert fast.method == "newton"


def test_controller_rejects_non_finite_measurement_by_name():
    c = RecedingHorizonController()
    x = hover_state()
    x[State.theta] = math.nan
    with pytest.raises(InputError, match=r"x\[8\] \(theta\) must be finite"):
        c.step(x, np.zeros(4))
    with pytest.raises(InputError, match=r"y_ref\[3\] \(psi_ref\) must be finite"):
        c.step(hover_state(), np.array([0, 0, 0, math.inf]))
    with pytest.raises(InputError, match=r"x must have shape \(12,\), found \(4,\)"):
        c.step(np.zeros(4), np.zeros(4))


@pytest.mark.parametrize("name,bad,match", [
    ("Q", -np.eye(12), "Q must be positive definite"),
    ("Q", np.eye(4), r"Incompatible dimensions of Q matrix; expected \(12, 12\) but found \(4, 4\)"),
    ("R", np.diag([1.0, 1.0, 0.0, 1.0]), "R must be positive definite"),
    ("R", np.array([[1.0, 0.5, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]),
     "R must be symmetric"),
    ("R", np.full((4, 4), math.nan), "R must be finite"),
])
def test_bad_weights_are_refused_by_name(name, bad, match):
    with pytest.raises(ParameterError, match=match):
        RecedingHorizonController(**{name: bad})


def test_unknown_model_and_literal_misuse():
    with pytest.raises(ParameterError, match="model must be one of BL1, BL2, SDC, got 'BL3'"):
        RecedingHorizonController(model="BL3")
    with pytest.raises(ParameterError, match="literal applies to model BL1 only"):
        RecedingHorizonController(model="SDC", literal=True)


def test_reset_and_state_restore_reproduce_a_run():
    c = RecedingHorizonController()
    ref = np.array([1.0, 0.5, 1.0, 0.3])
    x = hover_state()
    for _ in range(3):
        c.step(x, ref)
    saved = c.get_state()
    a = [c.step(x + 0.01 * k, ref).u for k in range(3)]
    c.set_state(saved)
    b = [c.step(x + 0.01 * k, ref).u for k in range(3)]
    np.testing.assert_array_equal(np.array(a), np.array(b))
    c.reset()
    assert c.diagnostics.steps == 0
    np.testing.assert_array_equal(c.last.u, hover_input(P))


# --- plant ----------------------------------------------------------------------------

def test_plant_stays_at_hover():
    plant = Plant()
    plant.set_input(hover_input(P))
    for _ in range(100):
        plant.advance(0.01)
    np.testing.assert_array_equal(plant.x, np.zeros(12))


def test_plant_free_fall_is_exact():
    plant = Plant()
    plant.set_input(np.zeros(4))
    plant.advance(1.0)
    assert plant.x[State.z] == pytest.approx(-0.5 * P.g, rel=1e-12)
    assert plant.x[State.z_dot] == pytest.approx(-P.g, rel=1e-12)


def test_plant_zero_step_changes_nothing_and_negative_step_is_refused():
    plant = Plant()
    plant.set_input(hover_input(P) + 0.1)
    before = plant.x.copy()
    plant.advance(0.0)
    np.testing.assert_array_equal(plant.x, before)
    with pytest.raises(InputError, match="step size must be finite and >= 0, got -0.01"):
        plant.advance(-0.01)


def test_rotor_limits_clip_what_the_plant_gets():
    act = Actuator(P, rotor_limits=True)
    plant = Plant(P, act)
    plant.set_input(np.array([10 * P.m * P.g, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(plant.rotor_speeds, P.max_rotor_speed)
    plant.advance(0.1)
    # thrust 4 b w_max^2 = 4 m g: z_ddot = 3 g
    assert plant.x[State.z_dot] == pytest.approx(0.1 * 3 * P.g, rel=1e-9)


def test_motor_lag_is_first_order():
    tau = 0.05
    act = Actuator(P, rotor_limits=True, tau_motor=tau)
    act.reset()
    target = 1.5 * P.hover_speed
    act.command(u_from_rotor_speeds(np.full(4, target), P))
    act.advance(tau)
    np.testing.assert_allclose(act.w, target + (P.hover_speed - target) * math.exp(-1),
                               rtol=1e-12)


# --- closed loop ----------------------------------------------------------------------

@pytest.mark.parametrize("model", ["BL1", "SDC"])
def test_step_references_settle_within_2_percent_in_15_s(model):
    ref = reference("steps")
    res = simulate(RecedingHorizonController(model=model), ref, delta=0.01, stop=20.0,
                   algorithm="jacobi")
    m = tracking_metrics(res, ref.steps, stop=20.0)
    assert not m.diverged
    assert len(m.settling_time) == 4
    for step, ts in m.settling_time.items():
        assert ts is not None and ts <= 15.0, f"{model}: {step} settles in {ts}"


def test_rotor_limits_saturate_without_raising_or_nan():
    p = P
    ctrl = RecedingHorizonController(p, rotor_limits=True)
    plant = Plant(p, Actuator(p, rotor_limits=True))
    res = simulate(ctrl, reference("steps"), plant=plant, delta=0.01, stop=20.0)
    assert ctrl.diagnostics.saturated > 0
    assert np.any(res["status"] == Status.SATURATED)
    for name in STATE_NAMES + ("u1", "u2", "u3", "u4"):
        assert np.all(np.isfinite(res[name])), name
    # What happens (docs/model-and-algorithm.md: the paper's weights ask for more
    # than rotors give):
    # the vehicle is lost; the simulator stops once it is 1 km off, keeping the record.
    m = tracking_metrics(res, reference("steps").steps, stop=20.0)
    assert m.diverged


def test_torque_weights_make_the_step_scenario_fly_under_rotor_limits():
    from quad_fmu.scenarios import scenario
    sc = scenario("rotor-limits-tuned")
    ctrl = sc.make_controller()
    m = tracking_metrics(sc.simulate(ctrl), sc.ref.steps, stop=sc.stop)
    assert not m.diverged and ctrl.diagnostics.held == 0
    for step, ts in m.settling_time.items():
        assert ts is not None and ts <= 15.0, f"{step} settles in {ts}"


def test_large_yaw_rhc_converges_where_hover_lqr_fails():
    ref = reference("yaw180")
    rhc = simulate(RecedingHorizonController(), ref, stop=15.0)
    lqr = simulate(HoverLQR(), ref, stop=15.0)
    m_rhc = tracking_metrics(rhc, stop=15.0)
    m_lqr = tracking_metrics(lqr, stop=15.0)
    assert not m_rhc.diverged
    final = rhc[-1]
    assert abs(final["psi"] - math.pi) < 0.02 and abs(final["x"] - 2.0) < 0.05
    assert m_rhc.max_position_error < 1.5
    assert m_lqr.diverged or m_lqr.max_position_error > 10 * m_rhc.max_position_error


def test_jacobi_and_gauss_seidel_differ_by_one_period():
    from quad_fmu.names import INPUT_NAMES
    from quad_fmu.records import CONTROLLER_OUTPUTS, PLANT_OUTPUTS, result_columns
    ctrl_cols = list(result_columns()[-len(CONTROLLER_OUTPUTS):])
    plant_cols = list(PLANT_OUTPUTS)
    ref = reference("steps")         # from t0 = 1 s: the x step is active at t_0
    a = simulate(RecedingHorizonController(), ref, t0=1.0, stop=0.05, algorithm="jacobi")
    b = simulate(RecedingHorizonController(), ref, t0=1.0, stop=0.05, algorithm="gauss-seidel")
    assert len(a) == len(b) == 6
    np.testing.assert_array_equal(a["time"], 1.0 + 0.01 * np.arange(6))
    # Jacobi: the first period runs on the initial hover input, so x(t_1) = hover.
    np.testing.assert_array_equal([a[n][0] for n in INPUT_NAMES], hover_input(P))
    for n in STATE_NAMES:
        assert a[n][1] == 0.0, n
    # Both runs compute their first control from the same x(t_0) and r(t_0): the
    # jacobi run applies it one period later, so it records at row 1 what the
    # gauss-seidel run records at row 0, and reaches at t_2 the state the gauss-seidel run
    # reaches at t_1 (same start, hover, same input over one period).
    assert any(b[n][0] != h for n, h in zip(INPUT_NAMES, hover_input(P)))
    for n in ctrl_cols:
        assert a[n][1] == b[n][0], n
    for n in plant_cols:
        assert a[n][1] == b[n][0] and a[n][2] == b[n][1], n
    assert any(b[n][1] != 0.0 for n in STATE_NAMES)
    # From then on the loops differ: the second control sees hover in the jacobi
    # run and the moved state in the gauss-seidel one.
    assert any(a[n][2] != b[n][1] for n in INPUT_NAMES)
    assert any(a[n][3] != b[n][2] for n in STATE_NAMES)


def test_references_are_named_and_sampled():
    assert set(REFERENCES) >= {"steps", "hover", "circle", "helix", "figure8", "yaw180"}
    for name, ref in REFERENCES.items():
        y = ref.sample(np.linspace(0, 20, 11))
        assert y.shape == (11, 4) and np.all(np.isfinite(y)), name
    assert reference("yaw180")(20.0)[3] == pytest.approx(math.pi)


def test_settling_time_metric_on_a_known_signal():
    from quad_fmu.metrics import settling_time
    t = np.linspace(0, 10, 1001)
    v = 1 - np.exp(-t)           # reaches 2 % at t = ln 50 = 3.912
    ts = settling_time(t, v, 0.0, 1.0, 1.0, 11.0)
    assert ts == pytest.approx(math.log(50), abs=0.011)


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(model=st.sampled_from(["BL1", "BL2", "SDC"]), rotor_limits=st.booleans(),
       x=st.lists(finite, min_size=12, max_size=12), y=st.lists(finite, min_size=4, max_size=4))
def test_controller_never_raises_and_returns_a_finite_control(model, rotor_limits, x, y):
    c = RecedingHorizonController(model=model, rotor_limits=rotor_limits)
    with np.errstate(all="ignore"):
        for _ in range(2):
            step = c.step(np.array(x), np.array(y))
            assert isinstance(step.status, Status)
            assert np.all(np.isfinite(step.u)) and np.all(np.isfinite(step.w))
            assert np.all(step.w >= 0) and np.all(step.w <= c.params.max_rotor_speed)


def test_plant_refuses_a_step_that_needs_too_many_inner_steps():
    from quad_fmu.plant import MAX_INNER_STEPS
    plant = Plant()
    plant.set_input(hover_input(P))
    with pytest.raises(InputError, match=rf"step size 1e\+300 needs more than {MAX_INNER_STEPS}"):
        plant.advance(1e300)
    tiny = Plant(max_step=5e-324)
    with pytest.raises(InputError, match="larger max_step"):
        tiny.advance(0.01)


def test_plant_refuses_an_overflowing_step_and_keeps_its_state():
    plant = Plant()
    plant.set_input(np.array([P.m * P.g, 1.7e308, 0.0, 0.0]))
    before = plant.x.copy()
    with pytest.raises(InputError, match=r"overflowed over the step of 0.01 s with inputs "
                                         r"u1=0.4905\d*, u2=1.7e\+308"):
        plant.advance(0.01)
    np.testing.assert_array_equal(plant.x, before)


@pytest.mark.parametrize("changes,culprit", [
    ({"l": 5e-324}, r"b \* l = 0.0"), ({"d": 5e-324}, "d = 5e-324"),
    ({"b": 1e-320}, "b = 1e-320"), ({"Ix": 1e-310}, "Ix = 1e-310"),
])
def test_parameters_whose_reciprocals_overflow_are_refused(changes, culprit):
    with pytest.raises(ParameterError, match=culprit + " is out of range"):
        P.replace(**changes)


def test_warm_start_needs_few_newton_steps_and_no_fallback():
    from quad_fmu.scenarios import scenario
    sc = scenario("vcca2015-fig3")
    ctrl = sc.make_controller()
    sc.simulate(ctrl)
    # The extrapolated warm start lands within the residual tolerance after one
    # Newton step at most sampling instants (deterministic counts, not timings): 2221
    # steps for 2000 instants from the quadratic extrapolation of the last three
    # solutions, 2429 from the linear one of the last two.
    assert ctrl.schur_fallbacks == 0
    assert ctrl.newton_steps < 1.15 * ctrl.diagnostics.steps


def test_a_copy_with_another_vehicle_gets_that_vehicles_rotor_limit():
    # luukkonen2011: hover speed sqrt(m g / (4 b)) = sqrt(0.468 * 9.81 / 1.192e-5) = 620.6
    # rad/s, so the default limit is 1241.2 rad/s, not vcca2015's 405.7.
    heavier = VCCA2015.replace(m=0.468, l=0.225, Ix=4.856e-3, Iy=4.856e-3, Iz=8.801e-3)
    assert heavier.max_rotor_speed == pytest.approx(2 * 620.61, rel=1e-4)
    assert VCCA2015.max_rotor_speed == pytest.approx(2 * 202.853, rel=1e-5)
    # The controller resolves its limit from the parameters it is built with, so
    # dataclasses.replace with another vehicle hovers on that vehicle's thrust:
    # m g = 0.468 * 9.81 = 4.59108 N (with the old 405.7 rad/s limit the rotors
    # would give only 4 b w_max^2 = 1.962 N).
    c = dataclasses.replace(RecedingHorizonController(rotor_limits=True), params=LUUKKONEN2011)
    step = c.step(np.zeros(12), np.zeros(4))
    assert step.status is Status.OK
    assert step.u[0] == pytest.approx(4.59108, rel=1e-9)
    np.testing.assert_allclose(step.w, 620.61, rtol=1e-4)


def test_timing_counts_the_periods_and_refuses_what_no_float_holds():
    from quad_fmu.closed_loop import check_timing
    assert check_timing(0.01, 20.0) == 2000
    assert check_timing(0.01, 0.0) == 0
    with pytest.raises(ParameterError, match=r"stop / delta must be a finite number of "
                                             r"periods, got 1e\+300 / 1e-300 = inf"):
        check_timing(1e-300, 1e300)
    with pytest.raises(ParameterError, match="stop / delta"):
        check_timing(5e-324, 1.0)             # the smallest subnormal period
    with pytest.raises(ParameterError, match="delta must be positive"):
        check_timing(0.0, 1.0)
    with pytest.raises(ParameterError, match="t0 must be finite, got nan"):
        check_timing(0.01, 1.0, float("nan"))
    # Near 1e300 a double cannot tell t0 from t0 + delta; near 1e12 it resolves 1e-4 s.
    with pytest.raises(ParameterError, match=r"t0 = 1e\+300 s and stop = 1.0 s are too large "
                                             r"for a period of 0.01 s"):
        check_timing(0.01, 1.0, 1e300)
    assert check_timing(0.01, 1.0, 1e12) == 100
    with pytest.raises(ParameterError, match="delta must be a number, got '0.01'"):
        check_timing("0.01", 1.0)
    with pytest.raises(ParameterError, match="stop must be a number, got None"):
        check_timing(0.01, None)


@pytest.mark.parametrize("record_every,abort_distance,match", [
    (0, 1e3, "record_every must be an integer >= 1, got 0"),
    (2.5, 1e3, "record_every must be an integer >= 1, got 2.5"),
    (True, 1e3, "record_every must be an integer >= 1, got True"),
    (1, float("nan"), r"abort_distance must be > 0 \(inf: never stop early\), got nan"),
    (1, -1.0, r"abort_distance must be > 0 .*, got -1.0"),
])
def test_a_run_refuses_recording_and_early_stop_settings_by_name(record_every, abort_distance,
                                                                 match):
    with pytest.raises(ParameterError, match=match):
        simulate(RecedingHorizonController(), REFERENCES["hover"].fn, stop=0.05,
                 record_every=record_every, abort_distance=abort_distance)
    # what is accepted: numpy integers, and never stopping early
    result = simulate(RecedingHorizonController(), REFERENCES["hover"].fn, stop=0.05,
                      record_every=np.int64(2), abort_distance=math.inf)
    assert result["time"].tolist() == pytest.approx([0.0, 0.02, 0.04, 0.05])


@pytest.mark.parametrize("reference,force,match", [
    (lambda t: np.zeros(3), None,
     r"reference\(0.0\) must give 4 numbers \(x, y, z, psi\), got array\(\[0., 0., 0.\]\)"),
    (lambda t: "abcd", None, r"reference\(0.0\) must give 4 numbers .*, got 'abcd'"),
    (lambda t: np.zeros((4, 1)), None, r"reference\(0.0\) must give 4 numbers"),
    (lambda t: np.zeros(4), lambda t: np.zeros(2),
     r"force\(0.0\) must give 3 numbers \(Fx_ext, Fy_ext, Fz_ext\)"),
])
def test_a_signal_of_the_wrong_shape_is_refused_by_name(reference, force, match):
    with pytest.raises(InputError, match=match):
        simulate(RecedingHorizonController(), reference, force=force, stop=0.05)


def test_governor_points_must_be_an_integer():
    for bad in (2.5, True, "20", math.nan):
        with pytest.raises(ParameterError, match=f"governor_points must be an integer, "
                                                 f"got {re.escape(repr(bad))}"):
            RecedingHorizonController(governor=True, governor_points=bad)
    assert RecedingHorizonController(governor=True, governor_points=20.0).governor_points == 20


def test_recorder_keeps_every_column_type_exactly_and_grows(tmp_path):
    import csv

    from quad_fmu.records import Recorder, result_dtype

    dtype = result_dtype(("time", "x", "status", "held", "flag"),
                         integer_columns=("status", "held"), boolean_columns=("flag",))
    rows = [(0.1 * k, (-1) ** k * math.pi * 10.0 ** (50 * k - 150), k % 4, 2 ** 31 - 1 - k,
             k % 3 == 0) for k in range(7)]
    rows.append((0.7, math.nan, 0, -2 ** 31, True))
    rows.append((0.8, 5e-324, -1, 0, False))
    rec = Recorder(dtype, 2, tmp_path / "r.csv", flush_every=3)     # grows twice
    for row in rows:
        rec.add(row)
    out = rec.close()
    expected = np.array(rows, dtype=dtype)               # numpy's own conversion
    assert out.dtype == dtype and len(out) == len(rows)
    for name in dtype.names:
        assert np.array_equal(out[name], expected[name], equal_nan=True), name
    with open(tmp_path / "r.csv") as f:
        lines = list(csv.reader(f))
    assert lines[0] == list(dtype.names) and len(lines) == len(rows) + 1
    assert float(lines[2][1]) == rows[1][1]               # repr: every digit kept
    for bad in (np.dtype([("name", "U8")]), np.dtype([("count", np.int64)])):
        with pytest.raises(ValueError, match="named float, int32 or bool columns"):
            Recorder(bad, 4)
    # a run of 1e300 steps (stop 1 s at delta 1e-300) starts: rows are not all allocated
    huge = Recorder(dtype, 10 ** 300)
    for row in rows:
        huge.add(row)
    assert np.array_equal(huge.close()["x"], expected["x"], equal_nan=True)
