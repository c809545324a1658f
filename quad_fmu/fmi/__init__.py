"""The FMI layer of quad-fmu: the two FMUs, their build, the FMPy master and the CLI.

Everything that knows FMI lives here, on top of the library (``quad_fmu``, which
needs only numpy and scipy). It needs the ``fmi`` extra (fmpy, pythonfmu 0.7.0,
tqdm; ``pip install 'quad-fmu[fmi]'``), and matplotlib (the ``plot`` extra) for
the CLI's figures. Modules, by job:

- :mod:`.slaves` (the ``fmu_src/`` folder of the source tree): the pythonfmu
  slaves and :mod:`.slaves.variables`, the one table of every FMU variable;
- :mod:`.bundle`: which code goes into an FMU, with its imports renamed;
- :mod:`.describe`: the slave's own account of itself, from the bundled code;
- :mod:`.model_description`: the generator of ``modelDescription.xml``;
- :mod:`.documentation`: ``documentation/index.html``;
- :mod:`.build`: the .fmu archives, and whether they are stale;
- :mod:`.instance`: one FMPy instance of an FMU (load, parameters, fast access);
- :mod:`.master`: the co-simulation master over the library's closed loop;
- :mod:`.ssp`: SSP 1.0 packages (reader, writer, the closed loop as a system);
- :mod:`.system`: a fixed-step master for a system of N FMUs read from an SSP;
- :mod:`.cli`: the ``quad-fmu`` command.
"""
