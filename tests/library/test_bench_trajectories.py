"""Every trajectory of the bench's tracking table (every scenario x every controller)
and every fault on hover, against the numbers recorded in tests/helpers/data before the
library and the FMI layer were split: restructuring the code must not move them.
The rotor-limit cells of the two controllers that use the priority limiter (the
tuned RHC and the cascaded PID) were recorded again when the limiter was made
continuous at the envelope (quad_fmu.rotor_map.priority_scales); every cell of the
tuned RHC again when its target poles and observer gain were chosen from the sweep of
docs section 12 and a command within rounding of the envelope stopped counting as
saturated (quad_fmu.rotor_map.ENVELOPE_TOLERANCE). Four cells (yaw180 with BL1, the
tuned RHC on both rotor-limit scenarios, the weak-rotor fault) were recorded again when
the Riccati solver's warm start became the quadratic extrapolation of its last three
solutions: Newton then stops at another iterate within the residual tolerance, which
moved them by at most 3e-8 relative (an RMSE by at most 2e-9), and entries below 1e-13
by their rounding. The cascaded PID's cells were recorded again when its gains came to
follow from the tuned design poles and it gained feedforward; the tuned RHC's
mass-mismatch cell when the tuned weights' input normalization stopped depending on the
believed mass (r_norm = (1, tilt_length^2, tilt_length^2, yaw_length^2) instead of
(m^2, Ix^2, Iy^2, Iz^2), which on the true vcca2015 is the same problem and moves no
other cell); the tuned hover LQR, SE(3), the fast-circle and big-steps scenarios and the
mass+20 and mass-20 faults were recorded when they were added. The tuned RHC, the tuned
hover LQR, SE(3) and the cascaded PID on both rotor-limit scenarios were recorded again
when the tuned design came to be held within the rotors' torque authority under rotor
limits (quad_fmu.weights.design), which binds on vcca2015 only.

The recorded runs are in-process; the FMU path is checked against the in-process
one trajectory by trajectory in the integration tier (test_cosim.py).
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bench.tracking import CONTROLLERS
from quad_fmu.controller import Status
from quad_fmu.metrics import tracking_metrics
from quad_fmu.names import INPUT_NAMES, STATE_NAMES
from quad_fmu.scenarios import FAULTS, SCENARIOS, scenario, with_fault

RECORDED = json.loads((Path(__file__).resolve().parents[1] / "helpers" / "data"
                       / "bench_trajectories.json").read_text())


def check(sc, result, expected: dict) -> None:
    m = tracking_metrics(result, sc.ref.steps, stop=sc.stop)
    last = result[-1]
    assert len(result) == expected["rows"], "the run stopped at another time"
    assert float(result["time"][-1]) == expected["end_time"]
    assert int(result["held_steps"][-1]) == expected["held"], "held steps"
    assert int(np.count_nonzero(result["status"] == Status.SATURATED)) == expected["saturated"]
    assert m.diverged == expected["diverged"]
    # A run that is lost tumbles for seconds before the loss is declared and amplifies
    # rounding, so the BLAS kernels of the machine show there (yaw180 with the hover
    # LQR, recorded on a machine with other kernels: final state 2e-9 and final
    # control, which cancels large terms, 1.2e-6 apart, relative). The end of a lost
    # run is pinned to 1e-5; a run that is not lost, to 1e-9.
    rtol = 1e-5 if expected["diverged"] else 1e-9
    np.testing.assert_allclose([last[n] for n in STATE_NAMES], expected["final_state"],
                               rtol=rtol, atol=1e-12, err_msg="final state")
    np.testing.assert_allclose([last[n] for n in INPUT_NAMES], expected["final_u"],
                               rtol=rtol, atol=1e-12, err_msg="final control")
    for name, value in expected["rmse"].items():
        assert m.rmse[name] == pytest.approx(value, rel=rtol, abs=1e-12), f"RMSE of {name}"
    assert m.max_position_error == pytest.approx(expected["max_position_error"], rel=rtol)


@pytest.mark.parametrize("scenario_name", list(SCENARIOS))
def test_tracking_table_trajectories_are_the_recorded_ones(scenario_name):
    sc = SCENARIOS[scenario_name]
    for controller_name, make in CONTROLLERS.items():
        expected = RECORDED["tracking"][f"{scenario_name}|{controller_name}"]
        check(sc, sc.simulate(controller=make(sc)), expected)


def test_every_fault_on_hover_is_the_recorded_run():
    assert set(RECORDED["faults"]) == set(FAULTS)
    for name in FAULTS:
        sc = with_fault(scenario("hover"), name)
        check(sc, sc.simulate(), RECORDED["faults"][name])
