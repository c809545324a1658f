"""Small helpers of the speed bench: medians and spread, the machine, the versions."""
from __future__ import annotations

import datetime
import importlib.metadata
import os
import platform
import subprocess
import time
from pathlib import Path

import numpy as np


def spread(samples) -> dict:
    """Median, quartiles, min, max and count of a list of numbers."""
    a = np.asarray(list(samples), dtype=float)
    if a.size == 0:
        return {"n": 0}
    q1, med, q3 = np.percentile(a, (25, 50, 75))
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "min": float(a.min()),
            "max": float(a.max()), "n": int(a.size), "samples": a.tolist()}


def timed(fn, *args, **kwargs):
    """(seconds, return value) of one call, perf_counter."""
    start = time.perf_counter()
    value = fn(*args, **kwargs)
    return time.perf_counter() - start, value


def cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.lower().startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def environment() -> dict:
    """CPU, cores, load, OS, Python, package versions, git commit, date."""
    versions = {}
    for pkg in ("quad-fmu", "numpy", "scipy", "fmpy", "pythonfmu", "matplotlib"):
        try:
            versions[pkg] = importlib.metadata.version(pkg)
        except importlib.metadata.PackageNotFoundError:
            versions[pkg] = None
    try:
        blas = np.show_config(mode="dicts")["Build Dependencies"]["blas"]["name"]
    except Exception:       # the layout of show_config differs between numpy versions
        blas = None
    return {
        "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
        "cpu": cpu_model(),
        "cores": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "blas": blas,
        "packages": versions,
        "git": git_commit(),
    }


def git_commit() -> str | None:
    """HEAD of the checkout the bench runs from, with '+dirty' if it has changes."""
    root = Path(__file__).resolve().parent.parent
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root,
                              capture_output=True, text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"],
                               cwd=root, capture_output=True, text=True,
                               timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return (head + ("+dirty" if dirty else "")) if head else None


def _openblas_libraries():
    """ctypes handles of the OpenBLAS copies loaded in this process (numpy's, scipy's)."""
    import ctypes
    paths = set()
    try:
        for line in Path("/proc/self/maps").read_text().splitlines():
            parts = line.split()
            path = parts[-1] if len(parts) >= 6 else ""
            if "openblas" in Path(path).name.lower() and ".so" in Path(path).name:
                paths.add(path)
    except OSError:
        return []
    libs = []
    for path in sorted(paths):
        try:
            libs.append((path, ctypes.CDLL(path)))
        except OSError:
            pass
    return libs


_SETTERS = ("scipy_openblas_set_num_threads64_", "scipy_openblas_set_num_threads",
            "openblas_set_num_threads64_", "openblas_set_num_threads")
_GETTERS = ("scipy_openblas_get_num_threads64_", "scipy_openblas_get_num_threads",
            "openblas_get_num_threads64_", "openblas_get_num_threads")


def blas_threads() -> dict:
    """Threads each loaded OpenBLAS uses, by library file name."""
    out = {}
    for path, lib in _openblas_libraries():
        for name in _GETTERS:
            if hasattr(lib, name):
                out[Path(path).name] = int(getattr(lib, name)())
                break
    return out


def limit_blas_threads(n: int = 1) -> dict:
    """Set every loaded OpenBLAS to n threads; returns the previous counts.

    The bench's matrices are 12x12 to 24x24: BLAS threads only add
    synchronization, and on a busy two-core machine OpenBLAS's spinning
    threads slow scipy's Schur-based Riccati solver down about tenfold (seen
    here: 7 to 9 ms a solve instead of 0.8 ms). The bench therefore times
    everything single-threaded, for the project and the naive code alike.
    """
    before = blas_threads()
    for path, lib in _openblas_libraries():
        for name in _SETTERS:
            if hasattr(lib, name):
                getattr(lib, name)(int(n))
                break
    return before


class blas_threads_limited:
    """Context manager: every loaded OpenBLAS at n threads inside, restored after."""

    def __init__(self, n: int = 1) -> None:
        self.n = n
        self._before: dict = {}

    def __enter__(self) -> "blas_threads_limited":
        self._before = limit_blas_threads(self.n)
        return self

    def __exit__(self, *exc) -> None:
        for path, lib in _openblas_libraries():
            count = self._before.get(Path(path).name)
            if count is None:
                continue
            for name in _SETTERS:
                if hasattr(lib, name):
                    getattr(lib, name)(int(count))
                    break
