"""Parameter sweeps (quad_fmu.sweep): spec parsing and refusals, runs in process and on
a dask LocalCluster, resume, failing runs as rows."""
import pytest

from quad_fmu.fmi.master import scenario_controller_parameters, scenario_plant_parameters
from quad_fmu.scenarios import scenario


def test_plant_changes_reach_the_plant_and_its_fmu_parameters():
    sc = scenario("hover").with_overrides(plant_changes={"m": 0.06}, stop=0.5)
    assert sc.plant_params.m == 0.06 and sc.make_plant().params.m == 0.06
    assert scenario_plant_parameters(sc)["m"] == 0.06
    # the controller believes the plant unless told otherwise
    assert scenario_controller_parameters(sc)["m"] == 0.06
    sc = sc.with_overrides(controller_changes={"m": 0.05})
    assert scenario_controller_parameters(sc)["m"] == 0.05
    assert scenario_plant_parameters(sc)["m"] == 0.06
