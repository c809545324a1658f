"""RHCController: the paper's receding-horizon controller as an FMI 2.0 slave.

At every communication point t_k the controller (the paper's section 2.4) takes
the measured state x_k and the reference y_d = (x_ref, y_ref, z_ref, psi_ref),
and:

1. linearizes the model x_dot = A x + B u + e at (x_k, u_v), u_v the last
   control sent: model = 1 BL1 (Jacobian of eq. 5), 2 BL2 (the paper's
   state-dependent factorization; F below is singular at every state), 3 SDC (a
   controllable factorization keeping the last thrust in A). The affine term e
   (gravity) is kept; literal = true drops it from BL1, as the paper prints it;
2. forms F = [[A, B], [C, 0]] with C the selector of (x, y, z, psi); if F is
   singular or too badly conditioned it holds the last control (status 2);
3. solves F [x_s; u_s] = [-e; y_d] for the steady state holding the output at y_d;
4. solves A' L + L A - L B R^-1 B' L + Q = 0 for the stabilizing L (none: holds
   the last control, status 3), Q = diag(q1..q12), R = diag(r1..r4); with
   tuned_weights = true, Q and R are computed once, at initialization, from the
   controller's m, Ix, Iy, Iz, g and the design parameters w_xy .. authority_angle
   (quad_fmu.weights.tuned_weights: the hover closed-loop poles of each chain),
   and q1..r4 are not used;
5. outputs u = u_s - R^-1 B' L (x_k - x_s) and the rotor speeds w1..w4 that
   produce it (eq. 4, clipped to [0, w_max]; status 1 if clipping was needed).
   With rotor_limits = true u itself is clipped to what such rotors produce.

Timing: doStep(t, h) samples the inputs as set at t; after the step the outputs
are the new control, held until the next step. Before the first step they are
the hover input u = (m g, 0, 0, 0). The paper's controller takes any h; the
feedforward's differences, the observer and integral action assume h = delta,
and with one of them on a step of another size is refused. A master that steps
plant and controller in parallel (Jacobi) gives the paper's one-period
computation delay (its Fig. 2); one that steps the controller first and passes
its output to the plant within the same step (Gauss-Seidel) models an
instantaneous controller.

With feedforward and reference_derivatives true, the inputs x_ref_dot ..
psi_ref_dot and x_ref_ddot .. psi_ref_ddot are the reference's velocity and
acceleration (a host that has them); otherwise the controller differences the
sampled reference and those inputs are not used.

With rotor_limits true and observer_gain > 0, tau_motor (> 0) is the controller's
model of the motors' time constant: the observer's prediction applies the mean over
the step of what rotors lagging by tau_motor toward the commanded speeds produce (from
the speeds the controller models, the hover speeds at initialization), instead of the
command. Set it to the plant's motor time constant.

A thin adapter over quad_fmu.controller.RecedingHorizonController; its
variables are quad_fmu.fmi.slaves.variables.CONTROLLER_VARIABLES.
"""
from __future__ import annotations

from quad_fmu.controller import RecedingHorizonController
from quad_fmu.names import (REFERENCE_ACCEL_NAMES, REFERENCE_NAMES, REFERENCE_RATE_NAMES,
                            STATE_NAMES)

from .slave_base import SlaveBase
from .variables import CONTROLLER_VARIABLES, build_controller, controller_outputs


class RHCController(SlaveBase):
    """The receding-horizon controller (paper section 2.4) with BL1, BL2 or SDC."""

    description = ("Receding-horizon controller of Phuoc, Thang and Truong, 'Optimal Receding "
                   "Horizon Control for a Quadrotor' (VCCA 2015): linearize (BL1, BL2 or SDC), "
                   "solve the steady state and the Riccati equation, u = u_s - R^-1 B' L "
                   "(x - x_s), each communication step (quad-fmu)")
    VARIABLES = CONTROLLER_VARIABLES

    def build(self, values) -> RecedingHorizonController:
        return build_controller(values)

    def step(self, controller: RecedingHorizonController, values, t: float, h: float) -> None:
        controller.check_step_size(h, differences=not values["reference_derivatives"])
        if values["reference_derivatives"]:
            controller.step([values[n] for n in STATE_NAMES],
                            [values[n] for n in REFERENCE_NAMES],
                            [values[n] for n in REFERENCE_RATE_NAMES],
                            [values[n] for n in REFERENCE_ACCEL_NAMES])
        else:
            controller.step([values[n] for n in STATE_NAMES],
                            [values[n] for n in REFERENCE_NAMES])

    def outputs(self, controller: RecedingHorizonController) -> dict:
        return controller_outputs(controller)
