"""The tuned weights computed inside the controller FMU (its parameter ``tuned_weights``).

Unit tier: the C twin ``qf_tuned_weights`` (fmu_src/native/model.c, through the ctypes
harness of tests/fmi/test_native.py) against :func:`quad_fmu.weights.tuned_weights` on every
preset and on random vehicles and designs, its refusals against the library's, and a
copy of it with the pitch chain's input weight over Ix instead of Iy caught by the
preset comparison; the FMU parameters of a tuned scenario (the master), the pythonfmu
slave's controller built from them, and docs/using-the-fmus.md's parameter set of the
bench's ``RHC tuned``.

Integration tier: both kinds of controller FMU, given ``tuned_weights`` true and none of
the tuned numbers, fly the library's closed loop on every preset, and refuse an
impossible design in fmi2ExitInitializationMode with a message naming the parameter.
"""
import ctypes
import math
import re
from pathlib import Path

import numpy as np
import pytest

from quad_fmu.errors import ParameterError
from quad_fmu.fmi.master import scenario_controller_parameters
from quad_fmu.fmi.slaves import variables as V
from quad_fmu.names import INPUT_NAMES, STATE_NAMES
from quad_fmu.params import PRESETS, VCCA2015, VehicleParams
from quad_fmu.scenarios import SCENARIOS, VARIANTS, with_variant
from quad_fmu.weights import TUNED_TARGETS, tuned_weights

from test_native import D, Vehicle, lib, vehicle  # noqa: F401  (lib: the harness fixture)

USING_THE_FMUS = (Path(__file__).resolve().parents[2] / "docs"
                  / "using-the-fmus.md").read_text()
#: The design parameters in the order of the C's QF_W_XY .. QF_YAW_LENGTH.
TARGET_NAMES = tuple(TUNED_TARGETS)
#: How close the C's weights must be to the library's (relative).
WEIGHT_RTOL = 1e-12
#: How close a closed loop through the FMUs must be to the library's run.
TRAJECTORY_TOL = 1e-9


def c_tuned_weights(lib, params: VehicleParams, targets: dict, rotor_limits: bool = False):
    """qf_tuned_weights: (return code, q (12,), r (4,), message)."""
    fn = lib.qf_tuned_weights
    fn.argtypes = [ctypes.POINTER(Vehicle), D, ctypes.c_int, D, D, ctypes.c_char_p,
                   ctypes.c_size_t]
    t = np.array([float(targets.get(n, TUNED_TARGETS[n])) for n in TARGET_NAMES])
    q, r = np.full(12, np.nan), np.full(4, np.nan)
    msg = ctypes.create_string_buffer(512)
    p = vehicle(params)
    rc = fn(ctypes.byref(p), t.ctypes.data_as(D), int(rotor_limits), q.ctypes.data_as(D),
            r.ctypes.data_as(D), msg, len(msg))
    return rc, q, r, msg.value.decode()


def relative_gap(lib, params: VehicleParams, targets: dict, rotor_limits: bool = False) -> float:
    """Largest |C - library| / |library| over q and r (both must succeed)."""
    py = tuned_weights(params, rotor_limits=rotor_limits, **targets)
    rc, q, r, msg = c_tuned_weights(lib, params, targets, rotor_limits)
    assert rc == 0, msg
    ref, got = np.concatenate([py.q, py.r]), np.concatenate([q, r])
    return float(np.max(np.abs(got - ref) / np.abs(ref)))


def _shape(message: str) -> str:
    """A message with its numbers blanked (Python's repr and C's %.17g write them apart)."""
    return re.sub(r"-?(?:nan|inf|\d[\d.]*(?:e[+-]?\d+)?)", "#", message)


# --- the C function against the library -------------------------------------------------------

@pytest.mark.parametrize("rotor_limits", [False, True])
@pytest.mark.parametrize("name", list(PRESETS))
def test_native_tuned_weights_are_the_librarys_on_every_preset(lib, name, rotor_limits):
    gap = relative_gap(lib, PRESETS[name], {}, rotor_limits)
    assert gap <= WEIGHT_RTOL, f"{name}: q, r {gap:.2e} apart (relative) from the library's"


def test_native_torque_authority_bound_is_the_librarys_on_random_rotor_limits(lib):
    """With rotor limits the design's pairs are held within the torque authority: random
    vehicles, random w_max from just above hover to 4 x hover (both sides of delta's
    min(w_max^2 - w_h^2, w_h^2)) and random authority angles: on some the bound binds."""
    rng = np.random.default_rng(30)
    bound = 0
    for _ in range(300):
        params = _random_vehicle(rng)
        params = params.replace(w_max=params.hover_speed * rng.uniform(1.05, 4.0))
        design = {"authority_angle": 10.0 ** rng.uniform(-2.0, 0.0)}
        gap = relative_gap(lib, params, design, rotor_limits=True)
        assert gap <= WEIGHT_RTOL, (params, design, gap)
        bound += not np.allclose(tuned_weights(params, rotor_limits=True, **design).q,
                                 tuned_weights(params, **design).q)
    assert 30 < bound < 270, f"the bound acted on {bound} of 300 vehicles: not both cases"


def _random_vehicle(rng) -> VehicleParams:
    m = 10.0 ** rng.uniform(-2.0, 1.0)                       # 10 g .. 10 kg
    gyration = 10.0 ** rng.uniform(-2.0, 0.0, size=3)        # 1 cm .. 1 m
    Ix, Iy, Iz = (m * gyration ** 2).tolist()
    return VCCA2015.replace(m=m, Ix=Ix, Iy=Iy, Iz=Iz, g=rng.uniform(1.0, 25.0), w_max=None)


def _random_design(rng) -> dict:
    return {"w_xy": 10.0 ** rng.uniform(-0.5, 1.0), "zeta_xy": rng.uniform(0.6, 2.0),
            "attitude_ratio": rng.uniform(1.0, 5.0), "w_z": 10.0 ** rng.uniform(-0.5, 1.3),
            "zeta_z": rng.uniform(0.6, 2.0), "w_psi": 10.0 ** rng.uniform(-0.5, 1.3),
            "zeta_psi": rng.uniform(0.6, 2.0), "tilt_length": 10.0 ** rng.uniform(-1.0, 1.0),
            "yaw_length": 10.0 ** rng.uniform(-1.5, 0.5)}


def test_native_tuned_weights_are_the_librarys_on_random_vehicles_and_designs(lib):
    """500 random vehicles (10 g to 10 kg, radii of gyration 1 cm to 1 m, g 1 to 25 m/s2)
    with random designs (dampings from 0.6: some below 1/sqrt(2), which both refuse with
    the same message), and each of those vehicles with the default design."""
    rng = np.random.default_rng(2015)
    worst, refused = 0.0, 0
    for _ in range(500):
        params, design = _random_vehicle(rng), _random_design(rng)
        worst = max(worst, relative_gap(lib, params, {}))
        try:
            tuned_weights(params, **design)
        except ParameterError as exc:
            refused += 1
            rc, _, _, msg = c_tuned_weights(lib, params, design)
            assert rc == -1 and _shape(msg) == _shape(str(exc)), (design, msg, str(exc))
            continue
        worst = max(worst, relative_gap(lib, params, design))
    assert worst <= WEIGHT_RTOL, f"q, r {worst:.2e} apart (relative) from the library's"
    assert 50 < refused < 400, f"{refused} of 500 designs refused: not both cases tested"


@pytest.mark.parametrize("name", TARGET_NAMES)
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan, math.inf, -math.inf])
def test_native_tuned_weights_refuse_a_bad_design_value_as_the_library(lib, name, value):
    with pytest.raises(ParameterError) as info:
        tuned_weights(VCCA2015, **{name: value})
    assert name in str(info.value)
    rc, _, _, msg = c_tuned_weights(lib, VCCA2015, {name: value})
    assert rc == -1 and _shape(msg) == _shape(str(info.value)), (msg, str(info.value))


@pytest.mark.parametrize("name", ["zeta_xy", "zeta_z", "zeta_psi"])
@pytest.mark.parametrize("value", [0.5, 0.7, 0.707])
def test_native_tuned_weights_refuse_a_damping_too_low_as_the_library(lib, name, value):
    with pytest.raises(ParameterError, match=f"{name} = .* is too low") as info:
        tuned_weights(VCCA2015, **{name: value})
    rc, _, _, msg = c_tuned_weights(lib, VCCA2015, {name: value})
    assert rc == -1 and _shape(msg) == _shape(str(info.value)), (msg, str(info.value))


@pytest.mark.parametrize("name", ["tilt_length", "yaw_length"])
def test_native_tuned_weights_refuse_a_length_whose_square_overflows(lib, name):
    """Where the library's float ** 2 raises OverflowError, the C refuses with the message
    the slave gives for it (variables.tuned_diagonals)."""
    with pytest.raises(OverflowError):
        tuned_weights(VCCA2015, **{name: 1e200})
    rc, _, _, msg = c_tuned_weights(lib, VCCA2015, {name: 1e200})
    assert rc == -1 and msg == "tilt_length or yaw_length is so large that its square overflows"
    with pytest.raises(ParameterError, match=f"^tuned_weights: {msg}$"):
        V.build_controller(V.controller_parameters(tuned_weights=True, tuning={name: 1e200}))


def test_the_preset_comparison_catches_a_pitch_chain_weighted_by_ix(tmp_path):
    """model.c with the pitch input's weight over Ix instead of Iy (R_phys = G R_norm G
    with G = (1/m, 1/Ix, 1/Ix, 1/Iz)): the preset comparison fails on hummingbird
    (Ix != Iy) and passes where Ix = Iy, so it sees that mistake."""
    from quad_fmu.fmi.native import NATIVE_SOURCES, compile_shared

    source = (NATIVE_SOURCES / "model.c").read_text()
    right = "{1.0 / p->m, 1.0 / p->Ix, 1.0 / p->Iy, 1.0 / p->Iz}"
    assert source.count(right) == 1, "the line to mutate is not in model.c as expected"
    (tmp_path / "model.c").write_text(
        source.replace(right, "{1.0 / p->m, 1.0 / p->Ix, 1.0 / p->Ix, 1.0 / p->Iz}"))
    mutant = ctypes.CDLL(str(compile_shared(
        tmp_path / "libmutant.so", [NATIVE_SOURCES / "linalg.c", tmp_path / "model.c"],
        hidden=False)))
    gaps = {name: relative_gap(mutant, p, {}) for name, p in PRESETS.items()}
    assert gaps["hummingbird"] > WEIGHT_RTOL, gaps
    assert all(gaps[n] <= WEIGHT_RTOL for n, p in PRESETS.items() if p.Ix == p.Iy), gaps


# --- the FMU's parameters and the pythonfmu slave's controller ----------------------------------

def test_a_tuned_scenario_hands_the_fmu_the_switch_not_the_numbers():
    sc = with_variant(SCENARIOS["vcca2015-fig3"], "tuned")
    values = scenario_controller_parameters(sc)
    assert values["tuned_weights"] is True
    assert {n: values[n] for n in TARGET_NAMES} == TUNED_TARGETS
    assert [values[n] for n in V.Q_NAMES + V.R_NAMES] == [*sc.q, *sc.r]   # not the tuned
    q, r = sc.weight_diagonals
    assert not np.allclose(q, sc.q)
    paper = scenario_controller_parameters(SCENARIOS["rotor-limits-tuned"])
    assert paper["tuned_weights"] is False
    assert [paper[n] for n in V.R_NAMES] == [1.0, 1000.0, 1000.0, 1000.0]


@pytest.mark.parametrize("rotor_limits", [False, True])
@pytest.mark.parametrize("name", list(PRESETS))
def test_the_slaves_controller_with_tuned_weights_steps_as_the_scenarios(name, rotor_limits):
    """build_controller (the pythonfmu slave's) with tuned_weights true computes the
    scenario's weights from the vehicle parameters (and its rotor limits): the same
    control, bit for bit."""
    sc = with_variant(SCENARIOS["vcca2015-fig3"], "tuned").with_overrides(
        preset=name, rotor_limits=rotor_limits)
    a, b = V.build_controller(scenario_controller_parameters(sc)), sc.make_controller()
    np.testing.assert_array_equal(np.diag(a.Q), np.diag(b.Q))
    np.testing.assert_array_equal(np.diag(a.R), np.diag(b.R))
    x = np.zeros(12)
    x[[0, 4, 6]] = (0.2, -0.1, 0.05)
    for k in range(3):
        y_ref = sc.ref(k * sc.delta)
        np.testing.assert_array_equal(a.step(x, y_ref).u, b.step(x, y_ref).u)


def test_the_slaves_controller_refuses_an_impossible_design_naming_it():
    values = V.controller_parameters(tuned_weights=True, tuning={"zeta_xy": 0.5})
    with pytest.raises(ParameterError, match=r"^tuned_weights: zeta_xy = 0\.5 is too low"):
        V.build_controller(values)
    with pytest.raises(ParameterError, match=r"^tuned_weights: w_z must be positive"):
        V.build_controller({**values, "zeta_xy": 0.75, "w_z": 0.0})
    with pytest.raises(ParameterError, match=r"^tuned_weights: r1 comes out as inf"):
        V.build_controller({**values, "zeta_xy": 0.75, "m": 1e-160})
    # A damping so large that its chain's coefficients overflow (the library fails on
    # their poles; the C gives q6 = inf, refused alike).
    for name in ("zeta_z", "zeta_psi"):
        with pytest.raises(ParameterError, match=r"^tuned_weights: a weight comes out inf"):
            V.build_controller({**values, "zeta_xy": 0.75, name: 1.7976931348623157e308})
    with pytest.raises(ParameterError, match="unknown tuning parameters"):
        V.controller_parameters(tuning={"w_x": 1.0})
    # Off, the design is not used.
    off = V.build_controller({**values, "tuned_weights": False})
    np.testing.assert_array_equal(np.diag(off.Q), np.ones(12))


def test_readme_lists_the_parameters_of_the_benchs_rhc_tuned():
    """docs/using-the-fmus.md's paragraph "The bench's RHC tuned on your vehicle" sets
    exactly the controller parameters, other than the vehicle's, in which the tuned
    variant under rotor limits differs from the FMU's start values."""
    found = re.search(r"\*\*The bench's RHC tuned on your vehicle\.\*\*(.*?)\n\n", USING_THE_FMUS,
                      re.S)
    assert found, "docs/using-the-fmus.md has no paragraph on the bench's RHC tuned"
    listed = dict(re.findall(r"`(\w+) = ([^`]+)`", found.group(1)))
    sc = with_variant(SCENARIOS["vcca2015-fig3"], "tuned").with_overrides(rotor_limits=True)
    start = {v.name: v.start for v in V.CONTROLLER_VARIABLES if v.causality == "parameter"}
    vehicle_names = set(V.VEHICLE) | {"w_max"}
    expected = {k: ("true" if v else "false") if isinstance(v, bool) else f"{v:g}"
                for k, v in scenario_controller_parameters(sc).items()
                if k not in vehicle_names and v != start[k]}
    assert listed == expected
    assert set(VARIANTS["tuned"]) - {"weights", "step_rates"} <= set(listed)


# --- through the FMUs ---------------------------------------------------------------------------

def trajectory_gaps(res, ref) -> tuple[float, float]:
    """Largest state gap (relative to max(1, |state|)) and control gap (relative to the
    column's largest |u|)."""
    states = max(float(np.max(np.abs(res[s] - ref[s]) / np.maximum(1.0, np.abs(ref[s]))))
                 for s in STATE_NAMES)
    controls = max(float(np.max(np.abs(res[u] - ref[u])) / np.max(np.abs(ref[u])))
                   for u in INPUT_NAMES)
    return states, controls


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
def test_tuned_controller_fmu_flies_the_library_run_on_every_preset(request, kind):
    """fig3 with the tuned variant on each preset, 3 s, and on the paper's vehicle with
    rotor limits (where the design is held within its torque authority): the master
    gives the controller FMU tuned_weights true and q1 .. r4 = 1 (the tuned numbers only
    the FMU computes); every state within 1e-9 of the in-process run, the controls
    likewise (relative to their size), the statuses equal."""
    from quad_fmu.fmi.master import CoSimulation

    fmus = request.getfixturevalue("built_fmus" if kind == "pythonfmu" else "native_fmus")
    gaps = {}
    cases = [(name, False) for name in PRESETS] + [("vcca2015", True)]
    with CoSimulation(fmus["plant"], fmus["controller"]) as cs:
        for preset, limits in cases:
            name = preset + (" rotor limits" if limits else "")
            sc = with_variant(SCENARIOS["vcca2015-fig3"], "tuned").with_overrides(
                preset=preset, stop=3.0, rotor_limits=limits)
            res, ref = cs.run(sc).result, sc.simulate()
            assert len(res) == len(ref), name
            assert np.array_equal(res["status"], ref["status"]), name
            assert np.ptp(ref["x"]) > 0.4, name                   # the step is flown
            gaps[name] = trajectory_gaps(res, ref)
    print(f"{kind}: " + ", ".join(f"{n} states {s:.1e} controls {u:.1e}"
                                  for n, (s, u) in gaps.items()))
    assert all(max(g) <= TRAJECTORY_TOL for g in gaps.values()), gaps


@pytest.mark.integration
@pytest.mark.parametrize("kind", ["pythonfmu", "native"])
@pytest.mark.parametrize("name,value", [("zeta_xy", 0.5), ("w_z", 0.0), ("w_psi", math.nan)])
def test_an_impossible_design_fails_initialization_naming_the_parameter(request, kind, name,
                                                                        value):
    """With tuned_weights true: fmi2ExitInitializationMode refuses (native: fmi2Error;
    pythonfmu 0.7.0's runtime turns every refused initialization into fmi2Fatal) with
    a message naming the parameter; the instance then resets and initializes with the
    defaults. With tuned_weights false the design is not used and initialization works."""
    from fmpy.fmi1 import FMICallException

    from quad_fmu.fmi.instance import FmuInstance

    fmus = request.getfixturevalue("built_fmus" if kind == "pythonfmu" else "native_fmus")
    with FmuInstance(fmus["controller"], role="controller", keep_messages=None) as fmu:
        mark = fmu.logged
        with pytest.raises(FMICallException) as info:
            fmu.initialize(0.0, {"tuned_weights": True, name: value})
        assert info.value.function == "fmi2ExitInitializationMode"
        assert info.value.status == (3 if kind == "native" else 4)
        logged = fmu.messages_since(mark)
        assert re.search(rf"\b{name}\b", logged), logged
        fmu.initialize(0.0, {})
        fmu.step(0.0, 0.01)
        if not math.isnan(value):              # NaN is refused as any Real parameter's
            fmu.initialize(0.0, {"tuned_weights": False, name: value})
            fmu.step(0.0, 0.01)
