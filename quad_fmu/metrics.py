"""Tracking metrics of a closed-loop result (a structured array of quad_fmu.records)."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .names import OUTPUT_NAMES, REFERENCE_NAMES
from .references import Step
from .rotor_map import ENVELOPE_TOLERANCE, rotor_squares

#: A run counts as diverged when the position error ends above this [m] ...
DIVERGED_POSITION_ERROR = 10.0
#: ... or roll or pitch ever leaves (-pi/2, pi/2) (the vehicle flipped).
DIVERGED_TILT = math.pi / 2
#: The steady-tracking RMSE leaves out the first STEADY_AFTER seconds [s].
STEADY_AFTER = 3.0


@dataclass(frozen=True)
class Metrics:
    """Tracking quality of one run.

    Attributes
    ----------
    rmse : dict
        Root-mean-square error of each output x, y, z [m], psi [rad].
    max_error : dict
        Largest absolute error of each output.
    max_position_error : float
        Largest Euclidean position error [m].
    settling_time : dict
        Per step ("x@1.0" etc.): time from the step until the output stays
        within ``band`` of the step size around the new value [s]; None if it
        never settles before the next step of that output or the end of the run.
    diverged : bool
        Non-finite state, the run stopped early, final position error above
        DIVERGED_POSITION_ERROR, or a roll/pitch beyond +-90 degrees.
    rmse_steady : dict
        RMSE of each output after the first STEADY_AFTER seconds (steady
        tracking); nan where the run is shorter.
    held : int
        Steps whose control was held (singular F, failed Riccati), where the
        result has the ``held_steps`` column (0 otherwise).
    """

    rmse: dict
    max_error: dict
    max_position_error: float
    settling_time: dict
    diverged: bool
    rmse_steady: dict = None
    held: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


def settling_time(time: np.ndarray, value: np.ndarray, step_time: float, target: float,
                  size: float, end_time: float, band: float = 0.02) -> float | None:
    """Time after ``step_time`` from which |value - target| <= band |size| up to end_time."""
    window = (time >= step_time) & (time < end_time)
    if not window.any() or size == 0.0:
        return None
    t, v = time[window], value[window]
    outside = np.nonzero(~(np.abs(v - target) <= band * abs(size)))[0]
    if len(outside) == 0:
        return 0.0
    if outside[-1] == len(t) - 1:
        return None
    return round(float(t[outside[-1] + 1] - step_time), 9)     # drop the time grid's rounding


def _step_table(steps: tuple[Step, ...], start: dict[str, float], stop: float):
    """(output, time, target, size, until) for each step."""
    out = []
    for name in OUTPUT_NAMES:
        own = [s for s in steps if s.output == name]
        prev = start[name]
        for i, s in enumerate(own):
            until = own[i + 1].time if i + 1 < len(own) else stop + 1e-9
            out.append((name, s.time, s.value, s.value - prev, until))
            prev = s.value
    return out


def tracking_metrics(result: np.ndarray, steps: tuple[Step, ...] = (), *,
                     stop: float | None = None, band: float = 0.02) -> Metrics:
    """RMSE, max error, settling times and divergence of a result.

    Parameters
    ----------
    result : structured array with the state and reference columns.
    steps : the reference's steps (``Reference.steps``), for settling times.
    stop : float, optional
        The time the run was meant to reach; a result ending earlier diverged.
    band : float
        Settling band as a fraction of each step's size.
    """
    t = result["time"]
    err = {n: result[n] - result[r] for n, r in zip(OUTPUT_NAMES, REFERENCE_NAMES)}
    finite = all(np.all(np.isfinite(e)) for e in err.values())
    rmse = {n: float(np.sqrt(np.mean(e ** 2))) for n, e in err.items()}
    max_error = {n: float(np.max(np.abs(e))) for n, e in err.items()}
    pos = np.sqrt(err["x"] ** 2 + err["y"] ** 2 + err["z"] ** 2)
    tilt = max(np.max(np.abs(result["phi"])), np.max(np.abs(result["theta"])))
    end = float(t[-1])
    diverged = (not finite or not pos[-1] <= DIVERGED_POSITION_ERROR
                or not tilt < DIVERGED_TILT
                or (stop is not None and end < stop - 1e-9))
    start = {n: float(result[r][0]) for n, r in zip(OUTPUT_NAMES, REFERENCE_NAMES)}
    first = float(t[0])
    settle = {}
    for name, ts, target, size, until in _step_table(steps, start, end):
        if ts <= first:
            continue
        settle[f"{name}@{ts:g}"] = settling_time(t, result[name], ts, target, size,
                                                 min(until, end + 1e-9), band)
    late = t >= first + STEADY_AFTER - 1e-9
    rmse_steady = {n: float(np.sqrt(np.mean(e[late] ** 2))) if late.any() else float("nan")
                   for n, e in err.items()}
    names = result.dtype.names or ()
    held = int(result["held_steps"][-1]) if "held_steps" in names and len(result) else 0
    return Metrics(rmse, max_error, float(np.max(pos)), settle, bool(diverged),
                   rmse_steady, held)


def envelope_violations(result: np.ndarray, params, w_max=None, *, after: float = 0.0) -> int:
    """Steps whose commanded u (columns u1..u4) needs some w_i^2 outside [0, w_max^2].

    Counted from the command the controller sent, whatever rotor_limits is (with
    rotor limits on, a clipped command is inside by construction; its status
    SATURATED counts the raw command instead). ``after``: count only from that
    time [s]. The tolerance of the controller's status
    (:data:`quad_fmu.rotor_map.ENVELOPE_TOLERANCE`) absorbs rounding at the limit.
    """
    w_max = params.max_rotor_speed if w_max is None else w_max
    top = np.square(np.asarray(w_max, dtype=float)) * np.ones(4)
    u = np.stack([result[n] for n in ("u1", "u2", "u3", "u4")], axis=1)
    w2 = u @ rotor_squares(np.eye(4), params).T
    tol = ENVELOPE_TOLERANCE * top
    outside = np.any((w2 < -tol) | (w2 > top + tol), axis=1) & (result["time"] >= after)
    return int(np.count_nonzero(outside))


def run_summary(result: np.ndarray, sc, run, fmus: str | None = None,
                variant: str | None = None) -> dict:
    """The summary of one closed-loop run, as ``quad-fmu simulate`` writes it to
    ``metrics.json`` and a sweep stores it per run: the scenario's settings, the
    tracking metrics (:func:`tracking_metrics`), the controller's status counts, the
    commands outside the rotor envelope, and the run's timing.

    ``sc`` is the scenario flown (:class:`quad_fmu.scenarios.Scenario`); ``run`` is
    anything with the attributes ``algorithm``, ``steps``, ``wall_time``,
    ``load_time`` and ``real_time_factor`` (the co-simulation's, the SSP system's
    or an in-process run's). ``fmus`` (the FMU kind) and ``variant`` (the controller
    variant, with whether the reference's derivatives reach it) are added if given.
    """
    from .controller import Status
    m = tracking_metrics(result, sc.ref.steps, stop=sc.stop)
    status = result["status"]
    return {
        "scenario": sc.name,
        "model": sc.model,
        "algorithm": run.algorithm,
        "delta": sc.delta,
        "stop": sc.stop,
        "steps": run.steps,
        **m.as_dict(),
        "held_steps": int(result["held_steps"][-1]),
        "saturated_steps": int(np.count_nonzero(status == Status.SATURATED)),
        "singular_F_rows": int(np.count_nonzero(status == Status.SINGULAR_F_HELD)),
        "riccati_failed_rows": int(np.count_nonzero(status == Status.RICCATI_FAILED_HELD)),
        "commands_outside_envelope": envelope_violations(result, sc.plant_params),
        "wall_time_s": run.wall_time,
        "load_time_s": run.load_time,
        "real_time_factor": run.real_time_factor,
        **({} if fmus is None else {"fmus": fmus}),
        **({} if variant is None else {"variant": variant,
                                       "reference_derivatives": sc.reference_derivatives}),
    }
