"""The quad-fmu bench: tracking quality against baseline controllers, and speed
against what a user would write without this project.

Entry point: :func:`run_bench` (``python -m bench [--quick] [--out DIR]`` or
``quad-fmu bench``, see :mod:`bench.__main__`). The parts are importable on their own:
:mod:`bench.tracking`, :mod:`bench.speed`, :mod:`bench.memory`,
:mod:`bench.naive` (the naive baselines), :mod:`bench.pid_tuning`.
"""
from .run import run_bench

__all__ = ["run_bench"]
