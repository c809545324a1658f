"""The master algorithms, written once (:func:`quad_fmu.closed_loop.run_units`), on
units whose trajectories are known by hand.

Each unit here is a one-period delay: its step stores its input, its output is the
value stored. Fed by the signal s(t_k) = k, a chain of delays is a shift register,
so the value every unit shows at every point follows from the algorithm's
definition alone:

- Jacobi: every unit steps from the values at t_k, so a unit j places down the
  chain shows k - j at t_k (its initial 0 until the signal arrives);
- Gauss-Seidel in chain order: each unit takes its producer's output after the
  producer's step, so the whole chain passes s(t_k) on within the step.
"""
import math

import pytest

from quad_fmu.closed_loop import run_units
from quad_fmu.errors import ParameterError


class Delay:
    """y(t_{k+1}) = input(t_k); y(t_0) = 0. ``source()`` gives the input."""

    def __init__(self, source, log, name):
        self.source, self.log, self.name = source, log, name
        self.y = 0.0
        self.held = None

    def read(self, record):
        self.log.append(("read", self.name, record))
        return (self.y,)

    def set_inputs(self, t):
        self.held = self.source()

    def step(self, t, h):
        self.log.append(("step", self.name, t))
        self.y = self.held


def chain(n_units, log):
    """The signal k -> Delay 0 -> Delay 1 -> ...; returns (units, signal state)."""
    signal = {"s": 0.0}
    units = []
    for j in range(n_units):
        source = (lambda: signal["s"]) if j == 0 else (lambda u=None, j=j: units[j - 1].y)
        units.append(Delay(source, log, f"d{j}"))
    return units, signal


def run(n_units, algorithm, n, *, order=None, after=None, record_every=1, stop=None):
    log, rows = [], []
    units, signal = chain(n_units, log)
    delta = 0.5

    def signals(t):
        signal["s"] = round(t / delta)
        return signal["s"]

    steps = run_units(units, signals=signals, record=lambda t, s, out: rows.append(
        (t, s, *(o[0] for o in out))), t0=1.0, delta=delta, n=n, algorithm=algorithm,
        order=order, after=after, record_every=record_every,
        stop=None if stop is None else lambda: stop(units), interrupted=None)
    return steps, rows, log


def test_jacobi_is_a_shift_register_of_one_period_a_unit():
    steps, rows, _ = run(3, "jacobi", 6)
    assert steps == 6 and len(rows) == 7
    for k, (t, s, *y) in enumerate(rows):
        kk = k + 2                                  # t0 = 1.0 = 2 periods of 0.5
        assert t == 1.0 + 0.5 * k and s == kk
        assert y == [kk - 1 if k >= 1 else 0.0, kk - 2 if k >= 2 else 0.0,
                     kk - 3 if k >= 3 else 0.0]


def test_gauss_seidel_passes_the_signal_down_the_chain_within_the_step():
    """Order d0, d1, d2: d0 and d1 have a consumer after them, so their row entry is
    taken after their step (= s(t_k)); d2 has none, its entry is its value at t_k."""
    steps, rows, _ = run(3, "gauss-seidel", 5, after=(True, True, False))
    for k, (t, s, y0, y1, y2) in enumerate(rows[:-1]):
        assert (y0, y1) == (s, s)
        assert y2 == (s - 1 if k >= 1 else 0.0)
    t, s, y0, y1, y2 = rows[-1]                      # the last point: nobody steps
    assert (y0, y1, y2) == (s - 1, s - 1, s - 1)


def test_gauss_seidel_against_the_chain_runs_like_jacobi():
    """In reverse order every unit steps before its producer: each takes the value at
    t_k, which is Jacobi's trajectory."""
    _, jacobi, _ = run(3, "jacobi", 6)
    _, reverse, _ = run(3, "gauss-seidel", 6, order=(2, 1, 0))
    assert reverse == jacobi


def test_each_unit_is_read_once_a_period_and_rows_skip_as_asked():
    """Gauss-Seidel reads each unit once a period (after its step; the last unit at the
    point); record_every 3 records points 0, 3, 6 and the last (7), with the unit
    reads asked for a record exactly at those points."""
    steps, rows, log = run(2, "gauss-seidel", 7, after=(True, False), record_every=3)
    assert [round((t - 1.0) / 0.5) for t, *_ in rows] == [0, 3, 6, 7]
    reads = [e for e in log if e[0] == "read"]
    # d0: once before the first step, then once after each of its 7 steps (the last
    # point takes the read after the step from t_6, a read for a record); d1: once at
    # every point.
    d0_records = [e[2] for e in reads if e[1] == "d0"]
    assert d0_records == [True, True, False, False, True, False, False, True]
    assert [e[2] for e in reads if e[1] == "d1"] == [k % 3 == 0 or k == 7 for k in range(8)]


def test_a_stop_records_the_point_and_steps_no_further():
    steps, rows, log = run(2, "jacobi", 10, record_every=4,
                           stop=lambda units: units[1].y >= 4)
    # d1 shows s - 2 from t_2 on: it reaches 4 at s = 6, point k = 4; that row is
    # recorded once and nothing steps after it.
    assert steps == 4 and [r[1] for r in rows] == [2, 6]
    assert rows[-1][2:] == (5, 4)
    assert max(e[2] for e in log if e[0] == "step") == 1.0 + 0.5 * 3


def test_a_row_is_recorded_before_the_units_after_it_step():
    """Under Gauss-Seidel the row of t_k is complete once the units whose entries are
    taken after their step have stepped: a failure of a later unit keeps it."""
    log, rows = [], []
    units, signal = chain(2, log)

    def fail(t, h):
        if t >= 1.0:
            raise RuntimeError("d1 fails")
    units[1].step = fail
    with pytest.raises(RuntimeError):
        run_units(units, signals=lambda t: signal.update(s=t) or t,
                  record=lambda t, s, out: rows.append(t), t0=0.0, delta=0.5, n=5,
                  algorithm="gauss-seidel", after=(True, False))
    assert rows == [0.0, 0.5, 1.0]


def test_the_last_unit_of_the_order_cannot_be_taken_after_its_step():
    with pytest.raises(ParameterError, match="last unit"):
        run(2, "gauss-seidel", 2, after=(False, True))
    with pytest.raises(ParameterError, match="algorithm"):
        run(2, "newton", 2)


def test_the_closed_loop_is_these_algorithms_on_the_plant_and_the_controller():
    """run_closed_loop's Gauss-Seidel: the controller first, its output recorded after
    its step; a hand-computed loop on scalar units shows the order."""
    from quad_fmu.closed_loop import run_closed_loop

    class Plant:                    # x_{k+1} = x_k + u (held over the period)
        def __init__(self):
            self.x, self.u = [0.0] * 12, 0.0

        def read(self):
            return self.x, (self.x[0],)

        def set_inputs(self, u, force):
            self.u = u[0]

        def step(self, t, h):
            self.x = [self.x[0] + self.u] + [0.0] * 11

    class Controller:               # u = r - x, computed at its step
        def __init__(self):
            self.u = [0.0] * 4

        def read(self, record):
            return self.u, (self.u[0],) if record else None

        def step(self, t, h, x, r):
            self.u = [r[0] - x[0], 0.0, 0.0, 0.0]

    for algorithm, expected_x in (("jacobi", [0, 0, 1, 2, 2]),
                                  ("gauss-seidel", [0, 1, 1, 1, 1])):
        rows = []
        run_closed_loop(Plant(), Controller(), reference=lambda t: [1.0, 0, 0, 0],
                        force=None, measure=None, record=rows.append, t0=0.0, delta=1.0,
                        n=4, algorithm=algorithm, abort_distance=math.inf)
        # Jacobi: u = r - x(t_k) reaches the plant a period later (over the first
        # period the controller's initial 0): u over the periods 0, 1, 1, 0 -> x 0, 0,
        # 1, 2, 2 (the delay overshoots). Gauss-Seidel: u = 1, 0, 0, 0 -> x 0, 1, 1, 1, 1.
        assert [r[1] for r in rows] == expected_x, algorithm
