"""Signals that go bad mid-run, for the tests of what a master does then."""
import math

from quad_fmu.references import Reference, reference


def steps_with_nan_x_ref(after: float) -> Reference:
    """The paper's Fig. 3 steps, with x_ref NaN from ``after`` [s] on."""
    steps = reference("steps")

    def bad(t):
        y = steps(t)
        if t >= after:
            y[0] = math.nan
        return y

    return Reference("nan-at-half", f"x_ref NaN from {after:g} s", bad)
