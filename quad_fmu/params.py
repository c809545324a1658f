"""Vehicle parameters of the quadrotor and its presets, with their sources
(docs/model-and-algorithm.md, "Vehicle presets")."""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from .errors import ParameterError

#: Default rotor-speed limit as a multiple of the hover rotor speed (the paper gives none).
W_MAX_HOVER_RATIO = 2.0


@dataclass(frozen=True)
class VehicleParams:
    """Physical constants of the quadrotor (paper eq. 4-5).

    Attributes
    ----------
    b : float
        Lift constant [N s^2]: a rotor at speed w lifts b w^2.
    l : float
        Distance from a rotor to the centre of mass [m].
    d : float
        Drag (yaw-torque) constant [N m s^2].
    m : float
        Mass [kg].
    g : float
        Gravitational acceleration [m/s^2].
    Ix, Iy, Iz : float
        Principal moments of inertia [kg m^2].
    w_max : float or None
        Largest rotor speed [rad/s], used only where rotor limits are switched on.
        ``None`` (the default) means ``W_MAX_HOVER_RATIO`` times the hover speed of
        these parameters, resolved where it is used (:attr:`max_rotor_speed`), so
        a copy with another mass or lift constant gets its own limit.

    Raises
    ------
    ParameterError
        If a value is not finite, if m, Ix, Iy, Iz, b, l, d or w_max is not
        positive, if b, b l, d, m or an inertia is so small or so large that its
        reciprocal is not finite, or if w_max does not exceed the hover rotor speed.
    """

    b: float
    l: float
    d: float
    m: float
    g: float
    Ix: float
    Iy: float
    Iz: float
    w_max: float | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "w_max" and value is None:
                continue
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise ParameterError(f"{f.name} must be a number, got {value!r}") from None
            if not math.isfinite(value):
                raise ParameterError(f"{f.name} must be finite, got {value!r}")
            if f.name != "g" and value <= 0.0:
                raise ParameterError(f"{f.name} must be positive, got {value!r}")
            object.__setattr__(self, f.name, value)
        # The rotor map (eq. 4) and the dynamics divide by these.
        for label, value in (("b", self.b), ("b * l", self.b * self.l), ("d", self.d),
                             ("m", self.m), ("Ix", self.Ix), ("Iy", self.Iy), ("Iz", self.Iz)):
            if not (math.isfinite(value) and value > 0.0 and math.isfinite(1.0 / value)):
                raise ParameterError(
                    f"{label} = {value!r} is out of range: it and its reciprocal must be "
                    f"positive and finite")
        # The gyroscopic coefficients of eq. 5.
        for label, value in (("(Iy - Iz) / Ix", (self.Iy - self.Iz) / self.Ix),
                             ("(Iz - Ix) / Iy", (self.Iz - self.Ix) / self.Iy),
                             ("(Ix - Iy) / Iz", (self.Ix - self.Iy) / self.Iz)):
            if not math.isfinite(value):
                raise ParameterError(f"{label} overflows (Ix = {self.Ix!r}, Iy = {self.Iy!r}, "
                                     f"Iz = {self.Iz!r}): the inertias are out of range")
        hover = self.hover_speed
        if not math.isfinite(hover):
            raise ParameterError(f"the hover rotor speed sqrt(m g / (4 b)) overflows "
                                 f"(m = {self.m!r}, g = {self.g!r}, b = {self.b!r})")
        if self.w_max is not None and self.w_max <= hover:
            raise ParameterError(
                f"w_max must exceed the hover rotor speed {hover:.6g} rad/s = sqrt(m g / (4 b)) "
                f"with m = {self.m!r}, g = {self.g!r}, b = {self.b!r}; got {self.w_max!r}")

    @property
    def hover_thrust(self) -> float:
        """Thrust that holds the vehicle level at rest, m g [N]."""
        return self.m * self.g

    @property
    def hover_speed(self) -> float:
        """Rotor speed at hover, sqrt(m g / (4 b)) [rad/s] (0 if g <= 0)."""
        return math.sqrt(max(self.m * self.g, 0.0) / (4.0 * self.b))

    @property
    def max_rotor_speed(self) -> float:
        """The rotor-speed limit [rad/s]: w_max, or W_MAX_HOVER_RATIO x hover if None
        (ParameterError naming g where there is no hover, g <= 0, to take it from)."""
        if self.w_max is not None:
            return self.w_max
        if self.g <= 0.0:
            raise ParameterError(f"g must be positive for the default rotor-speed limit "
                                 f"w_max = {W_MAX_HOVER_RATIO:g} x the hover speed "
                                 f"sqrt(m g / (4 b)), got g = {self.g!r}; give w_max")
        return W_MAX_HOVER_RATIO * self.hover_speed

    def replace(self, **changes: float) -> "VehicleParams":
        """A copy with some values changed (validated again)."""
        return replace(self, **changes)

    def as_dict(self) -> dict[str, float]:
        """The parameters by name, w_max resolved (:attr:`max_rotor_speed`)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values["w_max"] = self.max_rotor_speed
        return values


#: The paper's simulation (VCCA 2015, section 3).
VCCA2015 = VehicleParams(b=2.98e-6, l=0.3, d=1.14e-7, m=0.05, g=9.81, Ix=0.1, Iy=0.1, Iz=0.02)

#: Luukkonen, "Modelling and control of quadcopter", Aalto University, 2011.
LUUKKONEN2011 = VehicleParams(
    b=2.98e-6, l=0.225, d=1.14e-7, m=0.468, g=9.81, Ix=4.856e-3, Iy=4.856e-3, Iz=8.801e-3
)

#: Bitcraze Crazyflie 2.x: RotorPy's ``crazyflie_params`` (mass and inertia after
#: Förster, "System identification of the Crazyflie 2.0 nano quadrocopter", ETH
#: Zurich, 2015; lift from 14.5 g at 2500 rad/s).
CRAZYFLIE2 = VehicleParams(b=2.3e-8, l=0.043, d=7.8e-10, m=0.030, g=9.81,
                           Ix=1.43e-5, Iy=1.43e-5, Iz=2.89e-5, w_max=2500.0)

#: AscTec Hummingbird: RotorPy's ``hummingbird_params``.
HUMMINGBIRD = VehicleParams(b=5.57e-6, l=0.17, d=1.36e-7, m=0.5, g=9.81,
                            Ix=3.65e-3, Iy=3.68e-3, Iz=7.03e-3, w_max=1500.0)

PRESETS: dict[str, VehicleParams] = {"vcca2015": VCCA2015, "luukkonen2011": LUUKKONEN2011,
                                     "crazyflie2": CRAZYFLIE2, "hummingbird": HUMMINGBIRD}


@dataclass(frozen=True)
class Vehicle:
    """A preset with what the paper's model does not hold: its motors, frame and sources.

    Attributes
    ----------
    name : str
    params : VehicleParams
    tau_motor : float
        Motor time constant [s] (first-order lag of each rotor speed).
    real : bool
        A real quadrotor: flown with rotor limits at its w_max and its motor lag
        (the bench's cells and :func:`quad_fmu.scenarios.on_vehicle`). False for the
        paper's vehicle, which keeps the paper's unconstrained case.
    frame : {"+", "x"}
        The rotor layout of the vehicle itself. The paper's model (eq. 4) is the +
        layout: rotors on the body axes at distance l. An x vehicle is the same rigid
        body with its body x axis turned 45 degrees onto a rotor arm: with Ix = Iy the
        inertia tensor does not change under that turn (and the small Ix - Iy of a real
        frame leaves a product of inertia (Iy - Ix) / 2 that the paper's model omits),
        and l stays the centre-to-rotor distance. The torques u2, u3 are then about the
        turned axes.
    sources : str
        Where each value comes from.
    """

    name: str
    params: VehicleParams
    tau_motor: float
    real: bool
    frame: str
    sources: str


VEHICLES: dict[str, Vehicle] = {v.name: v for v in (
    Vehicle("vcca2015", VCCA2015, 0.0, False, "+",
            "the paper's simulation (VCCA 2015, section 3): b, l, d, m, g, Ix, Iy, Iz. "
            "No rotor limit or motor lag is given: w_max = 2 x hover is the project's "
            "default (W_MAX_HOVER_RATIO), no lag. Its inertia (radius of gyration 1.4 m "
            "at 50 g) is not a real vehicle's"),
    Vehicle("luukkonen2011", LUUKKONEN2011, 0.02, True, "+",
            "Luukkonen, 'Modelling and control of quadcopter', Aalto University, 2011: "
            "b (k), l, d (b there), m, Ix, Iy, Iz. The report gives no rotor limit or motor "
            "lag: w_max = 2 x hover (1241 rad/s) and tau_motor = 0.02 s are the project's "
            "assumptions for a 0.5 kg quadrotor's brushless motors"),
    Vehicle("crazyflie2", CRAZYFLIE2, 0.072, True, "x",
            "RotorPy (spencerfolk/rotorpy, rotorpy/vehicles/crazyflie_params.py): m, Ixx, "
            "Iyy, Izz after Förster 2015; k_eta = b, k_m = d, arm 0.043 m, "
            "rotor_speed_max 2500 rad/s, tau_m 0.072 s"),
    Vehicle("hummingbird", HUMMINGBIRD, 0.005, True, "x",
            "RotorPy (spencerfolk/rotorpy, rotorpy/vehicles/hummingbird_params.py): the AscTec "
            "Hummingbird's m, Ixx, Iyy, Izz, k_eta = b, k_m = d, arm 0.17 m, "
            "rotor_speed_max 1500 rad/s, tau_m 0.005 s (RotorPy places its rotors at 45 "
            "degrees: flown here as the + model with the body axes turned; the product "
            "of inertia this leaves is 1.5e-5 kg m^2, 0.4 % of Ixx)"),
)}
assert set(VEHICLES) == set(PRESETS)

#: Units of the parameters, in FMI unit syntax.
PARAMETER_UNITS: dict[str, str] = {
    "b": "N.s2", "l": "m", "d": "N.m.s2", "m": "kg", "g": "m/s2",
    "Ix": "kg.m2", "Iy": "kg.m2", "Iz": "kg.m2", "w_max": "rad/s",
}
PARAMETER_DESCRIPTIONS: dict[str, str] = {
    "b": "rotor lift constant",
    "l": "distance from a rotor to the centre of mass",
    "d": "rotor drag (yaw torque) constant",
    "m": "vehicle mass",
    "g": "gravitational acceleration",
    "Ix": "moment of inertia about the body x axis",
    "Iy": "moment of inertia about the body y axis",
    "Iz": "moment of inertia about the body z axis",
    "w_max": "largest rotor speed (with rotor limits on)",
}


def preset(name: str) -> VehicleParams:
    """The preset of that name (a key of :data:`PRESETS`)."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ParameterError(
            f"unknown preset {name!r}; known: {', '.join(PRESETS)}"
        ) from None


def vehicle(name: str) -> Vehicle:
    """The :class:`Vehicle` of that preset name; ParameterError listing the names."""
    preset(name)
    return VEHICLES[name]
