"""Flights through two native FMUs whose binaries were built with AddressSanitizer and
UndefinedBehaviorSanitizer (tests/fmi/test_native_fmus.py runs this in a process with the
sanitizer runtime preloaded; a report aborts the process with a non-zero status).

    python sanitized_flights.py PLANT.fmu CONTROLLER.fmu

Every scenario with the paper's controller and with every addition on, Gauss-Seidel
and the other two linear models on fig3, every fault on hover, and the settings that once
reached undefined behaviour or an overflow: a governor horizon of 1e308 s, the
largest governor_points, a start 500 m from the reference. Prints one line a run and "flights: N".
"""
import sys

from quad_fmu.fmi.master import CoSimulation
from quad_fmu.scenarios import FAULTS, SCENARIOS, scenario, with_fault, with_variant

STOP = 2.0


def flights():
    """(label, scenario, algorithm, plant parameters, controller parameters)."""
    for name in SCENARIOS:
        base = scenario(name).with_overrides(stop=STOP)
        yield name, base, None, {}, {}
        yield name + " tuned", with_variant(base, "tuned"), None, {}, {}
    fig3 = scenario("vcca2015-fig3").with_overrides(stop=STOP)
    for model in ("BL2", "SDC"):
        yield "fig3 " + model, fig3.with_overrides(model=model), None, {}, {}
    yield "fig3 gauss-seidel", fig3, "gauss-seidel", {}, {}
    for fault in FAULTS:
        sc = with_fault(scenario("hover"), fault).with_overrides(stop=STOP)
        yield "hover " + fault, sc, None, {}, {}
    tuned = with_variant(scenario("circle"), "tuned").with_overrides(stop=0.3)
    yield "governor_horizon 1e308", tuned, None, {}, {"governor_horizon": 1e308}
    yield "governor_points 10000", tuned, None, {}, {"governor_points": 10000}
    yield "start 500 m away", tuned, None, {"x_start": -500.0}, {}


def main(plant_fmu: str, controller_fmu: str) -> None:
    count = 0
    with CoSimulation(plant_fmu, controller_fmu) as cs:
        for label, sc, algorithm, plant, controller in flights():
            run = cs.run(sc, algorithm=algorithm, plant_parameters_extra=plant,
                         controller_parameters_extra=controller)
            print(f"{label}: {run.steps} steps", flush=True)
            count += 1
    print(f"flights: {count}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
