"""The master's per-period path: the closed loop of a plant FMU and a controller FMU with
the FMI calls of a period made in C.

On native FMUs the Python around the FMI calls is a large part of a period, and most of
it is the crossing from Python into C that each ctypes call costs (about a microsecond,
six calls a period). :func:`lean_closed_loop` makes one crossing a period instead:
``period.c`` (beside this module, compiled once with the project's C compiler into the
user's cache, :func:`period_library`) holds both FMUs' function pointers, value
references and value buffers in one struct and makes the period's FMI calls itself, in
the order :func:`quad_fmu.closed_loop.run_closed_loop` makes them under either algorithm,
with the reads of the next point. Python keeps what is the loop's own: the reference,
the force, the sensor and the reference's derivatives written into the input buffers
before the period, the stop test and the record after it; the controller's Integer
outputs (status, held_steps) are read every period.

It is :func:`~quad_fmu.closed_loop.run_closed_loop` over the two FMUs, to the bit
(``tests/fmi/test_lean_master.py``): the same rows, the same stop, the same error at the
same time with the FMU's own messages. Where the library cannot be compiled (no
ziglang) the master runs the generic loop (``CoSimulation.run(..., lean=False)``).
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import sys
import tempfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..closed_loop import lost
from ..names import FORCE_NAMES, INPUT_NAMES, REFERENCE_DERIVATIVE_NAMES, REFERENCE_NAMES, \
    STATE_NAMES
from .instance import FmuInstance, _refused, picker

#: The C source of the period.
PERIOD_SOURCE = Path(__file__).resolve().parent / "period.c"

_VOID_P, _SIZE = ctypes.c_void_p, ctypes.c_size_t


class _Unit(ctypes.Structure):
    """``qf_unit`` of period.c."""
    _fields_ = [("component", _VOID_P), ("get_real", _VOID_P), ("set_real", _VOID_P),
                ("get_integer", _VOID_P), ("do_step", _VOID_P),
                ("out_vr", _VOID_P), ("n_out", _SIZE), ("out", _VOID_P),
                ("int_vr", _VOID_P), ("n_int", _SIZE), ("ints", _VOID_P),
                ("in_vr", _VOID_P), ("n_in", _SIZE), ("in_", _VOID_P)]


class _LoopStruct(ctypes.Structure):
    """``qf_loop`` of period.c."""
    _fields_ = [("plant", _Unit), ("controller", _Unit), ("state_at", _VOID_P),
                ("n_x", _SIZE), ("u_at", _VOID_P), ("n_u", _SIZE), ("h", ctypes.c_double),
                ("gauss_seidel", ctypes.c_int), ("x_from_master", ctypes.c_int),
                ("failed_call", ctypes.c_int), ("failed_status", ctypes.c_int)]


#: period.c's QF_CALL_* codes: (FMU role, FMI function); the reads are those of the
#: next point.
_CALLS = {1: ("plant", "fmi2GetReal"), 2: ("plant", "fmi2SetReal"),
          3: ("plant", "fmi2DoStep"), 4: ("controller", "fmi2GetReal"),
          5: ("controller", "fmi2GetInteger"), 6: ("controller", "fmi2SetReal"),
          7: ("controller", "fmi2DoStep")}
_READS = {1, 4, 5}


def _cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
    return Path(base) / "quad-fmu"


@lru_cache(maxsize=1)
def period_library():
    """period.c compiled for this machine (once per source, into
    ``$XDG_CACHE_HOME/quad-fmu``, by default ``~/.cache/quad-fmu``) and loaded; None
    where it cannot be (no ziglang, no writable cache): the master then runs the
    generic loop."""
    from .native import compile_shared
    source = PERIOD_SOURCE.read_bytes()
    suffix = ".dll" if sys.platform == "win32" else ".dylib" if sys.platform == "darwin" \
        else ".so"
    name = f"period-{hashlib.sha256(source).hexdigest()[:16]}{suffix}"
    try:
        folder = _cache_dir()
        target = folder / name
        if not target.is_file():
            folder.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".period-", suffix=suffix, dir=folder)
            os.close(fd)
            try:
                compile_shared(tmp, [PERIOD_SOURCE])
                os.replace(tmp, target)          # atomic: concurrent masters may race
            finally:
                if os.path.exists(tmp):
                    os.unlink(tmp)
        lib = ctypes.CDLL(str(target))
    except Exception:                  # no compiler or cache: the generic loop runs
        return None
    return lib


class _Calls:
    """One FMU instance's side of the loop: its function pointers, and the value
    references and buffers of its Real outputs, its Integer outputs and ``inputs``."""

    def __init__(self, fmu: FmuInstance, inputs) -> None:
        self.fmu = fmu
        self.real = [n for n in fmu.outputs if fmu.vars[n].type == "Real"]
        self.integer = [n for n in fmu.outputs if fmu.vars[n].type != "Real"]
        self.out_vr, self.out_buf, self.out_view = self._buffer(self.real, "d")
        self.int_vr, self.int_buf, self.int_view = self._buffer(self.integer, "i")
        self.in_vr, self.in_buf, _ = self._buffer(list(inputs), "d")
        lib = fmu._untyped
        address = ctypes.cast
        self.unit = _Unit(
            fmu._component.value,
            *(address(getattr(lib, f), _VOID_P).value for f in (
                "fmi2GetReal", "fmi2SetReal", "fmi2GetInteger", "fmi2DoStep")),
            address(self.out_vr, _VOID_P).value, len(self.real),
            address(self.out_buf, _VOID_P).value,
            address(self.int_vr, _VOID_P).value, len(self.integer),
            address(self.int_buf, _VOID_P).value,
            address(self.in_vr, _VOID_P).value, len(inputs),
            address(self.in_buf, _VOID_P).value)
        # The outputs of a row in the FMU's order: the Real ones, then the Integer ones,
        # unless the FMU interleaves them.
        interleaved = list(fmu.outputs) != self.real + self.integer
        order = [(0, self.real.index(n)) if n in self.real else (1, self.integer.index(n))
                 for n in fmu.outputs]
        int_view = self.int_view
        if not self.integer:
            self.row = lambda reals: reals
        elif not interleaved:
            self.row = lambda reals: reals + int_view.tolist()
        else:
            def row(reals):
                both = (reals, int_view.tolist())
                return [both[kind][i] for kind, i in order]
            self.row = row

    def _buffer(self, names, kind: str):
        count = len(names)
        vr = (ctypes.c_uint * max(count, 1))(*self.fmu.vrs(names))
        buf = ((ctypes.c_double if kind == "d" else ctypes.c_int) * max(count, 1))()
        view = memoryview(buf).cast("B").cast(kind)[:count]
        return vr, buf, view


def _positions(names, part) -> ctypes.Array:
    return (ctypes.c_size_t * len(part))(*[names.index(n) for n in part])


def lean_closed_loop(lib, plant: FmuInstance, controller: FmuInstance, *, with_force: bool,
                     floats, force, derivatives, measure, record, t0: float, delta: float,
                     n: int, algorithm: str, record_every: int, abort_distance: float,
                     interrupted) -> int:
    """Co-simulate n periods of delta from t0 as
    :func:`quad_fmu.closed_loop.run_closed_loop` does over the two FMUs, with the
    period library ``lib`` (:func:`period_library`); returns the steps done.

    ``with_force``: the plant's force inputs are set (to zeros without ``force``);
    ``floats(t)``: the reference as four floats; ``force(t)``: the external force as
    three floats, or None; ``derivatives(t)``: the reference's velocity and
    acceleration for the controller, or None; ``measure(t, x)``: the sensor between
    plant and controller, or None; ``record(row)``: a recorded row; ``interrupted()``:
    asked once a period (raises KeyboardInterrupt if true). A refused call raises the
    :class:`~quad_fmu.fmi.errors.CosimError` naming the FMU, the call, the time and
    the FMU's messages.
    """
    p = _Calls(plant, INPUT_NAMES + (FORCE_NAMES if with_force else ()))
    c = _Calls(controller, STATE_NAMES + REFERENCE_NAMES + (
        () if derivatives is None else REFERENCE_DERIVATIVE_NAMES))
    state_at, u_at = _positions(p.real, STATE_NAMES), _positions(c.real, INPUT_NAMES)
    gauss_seidel = algorithm == "gauss-seidel"
    loop = _LoopStruct(p.unit, c.unit, ctypes.cast(state_at, _VOID_P).value,
                       len(STATE_NAMES), ctypes.cast(u_at, _VOID_P).value, len(INPUT_NAMES),
                       delta, int(gauss_seidel), int(measure is not None), 0, 0)
    ref = ctypes.byref(loop)
    advance, c_double = lib.qf_loop_advance, ctypes.c_double
    fmus = {"plant": plant, "controller": controller}
    p_view, c_view, c_row = p.out_view, c.out_view, c.row
    p_in, c_in = p.in_buf, c.in_buf
    n_x, n_u = len(STATE_NAMES), len(INPUT_NAMES)
    r_end = n_x + len(REFERENCE_NAMES)
    state = picker(list(state_at))
    no_force = (0.0, 0.0, 0.0)

    def failed(code: int, marks: dict, t: float):
        role, function = _CALLS[code]
        return fmus[role].error(_refused(function, loop.failed_status), marks[role], t)

    marks = {"plant": plant.logged, "controller": controller.logged}
    code = lib.qf_loop_read(ref)
    if code:
        raise failed(code, marks, t0)
    k = 0
    for k in range(n + 1):
        if interrupted():
            raise KeyboardInterrupt
        t = t0 + k * delta
        r = floats(t)
        f = no_force if force is None else force(t)
        rec = k % record_every == 0 or k == n
        y = p_view.tolist()
        x = state(y)
        if k == n or lost(x, r, abort_distance):
            record((t, *y, *r, *f, *c_row(c_view.tolist())))
            break
        if not gauss_seidel and rec:
            record((t, *y, *r, *f, *c_row(c_view.tolist())))
        marks["plant"], marks["controller"] = plant.logged, controller.logged
        try:
            if measure is not None:
                c_in[:n_x] = measure(t, np.asarray(x, dtype=float)).tolist()
            c_in[n_x:r_end] = r
            if derivatives is not None:
                rate, accel = derivatives(t)
                c_in[r_end:] = [*rate, *accel]
            if with_force:
                p_in[n_u:] = f
        except (TypeError, ValueError) as exc:
            raise controller.error(exc, marks["controller"], t) from None
        code = advance(ref, c_double(t))
        if gauss_seidel and rec and code in (0, 1, 2, 3):
            # the row at t: the plant at t, the controller after its step from t
            record((t, *y, *r, *f, *c_row(c_view.tolist())))
        if code:
            # a read that failed is the next point's, but under Gauss-Seidel the
            # controller's read after its step, which is the period's
            late = code == 1 or (code in _READS and not gauss_seidel)
            raise failed(code, marks, t + delta if late else t)
    return k
