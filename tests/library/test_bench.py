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


def test_vehicle_matrix_runs_each_cell_on_its_vehicle_and_judges_it():
    """Two cells of the vehicle matrix, short: the Crazyflie flies with its rotor limits
    and motor lag, the faulted row under the combined faults; the verdicts follow from
    the cells' numbers; the report shows every cell."""
    from bench import vehicles
    from quad_fmu.scenarios import COMBINED_FAULTS
    m = vehicles.run_vehicles(["crazyflie2"], ["hover"], ["RHC tuned", "SE3", "CascadedPID"],
                              stop=1.0)
    assert set(m["rows"]) == {"crazyflie2", "crazyflie2+faults"}
    sc = vehicles.matrix_scenario("crazyflie2", "hover")
    assert sc.rotor_limits and sc.tau_motor == 0.072 and sc.preset == "crazyflie2"
    faulted = vehicles.matrix_scenario("crazyflie2", "hover", faults=True)
    assert faulted.name.endswith("+" + "+".join(COMBINED_FAULTS))
    cells = m["rows"]["crazyflie2"]["cells"]["hover"]
    for c in cells.values():
        assert c["end_time"] == pytest.approx(1.0) and not c["diverged"]
    (v,) = [x for x in m["verdicts"] if x["row"] == "crazyflie2"]
    rhc, pid, se3 = (tracking.position_rmse(cells[k]) for k in ("RHC tuned", "CascadedPID",
                                                                 "SE3"))
    assert v["beats_pid"] == (rhc < pid)
    assert v["within_se3"] == (rhc <= 1.1 * se3)
    assert v["met"] == (v["beats_pid"] and v["within_se3"])
    text = "\n".join(vehicles.markdown(m))
    assert "`crazyflie2+faults`" in text and f"{rhc:.3g}" in text
    json.dumps(m)


def test_vehicle_verdicts_by_hand():
    """A lost baseline is beaten by a controller that flies; a lost RHC fails its cell;
    10 % above SE(3) is still a match, 11 % is not."""
    from bench.vehicles import verdicts

    def cell(r, lost=False):
        return {"rmse": {"x": r, "y": 0.0, "z": 0.0, "psi": 0.0}, "diverged": lost}

    def judge(rhc, pid, se3):
        m = {"rows": {"v": {"cells": {"c": {"RHC tuned": rhc, "CascadedPID": pid,
                                            "SE3": se3}}}}}
        return verdicts(m)[0]

    assert judge(cell(0.2), cell(0.3), cell(0.2 / 1.1 + 1e-9))["met"]
    v = judge(cell(0.2), cell(0.3), cell(0.18))
    assert not v["met"] and "more than 10% above SE3" in v["text"]
    v = judge(cell(0.2), cell(0.1), cell(1.0, lost=True))
    assert not v["met"] and v["within_se3"] and not v["beats_pid"]
    v = judge(cell(9.0, lost=True), cell(0.3), cell(0.3))
    assert not v["met"] and v["lost"] and "lost" in v["text"]
    assert judge(cell(0.5), cell(1.0, lost=True), cell(1.0, lost=True))["met"]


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


def test_a_figure_that_misses_its_target_never_prints_as_the_target():
    # 249.8x against >= 250x printed as "250x ... NOT met" reads as a contradiction
    assert report._num_vs(249.806, 250.0) == "249.8"
    assert report._num_vs(250.2, 250.0) == "250.2"
    assert report._num_vs(0.119526, 0.12) == "0.1195"
    assert report._num_vs(250.0, 250.0) == "250"           # equal: no extra digits
    assert report._num_vs(0.397, 0.28) == "0.397"           # already distinct
    assert report._target_value("< 0.317 (PID)") == 0.317
    assert report._target_value(">= 250x") == 250.0
    assert report._target_value("within 5 %") is None
    spread = {"median": 249.806, "min": 247.0, "max": 251.1, "q1": 249.1, "q3": 250.3, "n": 5}
    assert report._spread(spread, "x", target=250.0)[0] == "249.8x"
    row = {"name": "figure8: position RMSE [m]", "value": 0.119526, "target": "<= 0.12",
           "met": True}
    assert "| figure8: position RMSE [m] | 0.1195 | <= 0.12 |" in "\n".join(
        report.quality_table({"rows": [row]}))


def test_report_splits_the_native_period():
    spread = lambda v: {"median": v, "min": v, "max": v, "q1": v, "q3": v, "n": 3}
    nat = {"real_time_factor": {"native": spread(250.0), "python": spread(24.0),
                                "in-process": spread(30.0)},
           "controller_step_us": {"native": spread(22.7), "python": spread(250.0),
                                  "native_tuned": spread(41.0)},
           "native_tuned_replay_controls": 0.0,
           "native_period_split_us": {"period": 40.0, "controller": 22.7, "plant": 3.1,
                                      "master": 14.2},
           "vs_in_process": {"native": {"state": 1e-14}, "python": {"state": 0.0}},
           "targets": {"native_step_us": 40.0, "native_real_time_factor": 250.0,
                       "python_real_time_factor": 55.0},
           "met": {"native_step_us": True, "native_tuned_step_us": False,
                   "native_real_time_factor": True, "python_real_time_factor": False}}
    text = "\n".join(report.speed_summary({"native": nat}))
    assert "| 40.0 us | 22.7 + 3.1 + 14.2 us (master 36 %) |" in text
    tuned = [line for line in text.splitlines() if "every addition on (tuned)" in line]
    assert len(tuned) == 1 and "| 41 us |" in tuned[0] and "**NOT met**" in tuned[0]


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


# --- what the rotor envelope allows on steps (bench/envelope_bound.py) ------------------

def test_chain_response_is_the_integrated_chain():
    """The samples of G s equal an integrator chain driven by the held s, integrated by
    solve_ivp (DOP853, rtol 1e-12) interval by interval."""
    from scipy.integrate import solve_ivp

    from bench.envelope_bound import chain_response

    rng = np.random.default_rng(4)
    order, dt, n = 4, 0.1, 10
    G, h = chain_response(order, n * dt, dt, samples=2)
    s = rng.uniform(-1.0, 1.0, n)
    t_samples = (np.arange(2 * n) + 0.5) * h
    z, got = np.zeros(order), []
    for j in range(n):
        def rhs(t, z, u=s[j]):
            return np.append(z[1:], u)
        inside = t_samples[(t_samples >= j * dt) & (t_samples < (j + 1) * dt)]
        sol = solve_ivp(rhs, (j * dt, (j + 1) * dt), z, method="DOP853", rtol=1e-12,
                        atol=1e-15, t_eval=inside, dense_output=True)
        got += list(sol.y[0])
        z = sol.sol((j + 1) * dt)
    np.testing.assert_allclose(G @ s, got, rtol=1e-9, atol=1e-14)
    assert h == pytest.approx(dt / 2)


def test_least_step_error_single_integrator_by_hand():
    """y' in [-a, a], from 0 to 1: go at full speed, then stop; the error integral is
    the integral of (1 - a t)^2 over [0, 1/a] = 1 / (3 a)."""
    from bench.envelope_bound import least_step_error

    for a in (1.0, 2.0, 5.0):
        r = least_step_error(1, -a, a, window=3.0)
        assert r["integral"] == pytest.approx(1.0 / (3.0 * a), rel=1e-3)
    # A wider envelope never does worse, an asymmetric one on the side not used is free.
    assert least_step_error(2, -4.0, 4.0, window=3.0)["integral"] < \
        least_step_error(2, -2.0, 2.0, window=3.0)["integral"]
    assert least_step_error(2, -2.0, 4.0, window=3.0)["integral"] <= \
        least_step_error(2, -2.0, 2.0, window=3.0)["integral"] + 1e-12


def test_least_step_error_beats_the_time_optimal_move():
    """The bang-bang rest-to-rest move of a double integrator (a for 1/sqrt(a), then -a)
    is feasible, so its error integral bounds the least one from above; the least one
    stays within 20 % of it (the time-optimal move is nearly the least-squares one)."""
    from scipy.integrate import quad

    from bench.envelope_bound import least_step_error

    a = 4.0
    t1 = 1.0 / np.sqrt(a)

    def y(t):
        if t < t1:
            return 0.5 * a * t * t
        if t < 2 * t1:
            return 1.0 - 0.5 * a * (2 * t1 - t) ** 2
        return 1.0
    bang = quad(lambda t: (y(t) - 1.0) ** 2, 0.0, 2 * t1, points=[t1])[0]
    least = least_step_error(2, -a, a, window=3.0)["integral"]
    assert 0.8 * bang <= least <= bang


def test_envelope_bound_of_the_step_scenarios_and_runs_inside_it():
    """vcca2015: snap of x and y at most g^2 l m / I (with w_max = 2 w_hover,
    b w_max^2 = m g), z_ddot in [-g, 3 g]; the bound on vcca2015-fig3 is about 0.31 m.
    The tuned run under rotor limits, where the plant enforces the envelope, stays
    above it channel by channel."""
    from bench.envelope_bound import envelope_bound
    from quad_fmu.scenarios import with_variant

    p = VCCA2015
    b = envelope_bound(SCENARIOS["rotor-limits-tuned"])
    assert b["snap_bound_x"] == pytest.approx(p.g ** 2 * p.l * p.m / p.Iy, rel=1e-12)
    assert b["z_accel_bounds"] == pytest.approx((-p.g, 3.0 * p.g), rel=1e-12)
    assert 0.30 <= b["rmse_bound_m"] <= 0.32
    assert [s["output"] for s in b["steps"]] == ["x", "y", "z"]
    sc = with_variant(SCENARIOS["rotor-limits-tuned"], "tuned")
    res = sc.simulate()
    for s in b["steps"]:
        e = res[s["output"]] - res[f"{s['output']}_ref"]
        assert float(np.sum(e[1:] ** 2) * sc.delta) >= s["integral_m2s"], s["output"]
    m = tracking_metrics(res, sc.ref.steps, stop=sc.stop)
    assert np.sqrt(sum(m.rmse[k] ** 2 for k in "xyz")) >= b["rmse_bound_m"]
