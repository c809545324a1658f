"""Reference trajectories y_ref(t) = (x, y, z, psi) [m, m, m, rad], each with a name.

A :class:`Reference` is a function of time plus what the metrics and the
controller's feedforward need to know about it: the steps it makes (for
settling times) and, where known, its velocity and acceleration in closed form
(what a host with the reference's derivatives passes the controller; without
them the controller differences the samples). ``REFERENCES`` holds the named
ones; :func:`reference` looks one up.
"""
from __future__ import annotations

import math
from bisect import bisect_right
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from .errors import ScenarioError
from .names import OUTPUT_NAMES


@dataclass(frozen=True)
class Step:
    """A step of one output's reference: at ``time`` [s], ``output`` goes to ``value``."""

    time: float
    output: str
    value: float


@dataclass(frozen=True)
class Reference:
    """A named reference trajectory.

    Attributes
    ----------
    name, description : str
    fn : callable
        t [s] -> (4,) array (x, y, z, psi).
    steps : tuple of Step
        The steps of a piecewise-constant reference (empty for smooth ones).
    derivatives : callable or None
        t [s] -> ((4,) velocity, (4,) acceleration) of fn, in closed form; None
        if unknown. A step counts as a step, not a velocity: a piecewise-constant
        reference has zero derivatives.
    values : callable or None
        t [s] -> the same four values as fn, as a sequence of Python floats (the
        closed loop's per-period path); None: ``fn(t).tolist()``.
    """

    name: str
    description: str
    fn: Callable[[float], np.ndarray]
    steps: tuple[Step, ...] = ()
    derivatives: Callable[[float], tuple[np.ndarray, np.ndarray]] | None = None
    values: Callable[[float], Sequence[float]] | None = None

    def __call__(self, t: float) -> np.ndarray:
        return self.fn(t)

    def floats(self, t: float) -> Sequence[float]:
        """The reference at t as four Python floats."""
        return self.fn(t).tolist() if self.values is None else self.values(t)

    def rates(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(velocity, acceleration) at t, each (4,); ScenarioError if not known."""
        if self.derivatives is None:
            raise ScenarioError(f"reference {self.name!r} has no derivatives in closed form")
        return self.derivatives(t)

    def sample(self, times: np.ndarray) -> np.ndarray:
        """(len(times), 4) array of the reference at each time."""
        return np.array([self.fn(float(t)) for t in times]).reshape(len(times), len(OUTPUT_NAMES))


def steps_reference(name: str, description: str, steps: tuple[Step, ...],
                    start: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)) -> Reference:
    """A piecewise-constant reference from its steps (each holds from its time on)."""
    index = {n: i for i, n in enumerate(OUTPUT_NAMES)}
    for s in steps:
        if s.output not in index:
            raise ScenarioError(f"step output must be one of {OUTPUT_NAMES}, got {s.output!r}")
    ordered = tuple(sorted(steps, key=lambda s: s.time))
    # levels[i]: the reference once the first i steps (in time order) have happened.
    times = [s.time for s in ordered]
    y = [float(v) for v in start]
    levels = [tuple(y)]
    for s in ordered:
        y[index[s.output]] = float(s.value)
        levels.append(tuple(y))

    def values(t: float) -> tuple:
        return levels[bisect_right(times, t)]       # the steps with time <= t

    def fn(t: float) -> np.ndarray:
        return np.array(values(t))

    return Reference(name, description, fn, ordered, _at_rest, values)


def _at_rest(t: float) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(len(OUTPUT_NAMES)), np.zeros(len(OUTPUT_NAMES))


#: The project's reconstruction of the paper's Fig. 3 (its exact signals are not
#: recoverable from the text): each output steps once, one after the other, so the
#: "little interconnection effect" between channels shows: x to 1 m at 1 s,
#: y to 1 m at 2 s, z to 1 m at 3 s, psi to 0.8 rad at 4 s.
FIG3_STEPS = (Step(1.0, "x", 1.0), Step(2.0, "y", 1.0), Step(3.0, "z", 1.0),
              Step(4.0, "psi", 0.8))


def _circle(t: float, radius: float = 1.0, period: float = 20.0) -> np.ndarray:
    w = 2.0 * math.pi / period
    return np.array((radius * math.sin(w * t), radius * (1.0 - math.cos(w * t)), 1.0, 0.0))


def _circle_derivatives(t: float, radius: float = 1.0, period: float = 20.0):
    w = 2.0 * math.pi / period
    s, c = math.sin(w * t), math.cos(w * t)
    return (np.array((radius * w * c, radius * w * s, 0.0, 0.0)),
            np.array((-radius * w * w * s, radius * w * w * c, 0.0, 0.0)))


_HELIX_CLIMB = 0.05     # [m/s]


def _helix(t: float) -> np.ndarray:
    c = _circle(t)
    c[2] = _HELIX_CLIMB * t
    return c


def _helix_derivatives(t: float):
    rate, accel = _circle_derivatives(t)
    rate[2] = _HELIX_CLIMB
    return rate, accel


def _figure8(t: float, a: float = 1.0, period: float = 20.0) -> np.ndarray:
    w = 2.0 * math.pi / period
    return np.array((a * math.sin(w * t), 0.5 * a * math.sin(2.0 * w * t), 1.0, 0.0))


def _figure8_derivatives(t: float, a: float = 1.0, period: float = 20.0):
    w = 2.0 * math.pi / period
    return (np.array((a * w * math.cos(w * t), a * w * math.cos(2.0 * w * t), 0.0, 0.0)),
            np.array((-a * w * w * math.sin(w * t), -2.0 * a * w * w * math.sin(2.0 * w * t),
                      0.0, 0.0)))


def cosine_ramp(t: float, t0: float, t1: float) -> float:
    """0 before t0, 1 after t1, a smooth (cosine) blend between."""
    if t <= t0:
        return 0.0
    if t >= t1:
        return 1.0
    return 0.5 - 0.5 * math.cos(math.pi * (t - t0) / (t1 - t0))


def cosine_ramp_derivatives(t: float, t0: float, t1: float) -> tuple[float, float]:
    """First and second derivatives of :func:`cosine_ramp` (0 outside (t0, t1))."""
    if t <= t0 or t >= t1:
        return 0.0, 0.0
    k = math.pi / (t1 - t0)
    phase = k * (t - t0)
    return 0.5 * k * math.sin(phase), 0.5 * k * k * math.cos(phase)


_YAW180_GAINS = np.array((2.0, 0.0, 1.0, math.pi))     # x, y, z, psi at the ramp's end


def _yaw180(t: float) -> np.ndarray:
    """Yaw from 0 to pi between 1 s and 6 s while flying 2 m along x, 1 m up."""
    return _YAW180_GAINS * cosine_ramp(t, 1.0, 6.0)


def _yaw180_derivatives(t: float):
    d1, d2 = cosine_ramp_derivatives(t, 1.0, 6.0)
    return _YAW180_GAINS * d1, _YAW180_GAINS * d2


_FAST_CIRCLE = {"radius": 2.0, "period": 8.0}
_FAST_CIRCLE_ALTITUDE = 1.5     # [m]


def _fast_circle(t: float) -> np.ndarray:
    c = _circle(t, **_FAST_CIRCLE)
    c[2] = _FAST_CIRCLE_ALTITUDE
    return c


def _fast_circle_derivatives(t: float):
    return _circle_derivatives(t, **_FAST_CIRCLE)


#: Every output steps at once, far: x and y 3 m, z 2 m, psi 1.5 rad at 1 s.
BIG_STEPS = (Step(1.0, "x", 3.0), Step(1.0, "y", 3.0), Step(1.0, "z", 2.0),
             Step(1.0, "psi", 1.5))


REFERENCES: dict[str, Reference] = {
    r.name: r for r in (
        steps_reference("steps", "reconstruction of the paper's Fig. 3: x 1 m at 1 s, "
                        "y 1 m at 2 s, z 1 m at 3 s, psi 0.8 rad at 4 s", FIG3_STEPS),
        steps_reference("hover", "climb to 1 m at 1 s and hold", (Step(1.0, "z", 1.0),)),
        Reference("circle", "circle of radius 1 m at 1 m altitude, 20 s per turn", _circle,
                  derivatives=_circle_derivatives),
        Reference("fast-circle", "circle of radius 2 m at 1.5 m altitude, 8 s per turn "
                  "(1.57 m/s, 1.23 m/s^2)", _fast_circle, derivatives=_fast_circle_derivatives),
        steps_reference("big-steps", "x and y 3 m, z 2 m and psi 1.5 rad, all at 1 s",
                        BIG_STEPS),
        Reference("helix", "the circle, climbing at 0.05 m/s", _helix,
                  derivatives=_helix_derivatives),
        Reference("figure8", "figure-eight 2 m by 1 m at 1 m altitude, 20 s per loop",
                  _figure8, derivatives=_figure8_derivatives),
        Reference("yaw180", "yaw through 180 degrees (1 s to 6 s) while moving 2 m in x "
                  "and climbing 1 m", _yaw180, derivatives=_yaw180_derivatives),
    )
}


def reference(name: str) -> Reference:
    """The named reference; ScenarioError listing the known names otherwise."""
    try:
        return REFERENCES[name]
    except KeyError:
        raise ScenarioError(
            f"unknown reference {name!r}; known: {', '.join(REFERENCES)}") from None
