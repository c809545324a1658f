"""The real vehicles (crazyflie2, hummingbird, luukkonen2011) with their rotor limits and
motor lag, the tuned RHC (every addition, the vehicle's motor time constant in its
observer): flown under the combined faults (sensor noise, constant and turbulent wind,
a 20 % heavier vehicle and a motor lag of 0.05 s or the vehicle's own, if longer), on
the paper's steps and on the fast circle, never lost and with a bounded tilt.

The big steps (3 m in x and y, 2 m in z and 1.5 rad at once) under the same faults are
not flown here: the Crazyflie and the Hummingbird are lost there (the bench's vehicle
matrix reports it cell by cell).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from quad_fmu.metrics import tracking_metrics
from quad_fmu.params import VEHICLES
from quad_fmu.scenarios import COMBINED_FAULTS, on_vehicle, scenario, with_faults, with_variant

REAL = [name for name, v in VEHICLES.items() if v.real]
#: Never flipped. (Measured largest tilts: on the steps 16 to 17 degrees; on the fast
#: circle, which starts 2 m from the vehicle, 35 (crazyflie2) to 69 degrees
#: (hummingbird) in its first second.)
TILT_BOUND = math.radians(80.0)


def faulted(vehicle: str, name: str, stop: float):
    sc = with_variant(with_faults(on_vehicle(scenario(name), vehicle), COMBINED_FAULTS),
                      "tuned")
    return dataclasses.replace(sc, stop=stop)


def _fly(sc):
    res = sc.simulate()
    tilt = float(max(np.max(np.abs(res["phi"])), np.max(np.abs(res["theta"]))))
    return res, tracking_metrics(res, sc.ref.steps, stop=sc.stop), tilt


def test_every_real_vehicle_is_listed():
    assert set(REAL) == {"crazyflie2", "hummingbird", "luukkonen2011"}


@pytest.mark.parametrize("vehicle", REAL)
@pytest.mark.parametrize("name, stop", [("vcca2015-fig3", 7.0), ("fast-circle", 8.0)])
def test_combined_faults_under_rotor_limits_never_lose_a_real_vehicle(vehicle, name, stop):
    sc = faulted(vehicle, name, stop)
    p = VEHICLES[vehicle]
    assert sc.rotor_limits and sc.tau_motor == max(0.05, p.tau_motor)
    assert sc.controller_params.m == pytest.approx(sc.plant_params.m / 1.2)
    assert sc.sensor is not None and sc.force is not None
    res, m, tilt = _fly(sc)
    assert not m.diverged, vehicle
    assert tilt < TILT_BOUND, (vehicle, math.degrees(tilt))
    # inside the rotor envelope: every rotor speed the plant got is in [0, w_max]
    w = np.column_stack([res[f"ctrl.w{i}"] for i in range(1, 5)])
    assert w.min() >= 0.0 and w.max() <= p.params.max_rotor_speed * (1 + 1e-12)
    # the position error at the end is that of a vehicle flying its reference
    assert m.max_position_error < 3.0 and float(np.sqrt(
        sum((res[n][-1] - res[r][-1]) ** 2
            for n, r in (("x", "x_ref"), ("y", "y_ref"), ("z", "z_ref"))))) < 0.5
