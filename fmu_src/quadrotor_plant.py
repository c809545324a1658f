"""QuadrotorPlant: the quadrotor of Phuoc, Thang and Truong (VCCA 2015) as an FMI 2.0 slave.

The state is the paper's eq. 2 in its order, x = (x, x_dot, y, y_dot, z, z_dot,
phi, phi_dot, theta, theta_dot, psi, psi_dot); the angle rates are Euler-angle
rates. The input is u = (u1, u2, u3, u4): total thrust [N] and the roll, pitch
and yaw torques [N m]. With an external force (Fx_ext, Fy_ext, Fz_ext) [N] in
the inertial frame (eq. 5 plus F/m):

    x_ddot     = u1/m (cos phi sin theta cos psi + sin phi sin psi) + Fx_ext/m
    y_ddot     = u1/m (cos phi sin theta sin psi - sin phi cos psi) + Fy_ext/m
    z_ddot     = u1/m  cos phi cos theta - g                      + Fz_ext/m
    phi_ddot   = (Iy - Iz)/Ix theta_dot psi_dot + u2/Ix
    theta_ddot = (Iz - Ix)/Iy phi_dot   psi_dot + u3/Iy
    psi_ddot   = (Ix - Iy)/Iz phi_dot theta_dot + u4/Iz

Rotor speeds w1..w4 [rad/s] and u are related by eq. 4: u1 = b (w1^2 + w2^2 +
w3^2 + w4^2), u2 = b l (w4^2 - w2^2), u3 = b l (w3^2 - w1^2), u4 = d (w1^2 - w2^2
+ w3^2 - w4^2).

Actuator: with rotor_limits = false (the default, the paper's case) u acts as
commanded and w1..w4 are the speeds eq. 4 gives for it (negative squares shown
as 0). With rotor_limits = true the command is mapped to w^2, clipped to
[0, w_max^2] (each rotor to its rotor_fraction of w_max), lagged by the
first-order motor model dw/dt = (w_cmd - w)/tau_motor (solved exactly over the
step; tau_motor = 0: no lag) and mapped back to the u the airframe feels.

Stepping: doStep(t, h) holds the inputs set at t over [t, t + h] (zero-order
hold) and integrates by classical Runge-Kutta 4 in ceil(h / max_step) equal
inner steps; its outputs are then the state at t + h and the rotor speeds the
actuator runs at. Before the first step they are the initial state and the
hover rotor speeds. Any h >= 0 is accepted that needs at most
quad_fmu.plant.MAX_INNER_STEPS (100 000) inner steps (500 s at the default
max_step); a longer step is refused with a message, so that no call keeps the
host waiting.

A thin adapter over quad_fmu.plant.Plant; its variables are
quad_fmu.fmi.slaves.variables.PLANT_VARIABLES.
"""
from __future__ import annotations

from quad_fmu.errors import InputError
from quad_fmu.names import FORCE_NAMES, INPUT_NAMES
from quad_fmu.plant import Plant

from .slave_base import SlaveBase
from .variables import PLANT_VARIABLES, START_NAMES, build_plant, plant_outputs


class QuadrotorPlant(SlaveBase):
    """The quadrotor plant (paper eq. 4-5) with an optional rotor-limit actuator model."""

    description = ("Quadrotor of Phuoc, Thang and Truong, 'Optimal Receding Horizon Control "
                   "for a Quadrotor' (VCCA 2015), eq. 5, with the input held over each "
                   "communication step and integrated by RK4 with inner steps; optional rotor "
                   "limits and motor lag (quad-fmu)")
    VARIABLES = PLANT_VARIABLES

    def build(self, values) -> Plant:
        return build_plant(values)

    def step(self, plant: Plant, values, t: float, h: float) -> None:
        plant.set_input([values[n] for n in INPUT_NAMES], [values[n] for n in FORCE_NAMES])
        try:
            plant.advance(h)
        except InputError as exc:        # a refused step leaves the state as it was
            if not (plant.x0.any() and (plant.x == plant.x0).all()):
                raise
            # Still at the initial state: name the parameters that set its largest entries.
            largest = sorted(zip(START_NAMES, plant.x0.tolist()), key=lambda nv: -abs(nv[1]))
            raise InputError(f"{exc} (the initial state: " + ", ".join(
                f"{name}={v!r}" for name, v in largest[:3]) + ")") from None

    def outputs(self, plant: Plant) -> dict:
        return plant_outputs(plant)
