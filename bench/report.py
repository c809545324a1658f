"""bench.json -> bench.md: the bench's figures as Markdown tables."""
from __future__ import annotations

import math
import re

from .tracking import position_rmse


def _num(v, digits: int = 3) -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if not math.isfinite(v):
        return str(v)
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        return f"{v:.{digits - 1}e}"
    return f"{v:.{digits}g}"


def _num_vs(v, target, digits: int = 3) -> str:
    """:func:`_num` of a value compared with ``target``, with the digits it takes not to
    print as the target when it differs from it (249.8 against 250 is not "250")."""
    shown = _num(v, digits)
    if not isinstance(v, float) or not isinstance(target, (int, float)) or v == target:
        return shown
    while digits < 8 and shown == _num(float(target), digits):
        digits += 1
        shown = _num(v, digits)
    return shown


def _target_value(text: str):
    """The number of a target written as '<= 0.12', '>= 250x', '< 0.317 (PID)'; else None."""
    m = re.match(r"\s*[<>]=?\s*([-+0-9.eE]+)", text or "")
    try:
        return float(m.group(1)) if m else None
    except ValueError:
        return None


def _spread(s: dict, unit: str = "", digits: int = 3, target=None) -> tuple[str, str]:
    """('median', 'min – max (n = N)') of a :func:`bench.timing.spread` dict; the median
    with the digits it takes to differ from ``target`` (:func:`_num_vs`)."""
    if not s or not s.get("n"):
        return "—", "—"
    return (f"{_num_vs(s['median'], target, digits)}{unit}",
            f"{_num(s['min'], digits)} – {_num(s['max'], digits)} (IQR {_num(s['q1'], digits)}"
            f" – {_num(s['q3'], digits)}, n = {s['n']})")


def _met(flag) -> str:
    return "—" if flag is None else ("**met**" if flag else "**NOT met**")


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out


def _controller_step_rows(speed: dict) -> list[list[str]]:
    """Rows of part 1: the controller step against the naive one, the tuned step against
    the paper's, and the fast Riccati path against Schur every step."""
    rows = []
    step = speed.get("controller_step")
    if step:
        med, spr = _spread(step["speedup_vs_naive"], "x", target=step["target"])
        rows.append(["1", "controller step BL1: naive / project (per step)", med, spr,
                     f">= {step['target']:g}x", _met(step["met"])])
    tuned = speed.get("tuned_step")
    if tuned:
        for name, v in tuned["scenarios"].items():
            med, spr = _spread(v["median_step_us"]["tuned"], " us", target=tuned["target"])
            paper = v["median_step_us"]["paper"]["median"]
            rows.append(["1", f"controller step, every addition on (tuned), `{name}` "
                         f"(the paper's: {paper:.0f} us, same run)", med, spr,
                         f"<= {tuned['target']:g} us",
                         _met(v["median_step_us"]["tuned"]["median"] <= tuned["target"])])
            if "ratio_target" in tuned:
                med, spr = _spread(v["tuned_over_paper"], "x", target=tuned["ratio_target"])
                rows.append(["1", f"controller step, tuned / the paper's, `{name}` (same run, "
                             "interleaved)", med, spr, f"<= {tuned['ratio_target']:g}x",
                             _met(v["tuned_over_paper"]["median"] <= tuned["ratio_target"])])
    acc = speed.get("fast_path_accuracy")
    if acc:
        rows.append(["1", "closed loop fast path vs Schur every step: largest position / angle difference",
                     f"{_num(acc['position_m'])} m / {_num(acc['angle_rad'])} rad", "one run",
                     f"<= {acc['target']:g}", _met(acc["met"])])
        rows.append(["1", "worst Riccati relative residual (fast path / Schur)",
                     f"{_num(acc['worst_riccati_residual_fast'])} / "
                     f"{_num(acc['worst_riccati_residual_schur'])}", "one run", "report", "—"])
    return rows


def _fmu_rows(speed: dict) -> list[list[str]]:
    """Rows of parts 2 and 3: the closed loop through the FMUs, or why it was not done."""
    rows = []
    fmu = speed.get("fmu")
    if fmu and "error" not in fmu and "not_done" not in fmu:
        med, spr = _spread(fmu["real_time_factor"], "x",
                           target=fmu["target_real_time_factor"])
        rows.append(["2", "FMU closed loop: real-time factor", med, spr,
                     f">= {fmu['target_real_time_factor']:g}x", _met(fmu["met_real_time_factor"])])
        rows.append(["2", "FMU loading (extract, instantiate both), excluded above",
                     f"{_num(fmu['load_time_s'])} s", "once", "report", "—"])
        med, spr = _spread(fmu["fmu_over_in_process"], "x",
                           target=fmu["target_overhead_ratio"])
        rows.append(["3", "FMU run / in-process run (wall time)", med, spr,
                     f"<= {fmu['target_overhead_ratio']:g}x", _met(fmu["met_overhead"])])
    elif fmu:
        rows.append(["2, 3", "through the FMUs", "not done", fmu.get("not_done") or
                     fmu.get("error", ""), "", "—"])
    return rows


def _native_rows(speed: dict) -> list[list[str]]:
    """Rows of part 6: the native FMUs beside the pythonfmu ones and the library in
    process, or why it was not done."""
    rows = []
    nat = speed.get("native")
    if nat and "error" not in nat:
        rt, step = nat["real_time_factor"], nat["controller_step_us"]
        med, spr = _spread(step["native"], " us", target=nat["targets"]["native_step_us"])
        rows.append(["6", "controller step of the native FMU (setReal + doStep)", med, spr,
                     f"<= {nat['targets']['native_step_us']:g} us",
                     _met(nat["met"]["native_step_us"])])
        if "native_tuned" in step:
            med, spr = _spread(step["native_tuned"], " us",
                               target=nat["targets"]["native_step_us"])
            rows.append(["6", "controller step of the native FMU, every addition on (tuned), "
                         "replaying the native FMUs' own tuned run (largest control "
                         f"difference {_num(nat['native_tuned_replay_controls'])})", med, spr,
                         f"<= {nat['targets']['native_step_us']:g} us",
                         _met(nat["met"]["native_tuned_step_us"])])
        if "native_tuned_over_paper" in nat:
            target = nat["targets"].get("tuned_over_paper_step", 1.5)
            rows.append(["6", "controller step of the native FMU, tuned / the paper's (same "
                         "run, medians)", f"{nat['native_tuned_over_paper']:.2f}x", "one ratio",
                         f"<= {target:g}x", _met(nat["met"]["native_tuned_over_paper"])])
        med, spr = _spread(step["python"], " us")
        rows.append(["6", "controller step of the pythonfmu FMU (setReal + doStep)", med, spr,
                     "report", "—"])
        med, spr = _spread(rt["native"], "x",
                           target=nat["targets"]["native_real_time_factor"])
        rows.append(["6", "closed loop through the native FMUs (FMPy master): real-time "
                     "factor", med, spr, f">= {nat['targets']['native_real_time_factor']:g}x",
                     _met(nat["met"]["native_real_time_factor"])])
        split = nat.get("native_period_split_us")
        if split:
            rows.append(["6", "native path, a period: controller + plant (setReal + doStep "
                         "each, measured apart on a replay) + the master (its Python and "
                         "other FMI calls: the native path's FMI overhead)",
                         f"{split['period']:.1f} us",
                         f"{split['controller']:.1f} + {split['plant']:.1f} + "
                         f"{split['master']:.1f} us (master "
                         f"{100 * split['master'] / split['period']:.0f} %)", "report", "—"])
        med, spr = _spread(rt["python"], "x",
                           target=nat["targets"]["python_real_time_factor"])
        rows.append(["6", "closed loop through the pythonfmu FMUs, same master and run",
                     med, spr, f">= {nat['targets']['python_real_time_factor']:g}x",
                     _met(nat["met"]["python_real_time_factor"])])
        med, spr = _spread(rt["in-process"], "x")
        rows.append(["6", "closed loop in process (the library), same run", med, spr,
                     "report", "—"])
        d = nat["vs_in_process"]
        rows.append(["6", "native / pythonfmu runs vs in process: largest state difference",
                     f"{_num(d['native']['state'])} / {_num(d['python']['state'])}", "one run",
                     "report", "—"])
    elif nat:
        rows.append(["6", "native FMUs", "not done", nat.get("error", ""), "", "—"])
    return rows + _master_rows(speed)


def _master_rows(speed: dict) -> list[list[str]]:
    """Rows of part 7: the master's own cost, its native loop beside the C host."""
    m = speed.get("master")
    if not m:
        return []
    if "error" in m:
        return [["7", "the master beside the C host", "not done", m["error"], "", "—"]]
    us, ratio, targets = m["us"], m["over_host"], m["targets"]
    rows = []
    med, spr = _spread(us["C host"], " us")
    rows.append(["7", f"the native FMUs' {m['scenario']} loop ({m['steps']} periods) in the "
                 "plain C host (bench/host.c, the same FMI calls a period): a period",
                 med, spr, "report", "—"])
    for name, label, target in (
            ("lean", "through the master (a row every 100 periods) / the C host, same repeat",
             "master_over_host"),
            ("generic", "the generic loop over the FMUs as units (the lean path's "
                        "reference, a row every 100 periods) / the C host", None),
            ("lean, a row every period", "through the master, a row every period / the "
                                         "C host", None),
            ("lean, a CSV row every period", "through the master, a row every period and "
                                             "the CSV / the C host", "master_csv_over_host")):
        med, spr = _spread(ratio[name], "x", target=targets.get(target))
        rows.append(["7", label + f" ({_spread(us[name], ' us')[0]} a period)", med, spr,
                     "report" if target is None else f"<= {targets[target]:g}x",
                     "—" if target is None else _met(m["met"][target])])
    return rows


def _closed_loop_rows(speed: dict) -> list[list[str]]:
    """Rows of part 4: the closed loop against the naive one and against a DOP853 reference."""
    rows = []
    cl = speed.get("closed_loop")
    if cl:
        med, spr = _spread(cl["speedup"], "x", target=cl["target_speedup"])
        rows.append(["4", "closed loop: naive (naive step + solve_ivp) / project, per step",
                     med, spr, f">= {cl['target_speedup']:g}x", _met(cl["met_speedup"])])
        e = cl["project_vs_reference"]
        rows.append(["4", "project plant trajectory vs DOP853 rtol 1e-10: largest difference (any state)",
                     _num(e["state"]), f"position {_num(e['position_m'])} m, angle "
                     f"{_num(e['angle_rad'])} rad", f"<= {cl['target_error']:g}",
                     _met(cl["met_accuracy"])])
    return rows


def _memory_rows(speed: dict) -> list[list[str]]:
    """Rows of part 5 on memory over repeated FMU runs, or why it was not done."""
    rows = []
    mem = speed.get("memory")
    if mem and "error" not in mem and "not_done" not in mem:
        rows.append(["5", "peak resident memory, first FMU closed-loop run (fresh process)",
                     f"{mem['peak_rss_first_run_kb'] / 1024:.1f} MiB",
                     f"{mem['peak_rss_first_run_above_imports_kb'] / 1024:.1f} MiB above the "
                     "imports", "report", "—"])
        f = mem["fmu"]
        rows.append(["5", f"RSS growth over {mem['runs']} FMU runs (load, run, free), "
                     f"after {mem['warmup_runs']} warm-up",
                     f"{f['growth_kb']:.0f} kB", f"slope {f['slope_kb_per_run']:.2f} kB/run "
                     f"(x 100 = {mem['growth_per_100_runs_kb']:.0f} kB); in process "
                     f"{mem['in_process']['growth_kb']:.0f} kB",
                     f"slope x 100 <= {mem['noise_kb']:.0f} kB (noise)", _met(mem["met"])])
        once = mem.get("fmu_loaded_once")
        if once:
            rows.append(["5", f"RSS growth over {once['runs']} runs of FMUs loaded once "
                         "(reset between runs)", f"{once['growth_kb']:.0f} kB",
                         f"slope {once['slope_kb_per_run']:.2f} kB/run; sys.path grew by "
                         f"{mem.get('sys_path_growth')} entries over the {mem['runs']} loads",
                         "report", "—"])
        if "slave_classes_alive" in mem:
            rows.append(["5", f"what the {mem['runs']} loads leave behind",
                         f"{_num(mem['fmu']['python_blocks_per_run'])} Python blocks/load",
                         f"{mem['slave_classes_alive']} slave classes alive (2 with nothing "
                         "left over): pythonfmu's runtime executes the slave module (an "
                         "import of the class) again at every instantiation and keeps the "
                         "lists and strings it inspects", "report", "—"])
    elif mem:
        rows.append(["5", "memory", "not done", mem.get("not_done") or mem.get("error", ""),
                     "", "—"])
    return rows


def _long_run_rows(speed: dict) -> list[list[str]]:
    """Rows of part 5 on the long flight through the FMUs, or why it was not done."""
    rows = []
    lr = speed.get("long_run")
    if lr and "error" not in lr and "not_done" not in lr:
        trace = ", ".join(f"{100 * s['fraction']:.0f} % {s['rss_kb'] / 1024:.1f}"
                          for s in lr["samples"])
        rows.append(["5", f"{lr['stop_s']:g} s flight through the FMUs (`{lr['scenario']}`, "
                     f"{lr['steps']} steps, record every {lr['record_every']}, CSV as it "
                     "goes): peak resident memory", f"{lr['peak_rss_kb'] / 1024:.1f} MiB",
                     f"RSS [MiB] at {trace}; {lr['rows']} rows, real-time factor "
                     f"{_num(lr['real_time_factor'])}x",
                     f"growth 10 % -> end <= record + noise "
                     f"({lr['allowed_growth_kb']:.0f} kB)",
                     f"{_met(lr['met'])} ({lr['growth_10_to_100_kb']:.0f} kB)"])
        for name, d in lr.get("disturbances", {}).items():
            rows.append(["5", f"memory kept by {name} per simulated hour (alone)",
                         f"{d['rss_growth_kb_per_hour'] / 1024:.1f} MiB",
                         f"{d['periods']} periods", "report", "—"])
    elif lr:
        rows.append(["5", "long flight", "not done", lr.get("not_done") or lr.get("error", ""),
                     "", "—"])
    return rows


def speed_summary(speed: dict) -> list[str]:
    """The speed table: each figure with its median, spread, target and verdict."""
    rows = []
    for part_rows in (_controller_step_rows, _fmu_rows, _native_rows, _closed_loop_rows,
                      _memory_rows, _long_run_rows):
        rows += part_rows(speed)
    return _table(["#", "measurement", "median", "spread", "target", "verdict"], rows)


def speed_details(speed: dict) -> list[str]:
    out = []
    step = speed.get("controller_step")
    if step:
        out += ["", f"Controller step, replaying {step['steps']} states of `{step['scenario']}`, "
                f"{step['repeats']} repeats (time per step):", ""]
        rows = []
        for name, s in step["per_step_us"].items():
            med, spr = _spread(s, " µs")
            rows.append([name, med, spr])
        out += _table(["controller", "median", "spread"], rows)
        out += ["", f"Project step against Schur every step (same analytic Jacobian): "
                f"{_spread(step['speedup_vs_schur_every_step'], 'x')[0]}; "
                f"naive against Schur every step: "
                f"{_spread(step['naive_vs_schur_every_step'], 'x')[0]}. "
                f"Largest difference of the naive controls from the project's along the "
                f"replay: {_num(step['naive_max_control_difference'])} "
                f"(controls up to {_num(step['control_scale'])})."]
    tuned = speed.get("tuned_step")
    if tuned:
        out += ["", f"Controller step with every addition on (the variant `tuned`) beside the "
                f"paper's, replaying the tuned run's states, {tuned['repeats']} repeats "
                "interleaved (per replay the median and the mean step):", ""]
        rows = []
        for name, v in tuned["scenarios"].items():
            for who in ("paper", "tuned"):
                med, spr = _spread(v["median_step_us"][who], " µs")
                rows.append([f"`{name}`", who, med, spr,
                             _spread(v["mean_step_us"][who], " µs")[0]])
        out += _table(["scenario", "controller", "median step", "spread", "mean step"], rows)
    bt = speed.get("blas_threads")
    if bt:
        out += ["", f"Why everything is timed with BLAS at one thread: one "
                f"`scipy.linalg.solve_continuous_are` (12 states) takes "
                f"{_spread(bt['default_threads']['us'], ' µs')[0]} with "
                f"{bt['default_threads']['threads']} BLAS threads and "
                f"{_spread(bt['one_thread']['us'], ' µs')[0]} with one, on this machine now "
                f"(median of {bt['calls']} calls); threads only add synchronization at this "
                "size, and more so on a busy machine."]
    acc = speed.get("fast_path_accuracy")
    if acc:
        out += ["", f"Fast path over the closed loop: {acc['newton_steps']} Newton steps in "
                f"{acc['steps']} control steps, {acc['schur_fallbacks']} Schur fallbacks, "
                f"{acc['held']} held steps."]
    cl = speed.get("closed_loop")
    if cl:
        out += ["", f"Closed loop against the naive one, timed over the first "
                f"{cl['timed_horizon_s']:g} s ({cl['timed_steps']} steps), {cl['repeats']} "
                f"repeats; naive integrator: {cl['naive_integrator']}; reference: "
                f"{cl['reference_integrator']} (its run took {cl['reference_wall_s']:.2f} s).", ""]
        rows = [[n, *_spread(s, " µs")] for n, s in cl["per_step_us"].items()]
        out += _table(["closed loop", "median per step", "spread"], rows)
        e = cl["naive_vs_reference"]
        out += ["", f"Naive closed loop against the reference over its "
                f"{cl['naive_accuracy_horizon_s']:g} s: largest difference {_num(e['state'])}."]
    fmu = speed.get("fmu")
    if fmu and "error" not in fmu and "not_done" not in fmu:
        out += ["", f"Through the FMUs: {fmu['repeats']} runs of {fmu['steps']} steps "
                f"({fmu['simulated_s']:g} s simulated); FMU wall "
                f"{_spread(fmu['fmu_wall_s'], ' s')[0]}, in process "
                f"{_spread(fmu['in_process_wall_s'], ' s')[0]} (real-time factor "
                f"{_spread(fmu['in_process_real_time_factor'], 'x')[0]}); FMU result against "
                f"in process: largest difference {_num(fmu['fmu_vs_in_process']['state'])}."]
    prof = speed.get("profile")
    if prof:
        out += ["", f"Where the project's step spends its time (cProfile, {prof['steps']} "
                f"steps, {prof['total_s']:.2f} s under the profiler; {prof['note']}):", ""]
        rows = [[f"`{r['function']}`", str(r["calls"]), f"{r['tottime_s']:.3f}",
                 f"{100 * r['tottime_s'] / prof['total_s']:.0f} %", f"{r['cumtime_s']:.3f}"]
                for r in prof["top_tottime"]]
        out += _table(["function", "calls", "own time [s]", "share", "cumulative [s]"], rows)
    return out


def quality_table(quality: dict) -> list[str]:
    lines = ["", "### The tuned controller against its targets", "",
             "`RHC tuned`: every addition on, one weight set "
             "(`with_variant(scenario, \"tuned\")`), in process.", "",
             "| target | measured | wanted | verdict | note |", "|---|---|---|---|---|"]
    for r in quality["rows"]:
        v = r["value"]
        shown = f"{v:d}" if isinstance(v, int) else _num_vs(v, _target_value(r["target"]))
        lines.append(f"| {r['name']} | {shown} | {r['target']} | {_met(r['met'])} | "
                     f"{r.get('note', '')} |")
    return lines


def tracking_tables(tracking: dict) -> list[str]:
    ctrls = tracking["controllers"]
    out = ["Position RMS error sqrt(RMSE_x² + RMSE_y² + RMSE_z²) [m] per scenario; the best "
           "of each row in bold, `div.` = diverged (see the per-scenario tables).", ""]
    rows = []
    for name, sc in tracking["scenarios"].items():
        vals = {c: position_rmse(sc["cells"][c]) for c in ctrls}
        ok = [vals[c] for c in ctrls if not sc["cells"][c]["diverged"]]
        best = min(ok) if ok else None
        row = [f"`{name}`"]
        for c in ctrls:
            text = _num(vals[c])
            if sc["cells"][c]["diverged"]:
                text += " div."
            elif best is not None and vals[c] == best:
                text = f"**{text}**"
            row.append(text)
        rows.append(row)
    out += _table(["scenario"] + ctrls, rows)
    for name, sc in tracking["scenarios"].items():
        out += ["", f"#### `{name}`: {sc['description']} ({sc['stop']:g} s, delta = "
                f"{sc['delta']:g} s)", ""]
        rows = []
        for c in ctrls:
            cell = sc["cells"][c]
            r = cell["rmse"]
            settle = ", ".join(f"{k} {'never' if v is None else f'{v:.2f}'}"
                               for k, v in cell["settling_time"].items()) or "—"
            rows.append([c, _num(r["x"]), _num(r["y"]), _num(r["z"]), _num(r["psi"]),
                         _num(cell["max_position_error"]), settle, str(cell["held"]),
                         str(cell["saturated"]),
                         f"**yes** (at {cell['end_time']:g} s)" if cell["diverged"] and
                         cell["end_time"] < sc["stop"] - 1e-9 else
                         ("**yes**" if cell["diverged"] else "no")])
        out += _table(["controller", "RMSE x [m]", "RMSE y [m]", "RMSE z [m]", "RMSE psi [rad]",
                       "max pos. err. [m]", "settling [s] (2 %)", "held", "saturated",
                       "diverged"], rows)
    return out


def _faults_cell(row: dict) -> str:
    if row["exception"]:
        return f"**exception** {row['exception']}"
    return f"**non-finite** {', '.join(row['non_finite'])}" if row["non_finite"] else "none"


def reliability_tables(rel: dict) -> list[str]:
    s = rel["summary"]
    out = [f"{s['runs']} runs: {s['exceptions']} raised an exception, "
           f"{s['runs_with_non_finite_values']} recorded a value that is not finite; "
           f"diverged: {', '.join(f'`{d}`' for d in s['diverged']) or 'none'}."]
    for base, b in rel["bases"].items():
        out += ["", f"#### `{base}`: {b['description']} ({b['stop']:g} s, delta = "
                f"{b['delta']:g} s)", ""]
        rows = []
        for name, r in b["faults"].items():
            if r["exception"]:
                rows.append([f"`{name}`", "—", "—", "—", "—", "—", "—", "—", "—", "—",
                             _faults_cell(r)])
                continue
            rm = r["rmse"]
            diverged = (f"**yes** (at {r['end_time']:g} s)" if r["end_time"] < b["stop"] - 1e-9
                        else "**yes**") if r["diverged"] else "no"
            rows.append([f"`{name}`", diverged, _num(rm["x"]), _num(rm["y"]), _num(rm["z"]),
                         _num(rm["psi"]), _num(r["max_position_error"]), str(r["held"]),
                         f"{r['saturated']} / {r['steps']}",
                         _num(r["worst_riccati_residual"]), _faults_cell(r)])
        out += _table(["fault", "diverged", "RMSE x [m]", "RMSE y [m]", "RMSE z [m]",
                       "RMSE psi [rad]", "max pos. err. [m]", "held", "saturated / steps",
                       "worst Riccati residual", "exception, non-finite"], rows)
    fmu = rel.get("fmu", {})
    out += ["", "#### Through the FMUs (FMPy master, Jacobi, loaded once and reset "
            "between runs)", ""]
    if "faults" not in fmu:
        out.append(f"Not done: {fmu.get('not_done') or fmu.get('error', '')}")
        return out
    rows = []
    for name, c in fmu["faults"].items():
        if c["error"]:
            rows.append([f"`{fmu['base']}+{name}`", f"**CosimError** {c['error']}", "—", "—",
                         "—", "—", "—"])
            continue
        same = ("**bit for bit**" if c["identical_to_in_process"] else
                f"differs by {_num(c['max_difference_to_in_process'])}")
        rows.append([f"`{fmu['base']}+{name}`", f"{c['steps']}" + (" (stopped early)" if
                     c["stopped_early"] else ""), "**yes**" if c["diverged"] else "no",
                     str(c["held"]), str(c["saturated"]),
                     ", ".join(c["non_finite"]) or "none", same])
    out += _table(["scenario", "steps", "diverged", "held", "saturated", "non-finite",
                   "against the in-process run"], rows)
    return out


def markdown(data: dict) -> str:
    env = data["environment"]
    lines = [f"# quad-fmu bench ({'quick' if data['quick'] else 'full'})", "",
             f"- date: {env['date']}",
             f"- machine: {env['cpu']}, {env['cores']} cores, load average "
             f"{', '.join(f'{v:.2f}' for v in env['load_average'] or [])} at the start, "
             f"{', '.join(f'{v:.2f}' for v in data.get('load_average_end') or [])} at the end "
             "(shared: figures are medians with their spread)",
             f"- {env['platform']}, Python {env['python']}, BLAS {env['blas']} limited to "
             f"{data.get('blas_threads_used', 1)} thread (was {data.get('blas_threads_before')})",
             "- packages: " + ", ".join(f"{k} {v}" for k, v in env["packages"].items()),
             f"- commit: {env['git']}",
             f"- command: `{data['command']}`; took {data['wall_time_s']:.0f} s", ""]
    if data.get("notes"):
        lines += ["Notes:", ""] + [f"- {n}" for n in data["notes"]] + [""]
    speed = data.get("speed", {})
    lines += ["## Speed", ""] + speed_summary(speed) + speed_details(speed)
    lines += ["", "## Tracking quality", "",
              "Every scenario x every controller, in process, through the same plant, same "
              "delta; `held` = steps whose control was held (singular F or failed Riccati), "
              "`saturated` = steps whose command needed rotor speeds outside [0, w_max].", ""]
    lines += tracking_tables(data["tracking"])
    if data["tracking"].get("plots"):
        lines += ["", "Plots: " + ", ".join(f"`{p}`" for p in data["tracking"]["plots"])]
    if data.get("quality"):
        lines += quality_table(data["quality"])
    if data.get("vehicles"):
        from .vehicles import markdown as vehicles_markdown
        lines += ["", "### Real vehicles: every preset x the matrix's references", "",
                  "`RHC tuned` against `SE3` (Lee, Leok, McClamroch 2010), the cascaded PID "
                  "and the hover LQR, each with feedforward and its hover poles at the "
                  "tuned design, each with the vehicle's rotor limits (clipped as the "
                  "vehicle clips).", ""]
        lines += vehicles_markdown(data["vehicles"])
    rel = data.get("reliability")
    if rel:
        lines += ["", "## Reliability", "",
                  "Every named fault (`quad_fmu.scenarios.FAULTS`) with the receding-horizon "
                  "controller (BL1, Q = I, R = I), in process: on `hover`, and on the paper's "
                  "steps (`vcca2015-fig3`) except the actuator faults (they switch rotor "
                  "limits on, with which the step scenario alone already loses the vehicle: "
                  "the `rotor-limits` scenario above); `none` is the base without a fault. "
                  "`held` = steps whose control was held, `saturated` = steps whose command "
                  "needed rotor speeds outside [0, w_max], worst Riccati residual = the "
                  "largest relative residual of any solve in the run.", ""]
        lines += reliability_tables(rel)
        if rel.get("plots"):
            lines += ["", "Plots: " + ", ".join(f"`{p}`" for p in rel["plots"])]
    sw = data.get("sweep")
    if sw:
        from .sweep import markdown as sweep_markdown
        lines += ["", "## Sweeps on dask", ""]
        lines += ([f"not done: {sw.get('not_done') or sw.get('error')}"]
                  if "not_done" in sw or "error" in sw else [sweep_markdown(sw).rstrip()])
    return "\n".join(lines) + "\n"
