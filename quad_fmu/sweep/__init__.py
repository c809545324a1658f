"""Parameter sweeps and Monte Carlo robustness studies on dask.distributed.

:func:`load_spec` checks a TOML spec (:mod:`quad_fmu.sweep.spec`),
:func:`run_sweep` runs it (:mod:`quad_fmu.sweep.runner`), rows go to Parquet and
CSV as batches finish (:mod:`quad_fmu.sweep.results`), :func:`plot_sweep` draws
the heatmap / box plots (:mod:`quad_fmu.sweep.plots`). The command line is
``quad-fmu sweep SPEC.toml``. Spec parsing needs only the library; running
needs the ``sweep`` extra (dask[distributed], pyarrow) and, for FMU runs, ``fmi``.
"""
from .spec import PARAMETERS, SweepSpec, SweepSpecError, load_spec, parse_spec
from .runner import SweepOutcome, run_sweep
from .results import read_results


def plot_sweep(*args, **kwargs):
    from .plots import plot_sweep as plot
    return plot(*args, **kwargs)


__all__ = ["PARAMETERS", "SweepSpec", "SweepSpecError", "SweepOutcome", "load_spec",
           "parse_spec", "plot_sweep", "read_results", "run_sweep"]
