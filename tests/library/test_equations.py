"""Unit tier: eq. 4 (rotor map) and eq. 5 (equations of motion) pinned to the paper.

Every expected value here is worked out by hand (the arithmetic is in the comment
next to it), never recomputed with the library's formulas, so a wrong sign, a
swapped index or a wrong inertia in the code cannot agree with its own test.

The vehicle is made up so that each constant leaves its own trace:
b = 2, l = 3 (b l = 6), d = 5, m = 0.5 (1/m = 2), g = 10, Ix = 2, Iy = 4, Iz = 8.
Its gyroscopic ratios are all different, and differ from every ratio a swapped
inertia would give:

    k_phi   = (Iy - Iz)/Ix = (4 - 8)/2 = -2
    k_theta = (Iz - Ix)/Iy = (8 - 2)/4 = 1.5
    k_psi   = (Ix - Iy)/Iz = (2 - 4)/8 = -0.25

Angles are 0, pi/6, pi/4, pi/3 and pi/2 (sin, cos: 0, 1; 1/2, sqrt3/2;
sqrt2/2, sqrt2/2; sqrt3/2, 1/2; 1, 0).
"""
import math

import numpy as np
import pytest

from quad_fmu.dynamics import f
from quad_fmu.rotor_map import mixer, rotor_speeds_from_u, rotor_squares, u_from_rotor_speeds
from quad_fmu.linear_models import bl1, bl2, sdc
from quad_fmu.names import N_INPUTS, N_STATES, State as S
from quad_fmu.params import VehicleParams

P = VehicleParams(b=2.0, l=3.0, d=5.0, m=0.5, g=10.0, Ix=2.0, Iy=4.0, Iz=8.0)

R3, R2, R6 = math.sqrt(3.0), math.sqrt(2.0), math.sqrt(6.0)
PI = math.pi


def close(actual, expected, what):
    """Equal to 1e-12 (relative, and absolute for zeros), naming the term on failure."""
    np.testing.assert_allclose(actual, expected, rtol=1e-12, atol=1e-12, err_msg=what)


def state(**values):
    """A 12-state with the named entries set, the rest zero."""
    x = np.zeros(N_STATES)
    for name, value in values.items():
        x[S[name]] = value
    return x


def inputs(u1=0.0, u2=0.0, u3=0.0, u4=0.0):
    return np.array((u1, u2, u3, u4))


# --- eq. 4: u = M w^2 -------------------------------------------------------------------

def test_mixer_is_eq_4():
    # Rows u1..u4, columns w1^2..w4^2, with b = 2, b l = 6, d = 5:
    #   u1 = b (w1^2 + w2^2 + w3^2 + w4^2)  -> ( 2,  2, 2,  2)
    #   u2 = b l (w4^2 - w2^2)              -> ( 0, -6, 0,  6)
    #   u3 = b l (w3^2 - w1^2)              -> (-6,  0, 6,  0)
    #   u4 = d (w1^2 - w2^2 + w3^2 - w4^2)  -> ( 5, -5, 5, -5)
    expected = {"u1 (thrust)": (2, 2, 2, 2), "u2 (roll torque)": (0, -6, 0, 6),
                "u3 (pitch torque)": (-6, 0, 6, 0), "u4 (yaw torque)": (5, -5, 5, -5)}
    M = mixer(P)
    for row, (name, values) in enumerate(expected.items()):
        close(M[row], values, f"eq. 4 row {name} of the mixer")


@pytest.mark.parametrize("rotor,expected", [
    # one rotor at w = 2 (w^2 = 4): u = 4 * (column of M)
    (0, (8.0, 0.0, -24.0, 20.0)),    # w1: u1 = 2*4, u2 = 0, u3 = -6*4, u4 = +5*4
    (1, (8.0, -24.0, 0.0, -20.0)),   # w2: u1 = 2*4, u2 = -6*4, u3 = 0, u4 = -5*4
    (2, (8.0, 0.0, 24.0, 20.0)),     # w3: u1 = 2*4, u2 = 0, u3 = +6*4, u4 = +5*4
    (3, (8.0, 24.0, 0.0, -20.0)),    # w4: u1 = 2*4, u2 = +6*4, u3 = 0, u4 = -5*4
])
def test_each_rotor_alone(rotor, expected):
    w = np.zeros(4)
    w[rotor] = 2.0
    u = u_from_rotor_speeds(w, P)
    for i, name in enumerate(("u1", "u2", "u3", "u4")):
        close(u[i], expected[i], f"eq. 4 {name} from rotor w{rotor + 1} alone")


# w = (1, 2, 3, 4), so w^2 = (1, 4, 9, 16):
#   u1 = 2 (1 + 4 + 9 + 16) = 60
#   u2 = 6 (16 - 4)         = 72
#   u3 = 6 (9 - 1)          = 48
#   u4 = 5 (1 - 4 + 9 - 16) = -50
W = np.array((1.0, 2.0, 3.0, 4.0))
U_OF_W = (60.0, 72.0, 48.0, -50.0)


def test_u_from_rotor_speeds_all_rows():
    u = u_from_rotor_speeds(W, P)
    for i, name in enumerate(("u1 = b sum w^2", "u2 = b l (w4^2 - w2^2)",
                              "u3 = b l (w3^2 - w1^2)", "u4 = d (w1^2 - w2^2 + w3^2 - w4^2)")):
        close(u[i], U_OF_W[i], f"eq. 4 {name}")


def test_rotor_squares_inverts_eq_4():
    # Solved by hand: w1^2 + w3^2 = (u1/b + u4/d)/2, w2^2 + w4^2 = (u1/b - u4/d)/2, so
    #   w1^2 = u1/(4b) - u3/(2bl) + u4/(4d) = 60/8 - 48/12 - 50/20 = 7.5 - 4 - 2.5 = 1
    #   w2^2 = u1/(4b) - u2/(2bl) - u4/(4d) = 7.5 - 72/12 + 2.5     = 7.5 - 6 + 2.5 = 4
    #   w3^2 = u1/(4b) + u3/(2bl) + u4/(4d) = 7.5 + 4 - 2.5         = 9
    #   w4^2 = u1/(4b) + u2/(2bl) - u4/(4d) = 7.5 + 6 + 2.5         = 16
    w2 = rotor_squares(np.array(U_OF_W), P)
    for i, value in enumerate((1.0, 4.0, 9.0, 16.0)):
        close(w2[i], value, f"inverse of eq. 4: w{i + 1}^2")


@pytest.mark.parametrize("u,expected,what", [
    # 1/(4b) = 1/8, 1/(2bl) = 1/12, 1/(4d) = 1/20
    ((1, 0, 0, 0), (1 / 8, 1 / 8, 1 / 8, 1 / 8), "thrust u1 = 1 shared by all four rotors"),
    ((0, 1, 0, 0), (0, -1 / 12, 0, 1 / 12), "roll torque u2 = 1 from w4^2 - w2^2"),
    ((0, 0, 1, 0), (-1 / 12, 0, 1 / 12, 0), "pitch torque u3 = 1 from w3^2 - w1^2"),
    ((0, 0, 0, 1), (1 / 20, -1 / 20, 1 / 20, -1 / 20), "yaw torque u4 = 1 from w1,w3 - w2,w4"),
])
def test_rotor_squares_each_input_alone(u, expected, what):
    close(rotor_squares(np.array(u, dtype=float), P), expected, f"inverse of eq. 4: {what}")


def test_rotor_speeds_within_limits_are_exact():
    w, saturated = rotor_speeds_from_u(np.array(U_OF_W), P, w_max=5.0)
    close(w, W, "rotor speeds of u = (60, 72, 48, -50) below w_max = 5")
    assert saturated is False, "no rotor over its limit, yet saturation reported"


def test_rotor_speeds_are_clipped_to_zero_and_w_max():
    # w^2 = (-1, 4, 9, 25) needs u1 = 2 (-1 + 4 + 9 + 25) = 74, u2 = 6 (25 - 4) = 126,
    # u3 = 6 (9 + 1) = 60, u4 = 5 (-1 - 4 + 9 - 25) = -105.
    # Clipped to [0, w_max^2 = 16]: (0, 4, 9, 16), so w = (0, 2, 3, 4).
    w, saturated = rotor_speeds_from_u(np.array((74.0, 126.0, 60.0, -105.0)), P, w_max=4.0)
    close(w, (0.0, 2.0, 3.0, 4.0), "w^2 = -1 clipped to 0 and w^2 = 25 to w_max^2 = 16")
    assert saturated is True, "clipped rotors not reported as saturated"


def test_rotor_speeds_use_per_rotor_and_default_limits():
    # w_max per rotor (0.5, 5, 5, 5): w1 = 1 clipped to 0.5, the rest exact.
    w, saturated = rotor_speeds_from_u(np.array(U_OF_W), P, w_max=np.array((0.5, 5, 5, 5)))
    close(w, (0.5, 2.0, 3.0, 4.0), "per-rotor w_max clips rotor 1 only")
    assert saturated is True, "per-rotor clip not reported as saturated"
    # No w_max given: the vehicle's, here 3, clips w4 = 4 to 3.
    w, saturated = rotor_speeds_from_u(np.array(U_OF_W), P.replace(w_max=3.0))
    close(w, (1.0, 2.0, 3.0, 3.0), "default w_max = p.w_max = 3 clips rotor 4")
    assert saturated is True, "clip at the vehicle's w_max not reported as saturated"


# --- eq. 5: x_dot = f(x, u) -------------------------------------------------------------

def test_integrator_rows_are_the_rates():
    x = state(x=-7.0, y=-8.0, z=-9.0, x_dot=1.0, y_dot=2.0, z_dot=3.0,
              phi_dot=0.4, theta_dot=0.5, psi_dot=0.6)
    xd = f(x, inputs(), P)
    for row, rate, value in ((S.x, "x_dot", 1.0), (S.y, "y_dot", 2.0), (S.z, "z_dot", 3.0),
                             (S.phi, "phi_dot", 0.4), (S.theta, "theta_dot", 0.5),
                             (S.psi, "psi_dot", 0.6)):
        close(xd[row], value, f"d/dt {row.name} = {rate}")


# Thrust u1 = 3, so u1/m = 3/0.5 = 6. Each state makes one product of the brackets
#   x: cos phi sin theta cos psi + sin phi sin psi
#   y: cos phi sin theta sin psi - sin phi cos psi
#   z: cos phi cos theta
# non-zero (with x_ddot, y_ddot, z_ddot = 6 * bracket, minus g = 10 for z).
TRANSLATION_CASES = [
    # phi = 0, theta = pi/6, psi = 0: only cos phi sin theta cos psi = 1 * 1/2 * 1 = 1/2
    #   x_ddot = 6 * 1/2 = 3, y_ddot = 6 * (1 * 1/2 * 0 - 0 * 1) = 0,
    #   z_ddot = 6 * 1 * sqrt3/2 - 10 = 3 sqrt3 - 10
    ("theta only, psi = 0", dict(theta=PI / 6), (3.0, 0.0, 3 * R3 - 10)),
    # phi = 0, theta = pi/6, psi = pi/2: only cos phi sin theta sin psi = 1/2
    #   x_ddot = 6 * (1 * 1/2 * 0 + 0 * 1) = 0, y_ddot = 6 * 1/2 = 3, z_ddot = 3 sqrt3 - 10
    ("theta only, psi = pi/2", dict(theta=PI / 6, psi=PI / 2), (0.0, 3.0, 3 * R3 - 10)),
    # phi = pi/6, theta = 0, psi = pi/2: only sin phi sin psi = 1/2 * 1
    #   x_ddot = 6 * (sqrt3/2 * 0 * 0 + 1/2 * 1) = 3, y_ddot = 6 * (0 - 1/2 * 0) = 0,
    #   z_ddot = 6 * sqrt3/2 * 1 - 10 = 3 sqrt3 - 10
    ("phi only, psi = pi/2", dict(phi=PI / 6, psi=PI / 2), (3.0, 0.0, 3 * R3 - 10)),
    # phi = pi/6, theta = 0, psi = 0: only -sin phi cos psi = -1/2
    #   x_ddot = 6 * (0 + 1/2 * 0) = 0, y_ddot = 6 * (0 - 1/2 * 1) = -3, z_ddot = 3 sqrt3 - 10
    ("phi only, psi = 0", dict(phi=PI / 6), (0.0, -3.0, 3 * R3 - 10)),
    # phi = pi/3, theta = pi/6, psi = 0: z_ddot = 6 * 1/2 * sqrt3/2 - 10 = 3 sqrt3/2 - 10
    #   x_ddot = 6 * (1/2 * 1/2 * 1 + sqrt3/2 * 0) = 3/2
    #   y_ddot = 6 * (1/2 * 1/2 * 0 - sqrt3/2 * 1) = -3 sqrt3
    ("phi = pi/3, theta = pi/6", dict(phi=PI / 3, theta=PI / 6), (1.5, -3 * R3, 1.5 * R3 - 10)),
    # phi = pi/6, theta = pi/4, psi = pi/3 (all products non-zero):
    #   x: sqrt3/2 * sqrt2/2 * 1/2 + 1/2 * sqrt3/2 = sqrt6/8 + sqrt3/4
    #      x_ddot = 6 (sqrt6/8 + sqrt3/4) = 3 sqrt6/4 + 3 sqrt3/2
    #   y: sqrt3/2 * sqrt2/2 * sqrt3/2 - 1/2 * 1/2 = 3 sqrt2/8 - 1/4
    #      y_ddot = 6 (3 sqrt2/8 - 1/4) = 9 sqrt2/4 - 3/2
    #   z: sqrt3/2 * sqrt2/2 = sqrt6/4, z_ddot = 6 sqrt6/4 - 10 = 3 sqrt6/2 - 10
    ("all angles", dict(phi=PI / 6, theta=PI / 4, psi=PI / 3),
     (3 * R6 / 4 + 3 * R3 / 2, 9 * R2 / 4 - 1.5, 1.5 * R6 - 10)),
]


@pytest.mark.parametrize("label,angles,expected", TRANSLATION_CASES,
                         ids=[case[0] for case in TRANSLATION_CASES])
def test_translational_rows(label, angles, expected):
    xd = f(state(x=1.0, y=2.0, z=3.0, **angles), inputs(u1=3.0), P)
    for row, value in zip((S.x_dot, S.y_dot, S.z_dot), expected):
        close(xd[row], value, f"eq. 5 {row.name} row, {label}")


def test_level_thrust_balances_gravity_only_through_m_and_g():
    # Level, u1 = 4: z_ddot = 4/0.5 * 1 - 10 = -2; no thrust: z_ddot = -g = -10.
    close(f(state(), inputs(u1=4.0), P)[S.z_dot], -2.0, "z_ddot = u1/m - g when level")
    close(f(state(), inputs(), P)[S.z_dot], -10.0, "z_ddot = -g without thrust")


def test_external_force_over_m():
    # F = (1, 2, 3) N, m = 0.5, no thrust: (1/0.5, 2/0.5, 3/0.5 - 10) = (2, 4, -4)
    xd = f(state(), inputs(), P, force=np.array((1.0, 2.0, 3.0)))
    close(xd[S.x_dot], 2.0, "x_ddot = Fx/m")
    close(xd[S.y_dot], 4.0, "y_ddot = Fy/m")
    close(xd[S.z_dot], -4.0, "z_ddot = Fz/m - g")


ROT = (S.phi_dot, S.theta_dot, S.psi_dot)


@pytest.mark.parametrize("rates,expected,term", [
    # theta_dot = 3, psi_dot = 5: phi_ddot = (Iy - Iz)/Ix * 3 * 5 = (4 - 8)/2 * 15 = -30
    (dict(theta_dot=3.0, psi_dot=5.0), (-30.0, 0.0, 0.0), "(Iy - Iz)/Ix theta_dot psi_dot"),
    # phi_dot = 2, psi_dot = 5: theta_ddot = (Iz - Ix)/Iy * 2 * 5 = (8 - 2)/4 * 10 = 15
    (dict(phi_dot=2.0, psi_dot=5.0), (0.0, 15.0, 0.0), "(Iz - Ix)/Iy phi_dot psi_dot"),
    # phi_dot = 2, theta_dot = 3: psi_ddot = (Ix - Iy)/Iz * 2 * 3 = (2 - 4)/8 * 6 = -1.5
    (dict(phi_dot=2.0, theta_dot=3.0), (0.0, 0.0, -1.5), "(Ix - Iy)/Iz phi_dot theta_dot"),
    # one rate alone makes no gyroscopic torque
    (dict(phi_dot=2.0), (0.0, 0.0, 0.0), "phi_dot alone"),
    (dict(theta_dot=3.0), (0.0, 0.0, 0.0), "theta_dot alone"),
    (dict(psi_dot=5.0), (0.0, 0.0, 0.0), "psi_dot alone"),
])
def test_gyroscopic_terms(rates, expected, term):
    xd = f(state(**rates), inputs(), P)
    for row, value in zip(ROT, expected):
        close(xd[row], value, f"eq. 5 {row.name} row with {term}")


@pytest.mark.parametrize("torque,expected", [
    # 6 N m over its own inertia: u2/Ix = 6/2 = 3, u3/Iy = 6/4 = 1.5, u4/Iz = 6/8 = 0.75
    ("u2", (3.0, 0.0, 0.0)),
    ("u3", (0.0, 1.5, 0.0)),
    ("u4", (0.0, 0.0, 0.75)),
])
def test_each_torque_over_its_own_inertia(torque, expected):
    xd = f(state(), inputs(**{torque: 6.0}), P)
    for row, value in zip(ROT, expected):
        close(xd[row], value, f"eq. 5 {row.name} row with {torque} = 6 alone")


# The combined point used for f and the three linear models:
X_C = state(x=1.0, x_dot=0.5, y=2.0, y_dot=-1.0, z=3.0, z_dot=0.25,
            phi=PI / 6, phi_dot=2.0, theta=PI / 4, theta_dot=3.0, psi=PI / 3, psi_dot=5.0)
U_C = inputs(3.0, 4.0, 8.0, 4.0)
# f(X_C, U_C), by hand (u1/m = 6; brackets as in the "all angles" case above):
F_C = np.array((
    0.5, 3 * R6 / 4 + 3 * R3 / 2,     # x_dot; x_ddot
    -1.0, 9 * R2 / 4 - 1.5,           # y_dot; y_ddot
    0.25, 1.5 * R6 - 10,              # z_dot; z_ddot
    2.0, -2 * 3 * 5 + 4 / 2,          # phi_dot;   -2 * 15 + 2 = -28
    3.0, 1.5 * 2 * 5 + 8 / 4,         # theta_dot; 15 + 2 = 17
    5.0, -0.25 * 2 * 3 + 4 / 8,       # psi_dot;   -1.5 + 0.5 = -1
))


def test_f_at_the_combined_point():
    xd = f(X_C, U_C, P)
    for row in S:
        close(xd[row], F_C[row], f"eq. 5 d/dt {row.name} at the combined point")


# --- linear models at the combined point ----------------------------------------------

CHAIN = {(S.x, S.x_dot): 1.0, (S.y, S.y_dot): 1.0, (S.z, S.z_dot): 1.0,
         (S.phi, S.phi_dot): 1.0, (S.theta, S.theta_dot): 1.0, (S.psi, S.psi_dot): 1.0}
# 1/Ix = 1/2, 1/Iy = 1/4, 1/Iz = 1/8
TORQUES = {(S.phi_dot, 1): 0.5, (S.theta_dot, 2): 0.25, (S.psi_dot, 3): 0.125}
# bracket / m at X_C: 2 (sqrt6/8 + sqrt3/4), 2 (3 sqrt2/8 - 1/4), 2 sqrt6/4
THRUST_DIRECTION = {(S.x_dot, 0): R6 / 4 + R3 / 2, (S.y_dot, 0): 3 * R2 / 4 - 0.5,
                    (S.z_dot, 0): R6 / 2}
# bl2 and sdc: the paper's factorization of the gyroscopic terms, one entry a row:
#   phi row   k_phi   psi_dot  (times theta_dot) = -2 * 5     = -10
#   theta row k_theta phi_dot  (times psi_dot)   = 1.5 * 2    = 3
#   psi row   k_psi   theta_dot (times phi_dot)  = -0.25 * 3  = -0.75
GYRO_FACTORED = {(S.phi_dot, S.theta_dot): -10.0, (S.theta_dot, S.psi_dot): 3.0,
                 (S.psi_dot, S.phi_dot): -0.75}
GRAVITY = {S.z_dot: -10.0}


STATE_NAMES = [s.name for s in S]
INPUT_NAMES = ["u1", "u2", "u3", "u4"]


def check_entries(M, expected, what, column_names):
    """Every entry of M: the hand value where listed, zero elsewhere."""
    for row, col in np.ndindex(M.shape):
        close(M[row, col], expected.get((row, col), 0.0),
              f"{what}[{STATE_NAMES[row]}, {column_names[col]}]")


def check_model(model, A, B, e=None):
    check_entries(model.A, A, "A", STATE_NAMES)
    check_entries(model.B, B, "B", INPUT_NAMES)
    if e is not None:
        for row in S:
            close(model.e[row], e.get(row, 0.0), f"e[{row.name}]")
    close(model.A @ X_C + model.B @ U_C + model.e, F_C,
          "A x + B u + e differs from the hand-derived f at the linearization point")


def test_bl1_is_the_jacobian_by_hand():
    # d/d(angle) of 6 * bracket at phi = pi/6, theta = pi/4, psi = pi/3:
    #   d x_ddot/d phi   = 6 (-sph sth cps + cph sps) = 6 (-sqrt2/8 + 3/4) = -3 sqrt2/4 + 9/2
    #   d x_ddot/d theta = 6 cph cth cps = 6 sqrt3/2 sqrt2/2 1/2          = 3 sqrt6/4
    #   d x_ddot/d psi   = 6 (-cph sth sps + sph cps) = 6 (-3 sqrt2/8 + 1/4) = -9 sqrt2/4 + 3/2
    #   d y_ddot/d phi   = 6 (-sph sth sps - cph cps) = 6 (-sqrt6/8 - sqrt3/4) = -3 sqrt6/4 - 3 sqrt3/2
    #   d y_ddot/d theta = 6 cph cth sps = 6 sqrt3/2 sqrt2/2 sqrt3/2      = 9 sqrt2/4
    #   d y_ddot/d psi   = 6 (cph sth cps + sph sps) = 6 (sqrt6/8 + sqrt3/4) = 3 sqrt6/4 + 3 sqrt3/2
    #   d z_ddot/d phi   = -6 sph cth = -6 1/2 sqrt2/2                     = -3 sqrt2/2
    #   d z_ddot/d theta = -6 cph sth = -6 sqrt3/2 sqrt2/2                 = -3 sqrt6/2
    # Gyroscopic (phi_dot = 2, theta_dot = 3, psi_dot = 5):
    #   d phi_ddot/d theta_dot = k_phi psi_dot     = -2 * 5    = -10
    #   d phi_ddot/d psi_dot   = k_phi theta_dot   = -2 * 3    = -6
    #   d theta_ddot/d phi_dot = k_theta psi_dot   = 1.5 * 5   = 7.5
    #   d theta_ddot/d psi_dot = k_theta phi_dot   = 1.5 * 2   = 3
    #   d psi_ddot/d phi_dot   = k_psi theta_dot   = -0.25 * 3 = -0.75
    #   d psi_ddot/d theta_dot = k_psi phi_dot     = -0.25 * 2 = -0.5
    A = dict(CHAIN)
    A.update({
        (S.x_dot, S.phi): -3 * R2 / 4 + 4.5, (S.x_dot, S.theta): 3 * R6 / 4,
        (S.x_dot, S.psi): -9 * R2 / 4 + 1.5,
        (S.y_dot, S.phi): -3 * R6 / 4 - 3 * R3 / 2, (S.y_dot, S.theta): 9 * R2 / 4,
        (S.y_dot, S.psi): 3 * R6 / 4 + 3 * R3 / 2,
        (S.z_dot, S.phi): -3 * R2 / 2, (S.z_dot, S.theta): -3 * R6 / 2,
        (S.phi_dot, S.theta_dot): -10.0, (S.phi_dot, S.psi_dot): -6.0,
        (S.theta_dot, S.phi_dot): 7.5, (S.theta_dot, S.psi_dot): 3.0,
        (S.psi_dot, S.phi_dot): -0.75, (S.psi_dot, S.theta_dot): -0.5,
    })
    check_model(bl1(X_C, U_C, P), A, {**THRUST_DIRECTION, **TORQUES})


def test_bl2_is_the_papers_factorization_by_hand():
    check_model(bl2(X_C, U_C, P), {**CHAIN, **GYRO_FACTORED},
                {**THRUST_DIRECTION, **TORQUES}, GRAVITY)


def test_sdc_keeps_u1_in_A_by_hand():
    # sinc(theta) = sin(pi/4)/(pi/4) = 2 sqrt2/pi, sinc(phi) = sin(pi/6)/(pi/6) = 3/pi, u1/m = 6:
    #   A[x_dot, theta] = 6 cph cps sinc(theta) = 6 sqrt3/2 1/2 2 sqrt2/pi    = 3 sqrt6/pi
    #   A[x_dot, phi]   = 6 sps sinc(phi)      = 6 sqrt3/2 3/pi              = 9 sqrt3/pi
    #   A[y_dot, theta] = 6 cph sps sinc(theta) = 6 sqrt3/2 sqrt3/2 2 sqrt2/pi = 9 sqrt2/pi
    #   A[y_dot, phi]   = -6 cps sinc(phi)     = -6 1/2 3/pi                 = -9/pi
    # (times theta = pi/4 and phi = pi/6 they give x_ddot = 3 sqrt6/4 + 3 sqrt3/2 and
    # y_ddot = 9 sqrt2/4 - 3/2, as f does)
    A = {**CHAIN, **GYRO_FACTORED,
         (S.x_dot, S.theta): 3 * R6 / PI, (S.x_dot, S.phi): 9 * R3 / PI,
         (S.y_dot, S.theta): 9 * R2 / PI, (S.y_dot, S.phi): -9 / PI}
    B = {(S.z_dot, 0): R6 / 2, **TORQUES}
    check_model(sdc(X_C, U_C, P), A, B, GRAVITY)


def test_models_have_the_right_shapes():
    for model in (bl1, bl2, sdc):
        A, B, e = model(X_C, U_C, P)
        assert A.shape == (N_STATES, N_STATES) and B.shape == (N_STATES, N_INPUTS)
        assert e.shape == (N_STATES,)
