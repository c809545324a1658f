"""Integration tier: repetition and determinism through the two FMUs, and the
reliability bench run headless.

- loading, running and freeing the FMUs many times in one process leaves no
  extracted folder behind and the host's ``sys.path`` as it was;
- the same noisy scenario twice gives the same result, bit for bit;
- saving both FMUs' states mid-run and restoring them reproduces the closed
  loop from there, bit for bit.
"""
from __future__ import annotations

import sys
import tempfile

import numpy as np
import pytest
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi2 import (FMU2Slave, fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                       fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)

from quad_fmu.cosim import CoSimulation, controller_parameters, plant_parameters
from quad_fmu.names import FORCE_NAMES, INPUT_NAMES, REFERENCE_NAMES, STATE_NAMES
from quad_fmu.scenarios import scenario, with_fault

pytestmark = pytest.mark.integration


def test_load_run_free_cycles_leave_no_folders_and_sys_path_as_it_was(built_fmus, tmp_path,
                                                                        monkeypatch):
    """20 times: load both FMUs, run, reset and run again, free. FMPy extracts into
    the temporary folder; here that is a folder of this test's own."""
    own_tmp = tmp_path / "tmp"
    own_tmp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(own_tmp))
    sc = scenario("hover").with_overrides(stop=0.2)
    extracted = []

    def cycle():
        with CoSimulation(built_fmus["plant"], built_fmus["controller"]) as cs:
            extracted.extend([str(cs.plant.unzipdir), str(cs.controller.unzipdir)])
            first = cs.run(sc)
            again = cs.run(sc)                   # reset and re-initialization
        assert not first.stopped_early and first.result.tobytes() == again.result.tobytes()

    path_before = list(sys.path)
    cycle()
    # The first load in a process may import the bundled package and cache a
    # finder for its folder, once; none may be added after that.
    finders = set(sys.path_importer_cache)
    for _ in range(19):
        cycle()
    assert all(d.startswith(str(own_tmp)) for d in extracted), extracted[:2]
    assert len(set(extracted)) == 40
    left = sorted(p.name for p in own_tmp.iterdir())
    assert not left, f"left in the temporary folder: {left}"
    assert sys.path == path_before, \
        f"sys.path changed: {len(sys.path) - len(path_before)} more entries, " \
        f"e.g. {[p for p in sys.path if p not in path_before][:2]}"
    added = sorted(set(sys.path_importer_cache) - finders)
    assert not added, f"import finders cached for the extracted folders: {added[:3]}"
