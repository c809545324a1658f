"""Mutation testing of the quadrotor's equations (paper eq. 4 and eq. 5).

Each mutation is a small, deliberate mistake in ``quad_fmu/dynamics.py``,
``quad_fmu/rotor_map.py`` or
``quad_fmu/linear_models.py``: a flipped sign, a swapped rotor index, a swapped
inertia, a torque over the wrong inertia, a sin for a cos, m or g dropped. Some
are made in f alone, some consistently in f and the linear models (so that a
test comparing one with the other cannot see them), some in one model alone.

For each mutation the script copies ``quad_fmu/``, ``tests/``, ``bench/`` and
``pyproject.toml`` into a fresh temporary directory (the working tree is never
touched), applies the mutation there and runs::

    python -m pytest -x -q -p no:cacheprovider -m "not integration" \
        tests/library/test_equations.py tests/library/test_library.py

with that directory as cwd and first on PYTHONPATH. A mutation is *killed* if the
tests fail, and *survives* if they pass. Before anything runs, every replacement
is checked to find its text exactly as often as expected, so that a mutation can
never silently become a no-op when the code changes; the unmutated copy must
pass, and must import ``quad_fmu`` from the temporary directory.

Run it from anywhere::

    python tests/helpers/mutations.py            # all mutations, 2 processes
    python tests/helpers/mutations.py -j 1 -k gyro    # only those whose name contains "gyro"

It prints a table (mutation, killed/SURVIVED, seconds) and exits with 1 if any
mutation survived (or could not be run), 0 otherwise.
"""
from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
COPIED = ("quad_fmu", "tests", "bench", "pyproject.toml")
TEST_FILES = ("tests/library/test_equations.py", "tests/library/test_library.py")
PYTEST = ("-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", "-m", "not integration")
TIMEOUT = 600.0  # seconds for one test run

DYN = "quad_fmu/dynamics.py"
ROTOR = "quad_fmu/rotor_map.py"
LM = "quad_fmu/linear_models.py"


@dataclass(frozen=True)
class Mutation:
    """A named mistake: replacements (file, old, new, expected count of old) made together."""

    name: str
    replacements: tuple[tuple[str, str, str, int], ...]


@dataclass(frozen=True)
class Result:
    """The outcome of one run: status is "killed", "SURVIVED" or "ERROR"."""

    name: str
    status: str
    seconds: float
    output: str = ""

    @property
    def killed(self) -> bool:
        return self.status == "killed"


def mutation(name: str, *replacements: tuple[str, str, str, int]) -> Mutation:
    return Mutation(name, tuple(replacements))


# --- eq. 4: the rotor map M (u = M w^2) and its closed-form inverse --------------------

MAP = ("(b, b, b, b)", "(0.0, -bl, 0.0, bl)", "(-bl, 0.0, bl, 0.0)", "(d, -d, d, -d)")
INVERSE = ("(a, 0.0, -c, e)", "(a, -c, 0.0, -e)", "(a, 0.0, c, e)", "(a, c, 0.0, -e)")
COEFFICIENTS = "a, c, e = 0.25 / b, 0.5 / bl, 0.25 / d"


def _block(rows) -> str:
    return "".join(f"        {row},\n" for row in rows)


def _items(row: str) -> list[str]:
    return row[1:-1].split(", ")


def _tuple(items) -> str:
    return "(" + ", ".join(items) + ")"


def _negate(item: str) -> str:
    return item[1:] if item.startswith("-") else "-" + item


def map_and_inverse(name: str, map_rows, inverse_rows) -> Mutation:
    """M and its inverse replaced by these rows, consistently (the round trip still holds)."""
    return mutation(name, (ROTOR, _block(MAP), _block(map_rows), 1),
                    (ROTOR, _block(INVERSE), _block(inverse_rows), 1))


def _eq4_mutations() -> list[Mutation]:
    out = []
    # In the map alone: each sign, each pair of different entries of a row swapped.
    for row, text in zip(("u1", "u2", "u3", "u4"), MAP):
        items = _items(text)
        for k, item in enumerate(items):
            if item != "0.0":
                new = items.copy()
                new[k] = _negate(item)
                out.append(mutation(f"eq. 4 {row}: sign of w{k + 1}^2 (map)",
                                    (ROTOR, text, _tuple(new), 1)))
        for i in range(4):
            for j in range(i + 1, 4):
                if items[i] != items[j]:
                    new = items.copy()
                    new[i], new[j] = items[j], items[i]
                    out.append(mutation(f"eq. 4 {row}: rotors {i + 1} and {j + 1} swapped (map)",
                                        (ROTOR, text, _tuple(new), 1)))
    # In the inverse alone: each sign.
    for row, text in zip(("w1^2", "w2^2", "w3^2", "w4^2"), INVERSE):
        items = _items(text)
        for k, item in enumerate(items):
            if item != "0.0":
                new = items.copy()
                new[k] = _negate(item)
                out.append(mutation(f"eq. 4 inverse {row}: sign of its u{k + 1} term",
                                    (ROTOR, text, _tuple(new), 1)))
    out += [
        mutation("eq. 4 inverse: 1/(2b) for 1/(4b)",
                 (ROTOR, COEFFICIENTS, "a, c, e = 0.5 / b, 0.5 / bl, 0.25 / d", 1)),
        mutation("eq. 4 inverse: 1/(4bl) for 1/(2bl)",
                 (ROTOR, COEFFICIENTS, "a, c, e = 0.25 / b, 0.25 / bl, 0.25 / d", 1)),
        mutation("eq. 4 inverse: 1/(2d) for 1/(4d)",
                 (ROTOR, COEFFICIENTS, "a, c, e = 0.25 / b, 0.5 / bl, 0.5 / d", 1)),
        # Consistently in the map and its inverse.
        mutation("eq. 4 u1: d for b (map and inverse)",
                 (ROTOR, MAP[0], "(d, d, d, d)", 1),
                 (ROTOR, COEFFICIENTS, "a, c, e = 0.25 / d, 0.5 / bl, 0.25 / d", 1)),
        mutation("eq. 4 u4: b for d (map and inverse)",
                 (ROTOR, MAP[3], "(b, -b, b, -b)", 1),
                 (ROTOR, COEFFICIENTS, "a, c, e = 0.25 / b, 0.5 / bl, 0.25 / b", 1)),
        mutation("eq. 4 u2, u3: arm l dropped (map and inverse)",
                 (ROTOR, "b, bl, d = p.b, p.b * p.l, p.d", "b, bl, d = p.b, p.b, p.d", 1)),
        map_and_inverse("eq. 4 u2: rotors 2 and 4 swapped (map and inverse)",
                        (MAP[0], "(0.0, bl, 0.0, -bl)", MAP[2], MAP[3]),
                        (INVERSE[0], "(a, c, 0.0, -e)", INVERSE[2], "(a, -c, 0.0, -e)")),
        map_and_inverse("eq. 4 u3: rotors 1 and 3 swapped (map and inverse)",
                        (MAP[0], MAP[1], "(bl, 0.0, -bl, 0.0)", MAP[3]),
                        ("(a, 0.0, c, e)", INVERSE[1], "(a, 0.0, -c, e)", INVERSE[3])),
        map_and_inverse("eq. 4 u4: spin directions reversed (map and inverse)",
                        (MAP[0], MAP[1], MAP[2], "(-d, d, -d, d)"),
                        ("(a, 0.0, -c, -e)", "(a, -c, 0.0, e)", "(a, 0.0, c, -e)",
                         "(a, c, 0.0, e)")),
        map_and_inverse("eq. 4 u2 and u3 rows swapped (map and inverse)",
                        (MAP[0], MAP[2], MAP[1], MAP[3]),
                        ("(a, -c, 0.0, e)", "(a, 0.0, -c, -e)", "(a, c, 0.0, e)",
                         "(a, 0.0, c, -e)")),
        # Clipping to [0, w_max] in rotor_speeds_from_u.
        mutation("rotor speeds: w^2 not clipped at 0 (reflected)",
                 (ROTOR, "math.sqrt(min(max(v, 0.0), hi))", "math.sqrt(min(abs(v), hi))", 1)),
        mutation("rotor speeds: clipped at w_max instead of w_max^2",
                 (ROTOR, "top = np.square(w_max) *", "top = w_max *", 1)),
        mutation("rotor speeds: saturation only if all rotors clip",
                 (ROTOR, "saturated = not all(", "saturated = not any(", 1)),
        mutation("rotor speeds: a tolerance far beyond rounding",
                 (ROTOR, "ENVELOPE_TOLERANCE = 1e-9", "ENVELOPE_TOLERANCE = 1e-2", 1)),
        mutation("rotor speeds: w_max argument ignored",
                 (ROTOR, "w_max = p.max_rotor_speed if w_max is None else w_max", "w_max = p.max_rotor_speed", 1)),
    ]
    return out


# --- eq. 5: f and the linear models -----------------------------------------------------

AX = "ax = a * (cph * sth * cps + sph * sps)"
AY = "ay = a * (cph * sth * sps - sph * cps)"
AZ = "az = a * cph * cth - p.g"
B_X = "B[S.x_dot, 0] = (cph * sth * cps + sph * sps) / p.m"   # bl1 and bl2
B_Y = "B[S.y_dot, 0] = (cph * sth * sps - sph * cps) / p.m"   # bl1 and bl2
B_Z = "B[S.z_dot, 0] = cph * cth / p.m"                        # bl1, bl2, sdc

# The rotational rows of f: (ratio text, the inertias (i, j, k) of (Ii - Ij)/Ik,
# the rates, the torque over its inertia, the consistent text in linear_models.py).
GYRO = {
    "phi": ("(p.Iy - p.Iz) / p.Ix", ("Iy", "Iz", "Ix"), "thd * psid", "u2 / p.Ix",
            "B[S.phi_dot, 1] = 1.0 / p.Ix"),
    "theta": ("(p.Iz - p.Ix) / p.Iy", ("Iz", "Ix", "Iy"), "phid * psid", "u3 / p.Iy",
              "B[S.theta_dot, 2] = 1.0 / p.Iy"),
    "psi": ("(p.Ix - p.Iy) / p.Iz", ("Ix", "Iy", "Iz"), "phid * thd", "u4 / p.Iz",
            "B[S.psi_dot, 3] = 1.0 / p.Iz"),
}
WRONG_RATES = {"phi": "phid * psid", "theta": "thd * psid", "psi": "thd * psid"}


def _ratio(i: str, j: str, k: str) -> str:
    return f"(p.{i} - p.{j}) / p.{k}"


def _gyro_mutations() -> list[Mutation]:
    out = []
    for row, (ratio, (i, j, k), rates, torque, b_entry) in GYRO.items():
        line = f"{ratio} * {rates} + {torque}"    # the row of f, unique in dynamics.py
        wrong = {
            "sign": _ratio(j, i, k),
            f"{k} and {i} swapped": _ratio(k, j, i),
            f"{k} and {j} swapped": _ratio(i, k, j),
            f"over {i}": _ratio(i, j, i),
            f"over {j}": _ratio(i, j, j),
        }
        for what, new in wrong.items():
            out.append(mutation(f"eq. 5 {row} gyroscopic: {what} (f)",
                                (DYN, line, line.replace(ratio, new), 1)))
        for what in ("sign", f"{k} and {i} swapped", f"{k} and {j} swapped"):
            # f, bl1 (k_...), bl2 and sdc all spell the ratio the same way.
            out.append(mutation(f"eq. 5 {row} gyroscopic: {what} (f, bl1, bl2, sdc)",
                                (DYN, ratio, wrong[what], 1), (LM, ratio, wrong[what], 3)))
        out.append(mutation(f"eq. 5 {row} gyroscopic: {WRONG_RATES[row]} for {rates} (f)",
                            (DYN, line, line.replace(rates, WRONG_RATES[row]), 1)))
        torque_name, _ = torque.split(" / ")
        for other in sorted({"Ix", "Iy", "Iz"} - {k}):
            out.append(mutation(f"eq. 5 {row} row: {torque_name} over {other} (f)",
                                (DYN, torque, f"{torque_name} / p.{other}", 1)))
            out.append(mutation(f"eq. 5 {row} row: {torque_name} over {other} (f and models)",
                                (DYN, torque, f"{torque_name} / p.{other}", 1),
                                (LM, b_entry, b_entry.replace(f"p.{k}", f"p.{other}"), 1)))
        out.append(mutation(f"eq. 5 {row} row: sign of {torque_name} (f)",
                            (DYN, f"+ {torque}", f"- {torque}", 1)))
    out.append(mutation("eq. 5 roll and pitch torques swapped (f)",
                        (DYN, "+ u2 / p.Ix", "+ u3 / p.Ix", 1),
                        (DYN, "+ u3 / p.Iy", "+ u2 / p.Iy", 1)))
    return out


def _translation_mutations() -> list[Mutation]:
    out = [mutation(f"eq. 5 {name} (f)", (DYN, old, new, 1)) for name, old, new in (
        ("x row: sign of sin phi sin psi", AX, "ax = a * (cph * sth * cps - sph * sps)"),
        ("x row: cos for sin theta", AX, "ax = a * (cph * cth * cps + sph * sps)"),
        ("x row: sin for cos phi", AX, "ax = a * (sph * sth * cps + sph * sps)"),
        ("x row: sin for cos psi", AX, "ax = a * (cph * sth * sps + sph * sps)"),
        ("x row: cos for sin phi", AX, "ax = a * (cph * sth * cps + cph * sps)"),
        ("x row: cos for sin psi", AX, "ax = a * (cph * sth * cps + sph * cps)"),
        ("x row: phi and theta swapped", AX, "ax = a * (cth * sph * cps + sth * sps)"),
        ("y row: sign of sin phi cos psi", AY, "ay = a * (cph * sth * sps + sph * cps)"),
        ("y row: cos for sin theta", AY, "ay = a * (cph * cth * sps - sph * cps)"),
        ("y row: sin for cos phi", AY, "ay = a * (sph * sth * sps - sph * cps)"),
        ("y row: cos for sin psi", AY, "ay = a * (cph * sth * cps - sph * cps)"),
        ("y row: cos for sin phi", AY, "ay = a * (cph * sth * sps - cph * cps)"),
        ("y row: sin for cos psi", AY, "ay = a * (cph * sth * sps - sph * sps)"),
        ("y row: phi and theta swapped", AY, "ay = a * (cth * sph * sps - sth * cps)"),
        ("z row: sin for cos phi", AZ, "az = a * sph * cth - p.g"),
        ("z row: sin for cos theta", AZ, "az = a * cph * sth - p.g"),
        ("z row: g dropped", AZ, "az = a * cph * cth"),
        ("z row: sign of g", AZ, "az = a * cph * cth + p.g"),
        ("z row: u1/m dropped", AZ, "az = cph * cth - p.g"),
        ("thrust: m dropped", "a = u1 / p.m", "a = u1"),
        ("thrust: u1 m for u1/m", "a = u1 / p.m", "a = u1 * p.m"),
        ("force: Fy on the x row", "ax += fx / p.m", "ax += fy / p.m"),
        ("force: sign of Fz", "az += fz / p.m", "az -= fz / p.m"),
        ("force: Fx not over m", "ax += fx / p.m", "ax += fx"),
        ("force: Fz not over m", "az += fz / p.m", "az += fz"),
        ("x integrator row: y_dot", "xd, ax,", "yd, ax,"),
        ("z integrator row: sign", "zd, az,", "-zd, az,"),
        ("phi integrator row: theta_dot", "phid, (p.Iy", "thd, (p.Iy"),
        ("psi integrator row: phi_dot", "psid, (p.Ix", "phid, (p.Ix"),
    )]
    out += [
        mutation("eq. 5 psi sign in x and y rows (f)",
                 (DYN, AX, "ax = a * (cph * sth * cps - sph * sps)", 1),
                 (DYN, AY, "ay = a * (-cph * sth * sps - sph * cps)", 1)),
        mutation("eq. 5 x and y rows swapped (f)",
                 (DYN, AX, "ax = a * (cph * sth * sps - sph * cps)", 1),
                 (DYN, AY, "ay = a * (cph * sth * cps + sph * sps)", 1)),
        # Consistently in f and the models.
        mutation("eq. 5 x row: sign of sin phi sin psi (f, bl1, bl2, sdc)",
                 (DYN, AX, "ax = a * (cph * sth * cps - sph * sps)", 1),
                 (LM, B_X, "B[S.x_dot, 0] = (cph * sth * cps - sph * sps) / p.m", 2),
                 (LM, "a * (-sph * sth * cps + cph * sps)", "a * (-sph * sth * cps - cph * sps)", 1),
                 (LM, "a * (-cph * sth * sps + sph * cps)", "a * (-cph * sth * sps - sph * cps)", 1),
                 (LM, "A[S.x_dot, S.phi] = a * sps * s_phi", "A[S.x_dot, S.phi] = -a * sps * s_phi", 1)),
        mutation("eq. 5 y row: sign of sin phi cos psi (f, bl1, bl2, sdc)",
                 (DYN, AY, "ay = a * (cph * sth * sps + sph * cps)", 1),
                 (LM, B_Y, "B[S.y_dot, 0] = (cph * sth * sps + sph * cps) / p.m", 2),
                 (LM, "a * (-sph * sth * sps - cph * cps)", "a * (-sph * sth * sps + cph * cps)", 1),
                 (LM, "a * (cph * sth * cps + sph * sps)", "a * (cph * sth * cps - sph * sps)", 1),
                 (LM, "A[S.y_dot, S.phi] = -a * cps * s_phi", "A[S.y_dot, S.phi] = a * cps * s_phi", 1)),
        mutation("eq. 5 x and y rows: cos for sin theta (f, bl1 B, bl2 B)",
                 (DYN, AX, "ax = a * (cph * cth * cps + sph * sps)", 1),
                 (DYN, AY, "ay = a * (cph * cth * sps - sph * cps)", 1),
                 (LM, B_X, "B[S.x_dot, 0] = (cph * cth * cps + sph * sps) / p.m", 2),
                 (LM, B_Y, "B[S.y_dot, 0] = (cph * cth * sps - sph * cps) / p.m", 2)),
        mutation("eq. 5 z row: sin for cos phi (f, bl1, bl2, sdc)",
                 (DYN, AZ, "az = a * sph * cth - p.g", 1),
                 (LM, B_Z, "B[S.z_dot, 0] = sph * cth / p.m", 3),
                 (LM, "A[S.z_dot, S.phi] = -a * sph * cth", "A[S.z_dot, S.phi] = a * cph * cth", 1),
                 (LM, "A[S.z_dot, S.theta] = -a * cph * sth", "A[S.z_dot, S.theta] = -a * sph * sth", 1)),
        mutation("eq. 5 thrust: m dropped (f, bl1, bl2, sdc)",
                 (DYN, "a = u1 / p.m", "a = u1", 1), (LM, " / p.m", "", 9)),
        mutation("eq. 5 z row: g dropped (f, bl2, sdc)",
                 (DYN, AZ, "az = a * cph * cth", 1),
                 (LM, "e[S.z_dot] = -p.g", "e[S.z_dot] = 0.0", 1)),
        mutation("eq. 5 z row: sign of g (f, bl2, sdc)",
                 (DYN, AZ, "az = a * cph * cth + p.g", 1),
                 (LM, "e[S.z_dot] = -p.g", "e[S.z_dot] = p.g", 1)),
    ]
    return out


def _model_mutations() -> list[Mutation]:
    """Mistakes in one linear model alone (f is right)."""
    bl2_gyro = "A, B = _base(p)\n    A[S.phi_dot, S.theta_dot] = (p.Iy - p.Iz) / p.Ix * x[S.psi_dot]"
    sdc_gyro = "s_phi\n    A[S.phi_dot, S.theta_dot] = (p.Iy - p.Iz) / p.Ix * x[S.psi_dot]"
    return [mutation(f"model {name}", (LM, old, new, count)) for name, old, new, count in (
        ("bl1: sign of cos phi sin psi in d x_ddot/d phi",
         "a * (-sph * sth * cps + cph * sps)", "a * (-sph * sth * cps - cph * sps)", 1),
        ("bl1: sin for cos psi in d x_ddot/d theta",
         "A[S.x_dot, S.theta] = a * cph * cth * cps", "A[S.x_dot, S.theta] = a * cph * cth * sps", 1),
        ("bl1: sign of d y_ddot/d theta",
         "A[S.y_dot, S.theta] = a * cph * cth * sps", "A[S.y_dot, S.theta] = -a * cph * cth * sps", 1),
        ("bl1: sign of d z_ddot/d phi",
         "A[S.z_dot, S.phi] = -a * sph * cth", "A[S.z_dot, S.phi] = a * sph * cth", 1),
        ("bl1: d z_ddot/d theta missing",
         "A[S.z_dot, S.theta] = -a * cph * sth", "A[S.z_dot, S.theta] = 0.0", 1),
        ("bl1: d theta_ddot/d phi_dot uses phi_dot",
         "A[S.theta_dot, S.phi_dot] = k_th * x[S.psi_dot]",
         "A[S.theta_dot, S.phi_dot] = k_th * x[S.phi_dot]", 1),
        ("bl1: d psi_ddot/d theta_dot missing",
         "A[S.psi_dot, S.theta_dot] = k_psi * x[S.phi_dot]", "A[S.psi_dot, S.theta_dot] = 0.0", 1),
        ("bl1: k_psi over Ix", "k_psi = (p.Ix - p.Iy) / p.Iz", "k_psi = (p.Ix - p.Iy) / p.Ix", 1),
        ("bl1, bl2: sign of sin phi sin psi in B", B_X,
         "B[S.x_dot, 0] = (cph * sth * cps - sph * sps) / p.m", 2),
        ("bl2: phi gyroscopic entry times phi_dot", bl2_gyro,
         bl2_gyro.replace("x[S.psi_dot]", "x[S.phi_dot]"), 1),
        ("sdc: phi gyroscopic sign", sdc_gyro, sdc_gyro.replace("(p.Iy - p.Iz)", "(p.Iz - p.Iy)"), 1),
        ("sdc: sinc(phi) for sinc(theta)", "a * cph * cps * s_th", "a * cph * cps * s_phi", 1),
        ("sdc: sign of the y_dot/phi entry", "A[S.y_dot, S.phi] = -a * cps * s_phi",
         "A[S.y_dot, S.phi] = a * cps * s_phi", 1),
        ("sdc: z thrust direction sin theta", "x[S.theta_dot]\n    " + B_Z,
         "x[S.theta_dot]\n    B[S.z_dot, 0] = cph * sth / p.m", 1),
        ("all: pitch torque over Ix in B", "B[S.theta_dot, 2] = 1.0 / p.Iy",
         "B[S.theta_dot, 2] = 1.0 / p.Ix", 1),
        ("bl2, sdc: gravity dropped", "e[S.z_dot] = -p.g", "e[S.z_dot] = 0.0", 1),
    )]


MUTATIONS: list[Mutation] = (_eq4_mutations() + _gyro_mutations() + _translation_mutations()
                             + _model_mutations())


# --- running ------------------------------------------------------------------------

class MutationError(RuntimeError):
    """A mutation whose text is not found as often as expected."""


def mutate(texts: dict[str, str], m: Mutation) -> dict[str, str]:
    """The files' texts with m applied; raises MutationError if a count is off."""
    texts = dict(texts)
    for file, old, new, count in m.replacements:
        found = texts[file].count(old)
        if found != count:
            raise MutationError(
                f"mutation {m.name!r}: expected {count} occurrence(s) of {old!r} in {file}, "
                f"found {found}")
        texts[file] = texts[file].replace(old, new)
    return texts


def check(root: Path, mutations: list[Mutation]) -> None:
    """Apply every mutation in memory; raise MutationError on the first count that is off."""
    names = [m.name for m in mutations]
    duplicates = sorted({n for n in names if names.count(n) > 1})
    if duplicates:
        raise MutationError(f"duplicate mutation names: {duplicates}")
    files = {file for m in mutations for file, *_ in m.replacements}
    texts = {file: (root / file).read_text() for file in files}
    for m in mutations:
        mutate(texts, m)


def _copy(root: Path, dest: Path) -> None:
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".hypothesis", ".pytest_cache")
    for name in COPIED:
        source = root / name
        if source.is_dir():
            shutil.copytree(source, dest / name, ignore=ignore)
        elif source.exists():
            shutil.copy2(source, dest / name)


def _env(tree: Path) -> dict[str, str]:
    env = dict(os.environ)
    rest = env.get("PYTHONPATH")
    env["PYTHONPATH"] = str(tree) + (os.pathsep + rest if rest else "")
    return env


def _pytest(tree: Path, tests: tuple[str, ...]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, *PYTEST, *tests], cwd=tree, env=_env(tree),
                          capture_output=True, text=True, timeout=TIMEOUT)


def run_one(root: Path, m: Mutation | None, tests: tuple[str, ...] = TEST_FILES) -> Result:
    """Copy root to a temporary directory, apply m (None: unmutated) there, run the tests."""
    name = m.name if m is not None else "unmutated"
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="quad-fmu-mutant-") as tmp:
        tree = Path(tmp)
        _copy(root, tree)
        if m is not None:
            files = {file for file, *_ in m.replacements}
            texts = mutate({file: (tree / file).read_text() for file in files}, m)
            for file, text in texts.items():
                (tree / file).write_text(text)
        else:
            where = subprocess.run(
                [sys.executable, "-c", "import quad_fmu; print(quad_fmu.__file__)"],
                cwd=tree, env=_env(tree), capture_output=True, text=True, timeout=TIMEOUT)
            imported = Path(where.stdout.strip()).resolve()
            if where.returncode != 0 or tree.resolve() not in imported.parents:
                return Result(name, "ERROR", time.perf_counter() - start,
                              f"quad_fmu imported from {where.stdout.strip()!r}, not from "
                              f"{tree}\n{where.stderr}")
        try:
            proc = _pytest(tree, tests)
        except subprocess.TimeoutExpired:
            return Result(name, "ERROR", time.perf_counter() - start, "timed out")
    seconds = time.perf_counter() - start
    output = proc.stdout + proc.stderr
    if proc.returncode == 0:
        status = "SURVIVED" if m is not None else "passed"
    elif proc.returncode == 1:     # tests ran and failed
        status = "killed" if m is not None else "FAILED"
    else:                          # collection error, usage error, ...: not a fair kill
        status = "ERROR"
    return Result(name, status, seconds, output)


def run(root: Path = ROOT, jobs: int = 2, mutations: list[Mutation] | None = None,
        tests: tuple[str, ...] = TEST_FILES) -> list[Result]:
    """Run every mutation (after the checks and the unmutated run) and return the results.

    ``tests`` are the test files run, relative to root (both by default).

    Raises
    ------
    MutationError
        If a mutation's text is not found as often as expected.
    RuntimeError
        If the unmutated copy does not pass, or imports quad_fmu from elsewhere.
    """
    root = Path(root).resolve()
    mutations = MUTATIONS if mutations is None else mutations
    check(root, mutations)
    baseline = run_one(root, None, tests)
    if baseline.status != "passed":
        raise RuntimeError(f"the unmutated copy did not pass ({baseline.status}):\n"
                           f"{baseline.output}")
    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        return list(pool.map(lambda m: run_one(root, m, tests), mutations))


def table(results: list[Result]) -> str:
    width = max([len("mutation")] + [len(r.name) for r in results])
    lines = [f"{'mutation':<{width}}  {'result':<8}  seconds", "-" * (width + 19)]
    lines += [f"{r.name:<{width}}  {r.status:<8}  {r.seconds:7.1f}" for r in results]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-j", "--jobs", type=int, default=2, help="parallel test runs (2)")
    parser.add_argument("-k", dest="select", default="",
                        help="only the mutations whose name contains this text")
    parser.add_argument("--tests", nargs="+", default=list(TEST_FILES), metavar="FILE",
                        help="test files to run (default: %(default)s)")
    parser.add_argument("--list", action="store_true", help="list the mutations and exit")
    args = parser.parse_args(argv)
    selected = [m for m in MUTATIONS if args.select.lower() in m.name.lower()]
    if args.list:
        print("\n".join(m.name for m in selected))
        return 0
    start = time.perf_counter()
    try:
        results = run(ROOT, args.jobs, selected, tuple(args.tests))
    except (MutationError, RuntimeError) as error:
        print(f"error: {error}", file=sys.stderr)
        return 1
    print(table(results))
    bad = [r for r in results if not r.killed]
    print(f"\n{len(results) - len(bad)} of {len(results)} mutations killed "
          f"in {time.perf_counter() - start:.0f} s ({args.jobs} processes)")
    for r in bad:
        print(f"\n--- {r.name}: {r.status}\n{r.output[-3000:]}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
