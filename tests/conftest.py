"""Shared fixtures."""
import pytest


@pytest.fixture(scope="session")
def build_dir(tmp_path_factory):
    """A build folder for the session's FMUs (``quad-fmu build --out`` layout)."""
    return tmp_path_factory.mktemp("build")


@pytest.fixture(scope="session")
def built_fmus(build_dir):
    """The pythonfmu FMUs, built once per session into ``build_dir``.

    Returns ``{"plant": Path(.../QuadrotorPlant.fmu), "controller": Path(.../RHCController.fmu)}``.
    """
    from quad_fmu.fmi.build import build

    return build(build_dir, "python")


@pytest.fixture(scope="session")
def native_fmus(build_dir):
    """The native (C) FMUs, built once per session into ``build_dir/native``."""
    from quad_fmu.fmi.build import build

    return build(build_dir, "native")


@pytest.fixture(params=["pythonfmu", "native"])
def either_fmus(request):
    """The pythonfmu FMUs, then the native ones: a test of the FMI behaviour both kinds
    must have (the same variables, so a host configured for one runs the other)."""
    return request.getfixturevalue("built_fmus" if request.param == "pythonfmu"
                                   else "native_fmus")
