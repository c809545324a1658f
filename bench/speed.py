"""The speed bench: this project against what a user would write, side by side.

All on the ``vcca2015-fig3`` scenario (20 s at delta = 0.01 s, 2000 steps).
The machine may be shared: every figure is a median over repeats with its
spread, and every comparison is a ratio of runs interleaved in one process.

1. :func:`controller_step_speed`: the project's BL1 step (warm-started
   Newton-Kleinman, analytic Jacobian) against :class:`bench.naive.NaiveRHC`
   (finite differences, ``solve_continuous_are`` every step), replaying the
   states of a closed-loop run; :func:`fast_path_accuracy`: the closed loop with
   the fast path against the one with a from-scratch Schur solve every step.
2. and 3. :func:`fmu_speed`: the closed loop through the two FMUs with the FMPy
   master (real-time factor, loading reported separately) against in process.
4. :func:`closed_loop_vs_naive`: the in-process closed loop against the naive
   one (:func:`bench.naive.ivp_closed_loop`), and both against a DOP853
   rtol 1e-10 reference.
5. :mod:`bench.memory`: peak resident memory and growth over many runs.
"""
from __future__ import annotations

import ctypes
import dataclasses
import gc
import time

import numpy as np

from quad_fmu.controller import RecedingHorizonController
from quad_fmu.names import INPUT_NAMES, REFERENCE_NAMES, STATE_NAMES
from quad_fmu.scenarios import SCENARIOS, Scenario, with_variant

from .naive import NaiveRHC, ivp_closed_loop, state_matrix
from .timing import spread, timed

SCENARIO = "vcca2015-fig3"

#: Speed targets of the bench (the ratio each part is to reach).
TARGETS = {
    "controller_step_speedup": 5.0,      # naive step / project step, at least
    "fast_path_max_error": 1e-6,         # m and rad, at most
    "fmu_real_time_factor": 80.0,        # at least
    "fmu_overhead_ratio": 1.15,          # FMU run / in-process run, at most
    "closed_loop_speedup": 8.0,          # naive closed loop / project, per step, at least
    "closed_loop_max_error": 1e-6,       # plant trajectory against DOP853 rtol 1e-10
    "native_step_us": 40.0,              # controller doStep of the native FMU, at most
    "native_real_time_factor": 250.0,    # native FMUs through the FMPy master, at least
    "python_real_time_factor": 55.0,     # pythonfmu FMUs through the same master, at least
    "tuned_step_us": 200.0,              # Python controller step, every addition on, at most
    "tuned_over_paper_step": 1.5,        # tuned step / the paper's step, same run, at most
    "master_over_host": 1.3,             # native loop through the master / C host, at most
    "master_csv_over_host": 2.0,         # the same with a CSV row every period, at most
}

POSITIONS = ("x", "y", "z")
ANGLES = ("phi", "theta", "psi")


def _scenario(name: str = SCENARIO) -> Scenario:
    return SCENARIOS[name]


def differences(a: np.ndarray, b: np.ndarray) -> dict:
    """Largest absolute differences of two results over their common rows:
    positions [m], angles [rad], every state (its own unit)."""
    n = min(len(a), len(b))
    pos = max(float(np.max(np.abs(a[c][:n] - b[c][:n]))) for c in POSITIONS)
    ang = max(float(np.max(np.abs(a[c][:n] - b[c][:n]))) for c in ANGLES)
    state = float(np.max(np.abs(state_matrix(a[:n]) - state_matrix(b[:n]))))
    return {"position_m": pos, "angle_rad": ang, "state": state, "rows": n,
            "same_length": len(a) == len(b)}


def _controller(sc: Scenario, **changes) -> RecedingHorizonController:
    """The scenario's controller, with fields changed (e.g. ``warm_start=False``)."""
    c = sc.make_controller()
    return dataclasses.replace(c, **changes) if changes else c


# ---------------------------------------------------------------- 1. controller step

def fast_path_accuracy(scenario: str = SCENARIO) -> dict:
    """The closed loop with the fast Riccati path against Schur from scratch every step.

    Returns the largest position [m] and angle [rad] differences over the run,
    the worst Riccati relative residual of each, and the fast path's counts of
    Newton steps and Schur fallbacks.
    """
    sc = _scenario(scenario)
    fast, schur = _controller(sc), _controller(sc, warm_start=False)
    r_fast = sc.simulate(controller=fast)
    r_schur = sc.simulate(controller=schur)
    out = differences(r_fast, r_schur)
    out.update({
        "scenario": scenario,
        "steps": fast.diagnostics.steps,
        "worst_riccati_residual_fast": fast.diagnostics.worst_riccati_residual,
        "worst_riccati_residual_schur": schur.diagnostics.worst_riccati_residual,
        "newton_steps": fast.newton_steps,
        "schur_fallbacks": fast.schur_fallbacks,
        "held": fast.diagnostics.held,
        "target": TARGETS["fast_path_max_error"],
    })
    out["met"] = out["position_m"] <= out["target"] and out["angle_rad"] <= out["target"] \
        and out["same_length"]
    return out


def replay_inputs(scenario: str = SCENARIO, steps: int | None = None, result=None):
    """States and references a controller sees over a closed-loop run: (X, Y); the
    scenario's in-process run, or ``result`` (a recorded run) where given."""
    result = _scenario(scenario).simulate() if result is None else result
    X = np.column_stack([result[n] for n in STATE_NAMES])[:-1]
    Y = np.column_stack([result[n] for n in REFERENCE_NAMES])[:-1]
    return (X, Y) if steps is None else (X[:steps], Y[:steps])


def _replay(controller, X, Y) -> tuple[float, np.ndarray]:
    controller.reset()
    gc.collect()
    step = controller.step
    U = np.empty((len(X), 4))
    start = time.perf_counter()
    for i in range(len(X)):
        U[i] = step(X[i], Y[i]).u
    return time.perf_counter() - start, U


def controller_step_speed(steps: int = 2000, repeats: int = 7,
                          scenario: str = SCENARIO) -> dict:
    """Time per controller step: project (fast path), project (Schur), naive.

    Each repeat replays the same ``steps`` states of a closed-loop run through
    a fresh copy of each controller, in a rotating order; the ratios are per
    repeat. Also returns the largest difference of the naive controls from
    the project's along the replay.
    """
    sc = _scenario(scenario)
    X, Y = replay_inputs(scenario, steps)
    contestants = {
        "project": _controller(sc),
        "project_schur_every_step": _controller(sc, warm_start=False),
        "naive": NaiveRHC(sc.controller_params, np.diag(sc.q), np.diag(sc.r)),
    }
    names = list(contestants)
    times = {n: [] for n in names}
    controls = {}
    for rep in range(repeats):
        order = names[rep % len(names):] + names[:rep % len(names)]
        for name in order:
            wall, U = _replay(contestants[name], X, Y)
            times[name].append(wall / len(X))
            controls[name] = U
    t = {n: np.array(v) for n, v in times.items()}
    scale = float(np.max(np.abs(controls["project"]), axis=0).max())
    out = {
        "scenario": scenario, "steps": len(X), "repeats": repeats,
        "per_step_us": {n: spread(1e6 * v) for n, v in t.items()},
        "speedup_vs_naive": spread(t["naive"] / t["project"]),
        "speedup_vs_schur_every_step": spread(t["project_schur_every_step"] / t["project"]),
        "naive_vs_schur_every_step": spread(t["naive"] / t["project_schur_every_step"]),
        "naive_max_control_difference": float(np.max(np.abs(controls["naive"]
                                                           - controls["project"]))),
        "control_scale": scale,
        "target": TARGETS["controller_step_speedup"],
    }
    out["met"] = out["speedup_vs_naive"]["median"] >= out["target"]
    return out


def _replay_steps(controller, X, Y) -> np.ndarray:
    """Per-step wall times [s] of a replay of (X, Y) into a reset controller."""
    controller.reset()
    gc.collect()
    step, clock = controller.step, time.perf_counter
    times = np.empty(len(X))
    for i in range(len(X)):
        start = clock()
        step(X[i], Y[i])
        times[i] = clock() - start
    return times


def tuned_step_speed(steps: int = 2000, repeats: int = 5,
                     scenarios=("circle", SCENARIO)) -> dict:
    """The Python controller step with every addition on (the variant "tuned") beside
    the paper's, on the states and references of the tuned controller's own run of
    each scenario, interleaved (the order alternates per repeat). Per replay the median
    and the mean step; their medians over the repeats [us]."""
    out = {"steps": steps, "repeats": repeats, "target": TARGETS["tuned_step_us"],
           "scenarios": {}}
    for name in scenarios:
        sc = with_variant(_scenario(name), "tuned")
        result = sc.simulate()
        X = np.column_stack([result[n] for n in STATE_NAMES])[:-1][:steps]
        Y = np.column_stack([result[n] for n in REFERENCE_NAMES])[:-1][:steps]
        contestants = {"paper": _scenario(name).make_controller(),
                       "tuned": sc.make_controller()}
        median = {n: [] for n in contestants}
        mean = {n: [] for n in contestants}
        for rep in range(repeats):
            for n in (("paper", "tuned") if rep % 2 == 0 else ("tuned", "paper")):
                t = _replay_steps(contestants[n], X, Y)
                median[n].append(1e6 * float(np.median(t)))
                mean[n].append(1e6 * float(np.mean(t)))
        out["scenarios"][name] = {
            "median_step_us": {n: spread(v) for n, v in median.items()},
            "mean_step_us": {n: spread(v) for n, v in mean.items()},
            "tuned_over_paper": spread([a / b for a, b in zip(median["tuned"],
                                                               median["paper"])]),
            "steps": len(X)}
    out["met"] = all(v["median_step_us"]["tuned"]["median"] <= out["target"]
                     for v in out["scenarios"].values())
    out["ratio_target"] = TARGETS["tuned_over_paper_step"]
    out["met_ratio"] = all(v["tuned_over_paper"]["median"] <= out["ratio_target"]
                           for v in out["scenarios"].values())
    return out


def profile_controller_step(steps: int = 2000, scenario: str = SCENARIO, top: int = 12) -> dict:
    """Where the project's step spends its time (cProfile over a replay)."""
    import cProfile
    import pstats
    sc = _scenario(scenario)
    X, Y = replay_inputs(scenario, steps)
    c = _controller(sc)
    step = c.step
    gc.collect()
    prof = cProfile.Profile()
    prof.enable()
    for i in range(len(X)):
        step(X[i], Y[i])
    prof.disable()
    st = pstats.Stats(prof)
    total = st.total_tt
    rows = []
    for (file, line, fn), (cc, nc, tt, ct, _) in st.stats.items():
        rows.append({"function": f"{file.split('/site-packages/')[-1].split('/work/main/')[-1]}"
                                 f":{line}({fn})",
                     "calls": nc, "tottime_s": tt, "cumtime_s": ct})
    rows.sort(key=lambda r: -r["tottime_s"])
    return {"steps": len(X), "total_s": total, "top_tottime": rows[:top],
            "note": "cProfile slows Python calls down; read the shares, not the totals"}


def blas_thread_effect(calls: int = 100, threads: int | None = None) -> dict:
    """One ``solve_continuous_are`` (the naive step's main cost) with BLAS at its
    default thread count and at one thread, at hover: why the bench runs at one.

    The rest of the bench runs single-threaded; this restores ``threads``
    (``os.cpu_count()`` if None) for its first half only.
    """
    import os

    import scipy.linalg

    from quad_fmu.dynamics import hover_input, hover_state
    from quad_fmu.linear_models import bl1

    from .timing import blas_threads_limited
    sc = _scenario()
    A, B, _ = bl1(hover_state(), hover_input(sc.controller_params), sc.controller_params)
    Q, R = np.diag(sc.q), np.diag(sc.r)
    threads = (os.cpu_count() or 1) if threads is None else threads
    out = {"calls": calls}
    for label, n in (("default_threads", threads), ("one_thread", 1)):
        with blas_threads_limited(n):
            samples = []
            for _ in range(calls):
                wall, _ = timed(scipy.linalg.solve_continuous_are, A, B, Q, R)
                samples.append(1e6 * wall)
        out[label] = {"threads": n, "us": spread(samples)}
    return out


# ---------------------------------------------------------------- 4. closed loop vs naive

def closed_loop_vs_naive(repeats: int = 3, timed_stop: float | None = None,
                         scenario: str = SCENARIO) -> dict:
    """The in-process closed loop against the naive one, and their accuracy.

    Timing: ``repeats`` interleaved pairs (project ``Scenario.simulate``, the
    naive step plus ``solve_ivp`` RK45 at its default tolerances per period),
    over the first ``timed_stop`` seconds (the whole run if None); ratio per
    step. Accuracy, over the whole run: each plant trajectory against the
    project's controller with DOP853 at rtol 1e-10, atol 1e-12 per period.
    """
    sc = _scenario(scenario)
    short = sc if timed_stop is None else sc.with_overrides(stop=timed_stop)
    naive_ctrl = NaiveRHC(sc.controller_params, np.diag(sc.q), np.diag(sc.r))
    proj_t, naive_t = [], []
    r_proj = r_naive = None
    for rep in range(repeats):
        pair = [("project", lambda: short.simulate(controller=_controller(short))),
                ("naive", lambda: (naive_ctrl.reset(), ivp_closed_loop(short, naive_ctrl))[1])]
        if rep % 2:
            pair.reverse()
        for name, fn in pair:
            gc.collect()
            wall, res = timed(fn)
            steps = len(res) - 1
            if name == "project":
                proj_t.append(wall / steps)
                r_proj = res
            else:
                naive_t.append(wall / steps)
                r_naive = res
    ref_wall, reference = timed(ivp_closed_loop, sc, _controller(sc), method="DOP853",
                                rtol=1e-10, atol=1e-12)
    full = sc.simulate(controller=_controller(sc))
    p, nv = np.array(proj_t), np.array(naive_t)
    out = {
        "scenario": scenario, "repeats": repeats,
        "timed_steps": len(r_proj) - 1,
        "timed_horizon_s": short.stop,
        "naive_integrator": "solve_ivp RK45, rtol 1e-3, atol 1e-6 (the defaults), per period",
        "reference_integrator": "solve_ivp DOP853, rtol 1e-10, atol 1e-12, per period",
        "per_step_us": {"project": spread(1e6 * p), "naive": spread(1e6 * nv)},
        "speedup": spread(nv / p),
        "reference_wall_s": ref_wall,
        "project_vs_reference": differences(full, reference),
        "naive_vs_reference": differences(r_naive, reference),
        "naive_accuracy_horizon_s": short.stop,
        "target_speedup": TARGETS["closed_loop_speedup"],
        "target_error": TARGETS["closed_loop_max_error"],
    }
    err = out["project_vs_reference"]
    out["met_speedup"] = out["speedup"]["median"] >= out["target_speedup"]
    out["met_accuracy"] = err["state"] <= out["target_error"] and err["same_length"]
    out["met"] = out["met_speedup"] and out["met_accuracy"]
    return out


# ---------------------------------------------------------------- 2., 3. through the FMUs

def fmu_speed(plant_fmu, controller_fmu, repeats: int = 5, scenario: str = SCENARIO) -> dict:
    """Real-time factor of the FMU closed loop, and its ratio to the in-process run.

    The FMUs are loaded once (``CoSimulation``; the load time is reported
    apart); each repeat is one FMU run and one in-process run, interleaved.
    """
    from quad_fmu.fmi.master import CoSimulation

    sc = _scenario(scenario)
    fmu_wall, rtf, inproc_wall, ratios = [], [], [], []
    agreement = None
    start = time.perf_counter()
    with CoSimulation(plant_fmu, controller_fmu) as cs:
        load_time = getattr(cs, "load_time", time.perf_counter() - start)
        for rep in range(repeats):
            gc.collect()
            if rep % 2 == 0:
                run = cs.run(sc)
                w_in, r_in = timed(sc.simulate, controller=_controller(sc))
            else:
                w_in, r_in = timed(sc.simulate, controller=_controller(sc))
                run = cs.run(sc)
            fmu_wall.append(run.wall_time)
            rtf.append(run.steps * sc.delta / run.wall_time)
            inproc_wall.append(w_in)
            ratios.append(run.wall_time / w_in)
            agreement = differences(run.result, r_in)
            steps = run.steps
    out = {
        "scenario": scenario, "repeats": repeats, "steps": steps,
        "simulated_s": steps * sc.delta,
        "load_time_s": load_time,
        "fmu_wall_s": spread(fmu_wall),
        "real_time_factor": spread(rtf),
        "in_process_wall_s": spread(inproc_wall),
        "in_process_real_time_factor": spread([steps * sc.delta / w for w in inproc_wall]),
        "fmu_over_in_process": spread(ratios),
        "fmu_vs_in_process": agreement,
        "target_real_time_factor": TARGETS["fmu_real_time_factor"],
        "target_overhead_ratio": TARGETS["fmu_overhead_ratio"],
    }
    out["met_real_time_factor"] = out["real_time_factor"]["median"] >= \
        out["target_real_time_factor"]
    out["met_overhead"] = out["fmu_over_in_process"]["median"] <= out["target_overhead_ratio"]
    return out


# ---------------------------------------------------------------- 6. native FMUs

def controller_fmu_step(controller_fmu, scenario: str = SCENARIO, steps: int | None = None,
                        repeats: int = 5, variant: str | None = None,
                        loop: np.ndarray | None = None) -> dict:
    """Time of the controller FMU's step alone: the recorded measurements and references
    of a run replayed into ``fmi2SetReal`` + ``fmi2DoStep`` (both timed: the cost a
    master pays a step), median over each replay, per step [us].

    ``variant``: the controller's (:data:`quad_fmu.scenarios.VARIANTS`). ``loop``: the
    result of a closed-loop run through FMUs to replay instead of the in-process run;
    ``controls`` is then the largest difference of the replayed commands from that
    run's (row k's command is the one computed at t_(k-1), under jacobi)."""
    from quad_fmu.fmi.instance import FmuInstance
    from quad_fmu.fmi.master import scenario_controller_parameters

    sc = _scenario(scenario)
    sc = sc if variant is None else with_variant(sc, variant)
    X, Y = replay_inputs(scenario, steps, loop)
    # row k + 1 of the loop holds the command computed at t_k
    U = None if loop is None else \
        np.column_stack([loop[n] for n in INPUT_NAMES])[1:len(X) + 1]
    per_step, worst = [], 0.0
    with FmuInstance(controller_fmu, instance_name="timed") as fmu:
        write = fmu.writer(STATE_NAMES + REFERENCE_NAMES)
        read = fmu.reader(INPUT_NAMES)
        do_step, component = fmu.raw("fmi2DoStep"), fmu.component
        h = ctypes.c_double(sc.delta)
        inputs = [list(x) + list(y) for x, y in zip(X, Y)]
        for _ in range(repeats):
            fmu.initialize(0.0, scenario_controller_parameters(sc))
            times = np.empty(len(inputs))
            commands = np.empty((len(inputs), len(INPUT_NAMES)))
            for k, values in enumerate(inputs):
                start = time.perf_counter()
                write(values)
                do_step(component, ctypes.c_double(k * sc.delta), h, 1)
                times[k] = time.perf_counter() - start
                commands[k] = read()
            per_step.append(float(np.median(times)) * 1e6)
            if U is not None:
                worst = max(worst, float(np.abs(commands[:len(U)] - U).max()))
    out = {"scenario": scenario, "variant": variant, "steps": len(inputs),
           "us": spread(per_step)}
    if loop is not None:
        out["controls"] = worst
    return out


def plant_fmu_step(plant_fmu, scenario: str = SCENARIO, steps: int | None = None,
                   repeats: int = 3) -> dict:
    """Time of the plant FMU's step alone: the commands of the in-process run replayed
    into ``fmi2SetReal`` + ``fmi2DoStep`` (both timed), median over each replay, per
    step [us]. Row k's command is what the plant gets over [t_k, t_k+1), so the replay
    flies the recorded run; ``states`` is its largest difference from it."""
    from quad_fmu.fmi.instance import FmuInstance
    from quad_fmu.fmi.master import scenario_plant_parameters

    sc = _scenario(scenario)
    result = sc.simulate()
    U = np.column_stack([result[n] for n in INPUT_NAMES])[:-1]
    X = np.column_stack([result[n] for n in STATE_NAMES])
    if steps is not None:
        U, X = U[:steps], X[:steps + 1]
    commands = [list(u) for u in U]
    per_step, worst = [], 0.0
    with FmuInstance(plant_fmu, instance_name="timed") as fmu:
        write = fmu.writer(INPUT_NAMES)
        read = fmu.reader(STATE_NAMES)
        do_step, component = fmu.raw("fmi2DoStep"), fmu.component
        h = ctypes.c_double(sc.delta)
        for _ in range(repeats):
            fmu.initialize(0.0, scenario_plant_parameters(sc))
            times = np.empty(len(commands))
            states = np.empty((len(commands), X.shape[1]))
            for k, values in enumerate(commands):
                start = time.perf_counter()
                write(values)
                do_step(component, ctypes.c_double(k * sc.delta), h, 1)
                times[k] = time.perf_counter() - start
                states[k] = read()
            per_step.append(float(np.median(times)) * 1e6)
            worst = max(worst, float(np.abs(states - X[1:]).max()))
    return {"scenario": scenario, "steps": len(commands), "us": spread(per_step),
            "states": worst}


def fmu_kinds_speed(native: tuple, python: tuple, repeats: int = 5,
                    scenario: str = SCENARIO) -> dict:
    """The closed loop through the native FMUs, through the pythonfmu FMUs (the same
    FMPy master) and in process, interleaved in one run; real-time factors, the
    native path's FMI overhead (native run / in-process run is not it: the native
    controller is faster than the library's, so the overhead is the master's time
    outside the two doSteps), and the controller doStep of each kind."""
    from quad_fmu.fmi.master import CoSimulation

    sc = _scenario(scenario)
    rtf = {"native": [], "python": [], "in-process": []}
    agreement = {}
    with CoSimulation(*native) as cs_native, CoSimulation(*python) as cs_python:
        for rep in range(repeats):
            gc.collect()
            order = [("native", cs_native), ("python", cs_python), ("in-process", None)]
            for kind, cs in (order if rep % 2 == 0 else order[::-1]):
                if cs is None:
                    wall, result = timed(sc.simulate, controller=_controller(sc))
                    steps = len(result) - 1
                else:
                    run = cs.run(sc)
                    wall, result, steps = run.wall_time, run.result, run.steps
                    agreement[kind] = result
                rtf[kind].append(steps * sc.delta / wall)
    reference = sc.simulate()
    out = {"scenario": scenario, "repeats": repeats,
           "real_time_factor": {k: spread(v) for k, v in rtf.items()},
           "native_over_python": spread([a / b for a, b in zip(rtf["native"], rtf["python"])]),
           "vs_in_process": {k: differences(r, reference) for k, r in agreement.items()}}
    step_native = controller_fmu_step(native[1], scenario, repeats=3)
    step_python = controller_fmu_step(python[1], scenario, repeats=3)
    out["controller_step_us"] = {"native": step_native["us"], "python": step_python["us"]}
    # Every addition on: replayed from the native FMUs' own closed loop of the tuned
    # variant, which the replay flies again (a replay of the in-process run would part
    # from it through the additions' recursions, which amplify rounding).
    with CoSimulation(*native) as cs_native:
        loop = cs_native.run(with_variant(sc, "tuned")).result
    step_tuned = controller_fmu_step(native[1], scenario, repeats=3, variant="tuned",
                                     loop=loop)
    out["controller_step_us"]["native_tuned"] = step_tuned["us"]
    out["native_tuned_replay_controls"] = step_tuned["controls"]
    out["native_tuned_over_paper"] = step_tuned["us"]["median"] / step_native["us"]["median"]
    # The native path's FMI overhead: a period's wall time minus the two units'
    # setReal + doStep, each measured apart on a replay of the same run; what is left
    # is the master's Python and its other FMI calls (reads, the Integer status).
    plant_native = plant_fmu_step(native[0], scenario, repeats=3)
    period_us = 1e6 * sc.delta / out["real_time_factor"]["native"]["median"]
    out["native_period_us"] = period_us
    ctrl_us, plant_us = step_native["us"]["median"], plant_native["us"]["median"]
    out["native_period_split_us"] = {
        "period": period_us, "controller": ctrl_us, "plant": plant_us,
        "master": period_us - ctrl_us - plant_us,
        "plant_replay_state_difference": plant_native["states"]}
    out["targets"] = {k: TARGETS[k] for k in ("native_step_us", "native_real_time_factor",
                                              "python_real_time_factor",
                                              "tuned_over_paper_step")}
    out["met"] = {
        "native_step_us": step_native["us"]["median"] <= TARGETS["native_step_us"],
        "native_tuned_step_us": step_tuned["us"]["median"] <= TARGETS["native_step_us"],
        "native_tuned_over_paper":
            out["native_tuned_over_paper"] <= TARGETS["tuned_over_paper_step"],
        "native_real_time_factor":
            out["real_time_factor"]["native"]["median"] >= TARGETS["native_real_time_factor"],
        "python_real_time_factor":
            out["real_time_factor"]["python"]["median"] >= TARGETS["python_real_time_factor"],
    }
    return out


def master_floor(native: tuple, repeats: int = 3, out_dir=None) -> dict:
    """The master's own cost: the native FMUs' Fig. 3 loop (the paper's parameters,
    Jacobi, 2000 periods) flown by the plain C host (:mod:`bench.host`, the same seven
    FMI calls a period) and by the FMPy master, interleaved in one run: the lean path
    with a row every 100 periods, the generic loop over the FMUs as units (the lean
    path's reference) likewise, the lean path with a row every period, and with a CSV
    row every period. Microseconds a period, and each master's ratio to the host of
    the same repeat (medians)."""
    import tempfile
    from pathlib import Path

    from quad_fmu.fmi.master import CoSimulation

    from .host import HOST_DELTA, HOST_STEPS, compile_host, host_arguments, host_period_us

    plant, ctrl = native
    sc = dataclasses.replace(_scenario("vcca2015-fig3"), stop=HOST_STEPS * HOST_DELTA)
    with tempfile.TemporaryDirectory(prefix="quadfmu_host_", dir=out_dir) as tmp:
        tmp = Path(tmp).resolve()
        command = [str(compile_host(tmp)),
                   *host_arguments({"plant": plant, "controller": ctrl}, tmp)]
        runs = {"lean": {"record_every": 100}, "generic": {"record_every": 100, "lean": False},
                "lean, a row every period": {"record_every": 1},
                "lean, a CSV row every period": {"record_every": 1,
                                                 "csv_path": tmp / "rows.csv"}}
        us = {name: [] for name in ("C host", *runs)}
        with CoSimulation(plant, ctrl) as cs:
            for rep in range(repeats):
                gc.collect()
                order = ["C host", *runs]
                for name in (order if rep % 2 == 0 else order[::-1]):
                    if name == "C host":
                        us[name].append(host_period_us(command))
                    else:
                        run = cs.run(sc, **runs[name])
                        us[name].append(run.wall_time / run.steps * 1e6)
    host = us["C host"]
    ratios = {name: spread([a / b for a, b in zip(us[name], host)]) for name in runs}
    out = {"scenario": sc.name, "steps": HOST_STEPS, "repeats": repeats,
           "us": {name: spread(v) for name, v in us.items()}, "over_host": ratios,
           "targets": {k: TARGETS[k] for k in ("master_over_host", "master_csv_over_host")}}
    out["met"] = {
        "master_over_host": ratios["lean"]["median"] <= TARGETS["master_over_host"],
        "master_csv_over_host":
            ratios["lean, a CSV row every period"]["median"] <= TARGETS["master_csv_over_host"]}
    return out


if __name__ == "__main__":
    import json
    print(json.dumps({"accuracy": fast_path_accuracy(),
                      "step": controller_step_speed(steps=500, repeats=3)}, indent=1))
