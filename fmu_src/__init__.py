"""The pythonfmu slaves of QuadrotorPlant.fmu and RHCController.fmu, and what they share.

Installed as ``quad_fmu.fmi.slaves``. The host imports only :mod:`.variables`
(the one table of every FMU variable, which the model description, the
documentation, the master and the README's tables are made from); the slave
modules themselves run inside the FMUs, bundled by :mod:`quad_fmu.fmi.bundle`
with the library code they import, and are not imported by the host.

- ``variables.py``: every variable of both FMUs, as data, and the mapping
  between parameter values and the library's objects;
- ``slave_base.py``: the generic slave (values, initialization, steps, state);
- ``pythonfmu_workarounds.py``: the fixes for pythonfmu 0.7.0's runtime defects;
- ``quadrotor_plant.py``, ``rhc_controller.py``: the two thin slaves.
"""
