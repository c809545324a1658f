"""Figures of a closed-loop result (matplotlib, no screen needed)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .names import INPUT_NAMES, INPUT_UNITS, OUTPUT_NAMES, OUTPUT_UNITS, REFERENCE_NAMES, \
    ROTOR_NAMES


def _pyplot():
    import matplotlib
    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt
    return plt


def plot_outputs(result: np.ndarray, path, title: str = "") -> Path:
    """The paper's Fig. 3 layout: x, y, z, psi against their references, four panels."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharex=True)
    t = result["time"]
    for ax, name, ref, unit in zip(axes.flat, OUTPUT_NAMES, REFERENCE_NAMES, OUTPUT_UNITS):
        ax.plot(t, result[ref], "--", color="0.4", label="reference")
        ax.plot(t, result[name], color="C0", label=name)
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    for ax in axes[1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_inputs(result: np.ndarray, path, title: str = "") -> Path:
    """The control u1..u4 and the rotor speeds w1..w4 the plant runs at."""
    plt = _pyplot()
    fig, axes = plt.subplots(5, 1, figsize=(9, 10), sharex=True)
    t = result["time"]
    for ax, name, unit in zip(axes, INPUT_NAMES, INPUT_UNITS):
        ax.step(t, result[name], where="post")
        ax.set_ylabel(f"{name} [{unit}]")
        ax.grid(alpha=0.3)
    for name in ROTOR_NAMES:
        axes[-1].plot(t, result[name], label=name)
    axes[-1].set_ylabel("rotor speed [rad/s]")
    axes[-1].legend(ncol=4, fontsize=8)
    axes[-1].grid(alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_path(result: np.ndarray, path, title: str = "") -> Path:
    """The 3-D flight path and the reference path."""
    plt = _pyplot()
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(result["x_ref"], result["y_ref"], result["z_ref"], "--", color="0.4",
            label="reference")
    ax.plot(result["x"], result["y"], result["z"], color="C0", label="vehicle")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend()
    ax.set_title(title)
    path = Path(path)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
