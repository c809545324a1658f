"""The bench's correctness claims (unit tier, no FMUs): the fast Riccati path, the
naive baselines it is compared with, the cascaded PID, and the bench running headless.

Speed itself is not tested here (the machine is shared): ``quad-fmu bench`` reports it.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bench import naive, report, speed, tracking
from bench.timing import blas_threads_limited
from quad_fmu.baselines import CascadedPID, desaturate
from quad_fmu.controller import Status
from quad_fmu.dynamics import hover_input
from quad_fmu.rotor_map import rotor_squares
from quad_fmu.linear_models import bl1
from quad_fmu.metrics import tracking_metrics
from quad_fmu.params import VCCA2015
from quad_fmu.scenarios import SCENARIOS


@pytest.fixture(autouse=True)
def one_blas_thread():
    # Small matrices: BLAS threads only slow scipy's Schur solver down on a busy machine.
    with blas_threads_limited(1):
        yield


def test_fast_riccati_path_matches_schur_every_step_over_fig3():
    acc = speed.fast_path_accuracy("vcca2015-fig3")
    assert acc["same_length"] and acc["rows"] == 2001
    assert acc["position_m"] <= 1e-6, f"positions differ by {acc['position_m']:.3g} m"
    assert acc["angle_rad"] <= 1e-6, f"angles differ by {acc['angle_rad']:.3g} rad"
    assert acc["held"] == 0
    assert acc["worst_riccati_residual_fast"] < 1e-8, acc["worst_riccati_residual_fast"]
    # The bench's numbers (and its verdict) against the two closed loops run here:
    # the scenario's controller, and the same with Schur from scratch every step.
    import dataclasses
    sc = SCENARIOS["vcca2015-fig3"]
    fast = sc.simulate(controller=sc.make_controller())
    schur = sc.simulate(controller=dataclasses.replace(sc.make_controller(), warm_start=False))
    assert len(fast) == len(schur) == 2001
    position = max(np.abs(fast[c] - schur[c]).max() for c in ("x", "y", "z"))
    angle = max(np.abs(fast[c] - schur[c]).max() for c in ("phi", "theta", "psi"))
    assert position <= 1e-6 and angle <= 1e-6, (position, angle)
    assert (acc["position_m"], acc["angle_rad"]) == (position, angle)
    assert acc["met"] is True


def test_naive_jacobians_match_the_analytic_ones():
    rng = np.random.default_rng(5)
    ctrl = naive.NaiveRHC(VCCA2015)
    for _ in range(5):
        x = rng.normal(scale=0.3, size=12)
        u = hover_input(VCCA2015) + rng.normal(scale=0.01, size=4)
        A, B, _ = bl1(x, u, VCCA2015)
        A_fd, B_fd = ctrl.jacobians(x, u)
        assert np.allclose(A_fd, A, rtol=1e-6, atol=1e-7), np.abs(A_fd - A).max()
        assert np.allclose(B_fd, B, rtol=1e-6, atol=1e-7), np.abs(B_fd - B).max()


def test_naive_step_agrees_with_the_project_step_along_a_run():
    sc = SCENARIOS["vcca2015-fig3"]
    X, Y = speed.replay_inputs("vcca2015-fig3", steps=400)
    project, user = sc.make_controller(), naive.NaiveRHC(sc.controller_params)
    worst = 0.0
    for x, y in zip(X, Y):
        a, b = project.step(x, y), user.step(x, y)
        assert a.status in (Status.OK, Status.SATURATED)
        worst = max(worst, float(np.max(np.abs(a.u - b.u))))
    assert worst < 1e-7, f"naive and project controls differ by {worst:.3g}"


def test_ivp_closed_loop_reproduces_the_simulator():
    """The naive closed loop's timing is the simulator's (jacobi), so the two agree."""
    sc = SCENARIOS["vcca2015-fig3"].with_overrides(stop=1.5)
    ours = sc.simulate()
    ref = naive.ivp_closed_loop(sc, sc.make_controller(), method="DOP853", rtol=1e-10,
                                atol=1e-12)
    d = speed.differences(ours, ref)
    assert d["same_length"] and d["state"] < 1e-6, d
    assert np.allclose(ours["u1"], ref["u1"], atol=1e-8)


def test_pid_holds_hover():
    sc = SCENARIOS["hover"]
    result = sc.simulate(controller=CascadedPID(sc.controller_params, sc.delta))
    m = tracking_metrics(result, sc.ref.steps, stop=sc.stop)
    assert not m.diverged
    assert abs(result["z"][-1] - 1.0) < 0.02, f"z ends at {result['z'][-1]:.3f} m, not 1 m"
    assert m.settling_time["z@1"] is not None and m.settling_time["z@1"] < 8.0
    assert np.max(np.abs(result["x"])) < 1e-9 and np.max(np.abs(result["psi"])) < 1e-9
    assert np.all(result["status"] == Status.OK), "the tuned PID saturates in hover"


def test_pid_does_not_diverge_on_circle():
    sc = SCENARIOS["circle"]
    result = sc.simulate(controller=CascadedPID(sc.controller_params, sc.delta))
    m = tracking_metrics(result, sc.ref.steps, stop=sc.stop)
    assert not m.diverged and m.max_position_error < 1.5, m
    late = result["time"] > 10.0
    err = np.hypot(result["x"][late] - result["x_ref"][late],
                   result["y"][late] - result["y_ref"][late])
    assert err.max() < 0.3, f"lags the circle by up to {err.max():.2f} m after 10 s"


def test_desaturate_fits_the_rotors_and_keeps_thrust_first():
    p = VCCA2015
    top = p.max_rotor_speed ** 2
    for u in ([0.49, 0.3, 0.0, 0.8], [0.49, 0.01, -0.02, 0.05], [3.0, 0.1, 0.1, 0.1],
              [0.6, 0.0, 0.0, 0.0]):
        v = desaturate(np.array(u), p)
        w2 = rotor_squares(v, p)
        assert np.all(w2 >= -1e-9 * top) and np.all(w2 <= top * (1 + 1e-12)), w2
        assert v[0] == pytest.approx(min(u[0], 4 * p.b * top))
    feasible = np.array([0.49, 0.01, -0.01, 0.001])
    assert np.allclose(desaturate(feasible, p), feasible)


def test_tracking_bench_runs_headless(tmp_path):
    table = tracking.run_tracking(scenarios=["yaw180", "hover"],
                                  controllers=["RHC BL1", "RHC BL2", "CascadedPID"],
                                  stop=1.2, plot=True, out_dir=tmp_path)
    assert set(table["scenarios"]) == {"yaw180", "hover"}
    cell = table["scenarios"]["hover"]["cells"]["RHC BL2"]
    # BL2: F is singular at every state, so each of the 120 steps (1.2 s / 0.01 s) is held.
    assert cell["held"] == 120, cell["held"]
    assert set(cell["rmse"]) == {"x", "y", "z", "psi"}
    assert "z@1" in cell["settling_time"]
    assert [p.endswith("tracking_yaw180.png") for p in table["plots"]] == [True]
    assert (tmp_path / "tracking_yaw180.png").stat().st_size > 10_000
    text = "\n".join(report.tracking_tables(table))
    assert "`yaw180`" in text and "RHC BL2" in text
    json.dumps(table)


def test_tracking_bench_draws_the_side_by_side_figures(tmp_path):
    table = tracking.run_tracking(scenarios=["circle", "hover"],
                                  controllers=["RHC BL1", "RHC tuned", "CascadedPID", "HoverLQR"],
                                  stop=0.5, plot=True, out_dir=tmp_path)
    assert [Path(p).name for p in table["plots"]] == ["tracking_circle-side-by-side.png"]
    assert (tmp_path / "tracking_circle-side-by-side.png").read_bytes()[:4] == b"\x89PNG"


def test_report_marks_missing_fmu_parts_as_not_done():
    table = tracking.run_tracking(scenarios=["hover"], controllers=["HoverLQR"], stop=0.5)
    data = {"quick": True, "environment": {"date": "d", "cpu": "c", "cores": 2,
                                           "load_average": [0.0, 0.0, 0.0], "platform": "p",
                                           "python": "3", "blas": "b", "packages": {},
                                           "git": None},
            "command": "quad-fmu bench --quick", "wall_time_s": 1.0, "tracking": table,
            "speed": {"fmu": {"not_done": "no FMUs"}, "memory": {"not_done": "no FMUs"}}}
    text = report.markdown(data)
    assert "not done" in text and "no FMUs" in text
    assert "| `hover` |" in text


def test_quality_summary_judges_the_tuned_cells_against_the_targets():
    # Hand-made cells: position RMSE sqrt(x^2 + y^2 + z^2) of (0.06, 0.08, 0) = 0.1.
    def cell(x, y, z, outside=0, after=0, steady=0.001):
        return {"rmse": {"x": x, "y": y, "z": z, "psi": 0.0},
                "rmse_steady": {"x": steady, "y": 0.0, "z": 0.0, "psi": 0.0},
                "outside_envelope": outside, "outside_envelope_after_3s": after}
    table = {"scenarios": {
        "circle": {"cells": {"RHC tuned": cell(0.06, 0.08, 0.0, 31, 0, 0.004),
                             "CascadedPID": cell(0.2, 0.2, 0.1)}},
        "hover": {"cells": {"RHC tuned": cell(0.0, 0.0, 0.16, 0, 2),
                            "CascadedPID": cell(0.0, 0.0, 0.15)}}}}
    rows = {r["name"]: r for r in tracking.quality_summary(table)["rows"]}
    assert rows["circle: position RMSE [m]"]["value"] == pytest.approx(0.1)
    assert rows["circle: position RMSE [m]"]["met"]                   # <= 0.12
    assert not rows["hover: position RMSE [m]"]["met"]                # 0.16 > 0.15
    assert rows["circle: beats the cascaded PID"]["met"]
    assert not rows["hover: beats the cascaded PID"]["met"]          # 0.16 against 0.15
    assert rows["circle: position RMSE after 3 s [m]"]["met"]         # 4 mm <= 5 mm
    assert rows["circle: commands outside the rotor envelope after 3 s"]["met"]
    assert not rows["hover: commands outside the rotor envelope after 3 s"]["met"]
    assert "rotor-limits" not in " ".join(rows)                       # not in the table
    text = "\n".join(report.quality_table({"rows": list(rows.values())}))
    assert "| hover: position RMSE [m] | 0.16 | <= 0.15 | **NOT met** |" in text
