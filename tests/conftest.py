"""Shared fixtures."""
import pytest


@pytest.fixture(scope="session")
def built_fmus(tmp_path_factory):
    """Both FMUs, built once per session into a temporary folder.

    Returns ``{"plant": Path(.../QuadrotorPlant.fmu), "controller": Path(.../RHCController.fmu)}``.
    """
    from quad_fmu.fmi.build import build_fmus

    return build_fmus(tmp_path_factory.mktemp("fmus"))
