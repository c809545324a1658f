"""Every trajectory of the bench's tracking table (every scenario x every controller)
and every fault on hover, against the numbers recorded in tests/data before the
library and the FMI layer were split: restructuring the code must not move them.
The rotor-limit cells of the two controllers that use the priority limiter (the
tuned RHC and the cascaded PID) were recorded again when the limiter was made
continuous at the envelope (quad_fmu.rotor_map.priority_scales).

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

RECORDED = json.loads((Path(__file__).parent / "data" / "bench_trajectories.json").read_text())


def check(sc, result, expected: dict) -> None:
    m = tracking_metrics(result, sc.ref.steps, stop=sc.stop)
    last = result[-1]
    assert len(result) == expected["rows"], "the run stopped at another time"
    assert float(result["time"][-1]) == expected["end_time"]
    assert int(result["held_steps"][-1]) == expected["held"], "held steps"
    assert int(np.count_nonzero(result["status"] == Status.SATURATED)) == expected["saturated"]
    assert m.diverged == expected["diverged"]
    np.testing.assert_allclose([last[n] for n in STATE_NAMES], expected["final_state"],
                               rtol=1e-9, atol=1e-12, err_msg="final state")
    np.testing.assert_allclose([last[n] for n in INPUT_NAMES], expected["final_u"],
                               rtol=1e-9, atol=1e-12, err_msg="final control")
    for name, value in expected["rmse"].items():
        assert m.rmse[name] == pytest.approx(value, rel=1e-9, abs=1e-12), f"RMSE of {name}"
    assert m.max_position_error == pytest.approx(expected["max_position_error"], rel=1e-9)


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
