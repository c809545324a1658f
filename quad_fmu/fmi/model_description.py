"""The generator of ``modelDescription.xml``.

pythonfmu's ``Fmi2Slave.to_xml`` writes the model description with the value
references (:mod:`quad_fmu.fmi.describe` takes it from the bundled slave);
:func:`model_description` completes it from the variable table
(:mod:`quad_fmu.fmi.slaves.variables`, checked to be what the slave declares): a
description on the model and on every variable, ``UnitDefinitions`` and a unit
on every Real, min/max where a physical bound exists, start values that
round-trip exactly, the CoSimulation capabilities the slaves implement, a
``DefaultExperiment``, and a complete ``ModelStructure`` (every output, no direct
feedthrough), with the children in the order of the FMI 2.0 schema.
"""
from __future__ import annotations

import uuid
import xml.etree.ElementTree as ET
from dataclasses import asdict

from .. import __version__
from .bundle import Bundle
from .errors import BuildError
from .slaves.variables import LOG_CATEGORIES, VARIABLES

#: SI base-unit exponents of every unit an FMU variable may have.
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "m": {"m": 1},
    "m/s": {"m": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "rad/s2": {"rad": 1, "s": -2},
    "s": {"s": 1},
    "1/s": {"s": -1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N.m": {"kg": 1, "m": 2, "s": -2},
    "N.s2": {"kg": 1, "m": 1},
    "N.m.s2": {"kg": 1, "m": 2},
}

#: CoSimulation capabilities, as the slaves implement them.
CAPABILITIES = {
    "needsExecutionTool": "true",          # a Python interpreter with numpy and scipy
    "canHandleVariableCommunicationStepSize": "true",
    "canInterpolateInputs": "false",
    "maxOutputDerivativeOrder": "0",
    "canRunAsynchronuously": "false",
    "canBeInstantiatedOnlyOncePerProcess": "false",
    "canNotUseMemoryManagementFunctions": "true",
    "canGetAndSetFMUstate": "true",
    "canSerializeFMUstate": "true",
    "providesDirectionalDerivative": "false",
}


def _number(value) -> str:
    """A start/min/max attribute that reads back as exactly the same double."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    return repr(float(value))


def fig3_experiment() -> dict[str, str]:
    """The DefaultExperiment of both FMUs: the paper's Fig. 3 run, 20 s at a 0.01 s
    period (scenario ``vcca2015-fig3``)."""
    from ..scenarios import scenario

    s = scenario("vcca2015-fig3")
    return {"startTime": "0.0", "stopTime": repr(float(s.stop)), "stepSize": repr(float(s.delta))}


def model_description(info: dict, bundle: Bundle, default_experiment: dict[str, str],
                      build_digest: str) -> bytes:
    """The completed ``modelDescription.xml`` of one FMU (see the module doc).

    Parameters
    ----------
    info : dict
        :func:`quad_fmu.fmi.describe.describe` of the staged slave.
    bundle : Bundle
    default_experiment : dict
        ``startTime``, ``stopTime``, ``stepSize`` as strings.
    build_digest : str
        Digest of the FMI layer's code, part of the GUID.
    """
    root = ET.fromstring(info["xml"])
    model_id = bundle.spec.model_identifier
    if info["class"] != model_id or root.get("modelName") != model_id:
        raise BuildError(f"the slave class of {bundle.spec.slave}.py must be named {model_id}, "
                         f"found {info['class']}")
    if not info["description"]:
        raise BuildError(f"{model_id} has no description")
    variables = info["variables"]
    expected = [{**asdict(v), "fmi_variability": v.fmi_variability}
                for v in VARIABLES[bundle.spec.role]]
    if variables != expected:
        raise BuildError(f"{model_id}: the bundled slave's variables are not the table of "
                         f"quad_fmu.fmi.slaves.variables")
    elements = root.find("ModelVariables").findall("ScalarVariable")
    if [e.get("name") for e in elements] != [v["name"] for v in variables]:
        raise BuildError(f"{model_id}: the model description's variables are not the "
                         f"slave's VARIABLES, in order")

    capabilities = dict(CAPABILITIES)
    return complete(root, variables, model_id, info["description"],
                    f"quad-fmu {__version__} build, PythonFMU {bundle.pythonfmu_version} runtime",
                    "{%s}" % uuid.uuid5(uuid.NAMESPACE_URL,
                                        f"quad-fmu:{model_id}:{bundle.digest}:{build_digest}"),
                    capabilities, default_experiment)


def table_variables(role: str) -> list[dict]:
    """The variable table of a role as the dicts :func:`complete` works on."""
    return [{**asdict(v), "fmi_variability": v.fmi_variability} for v in VARIABLES[role]]


def skeleton(model_id: str, variables: list[dict]) -> ET.Element:
    """The bare model description of a native FMU, as pythonfmu's ``to_xml`` writes
    one for a slave: the variables with value reference = index in the table."""
    root = ET.Element("fmiModelDescription", fmiVersion="2.0", modelName=model_id,
                      guid="", variableNamingConvention="structured")
    ET.SubElement(root, "CoSimulation", modelIdentifier=model_id)
    categories = ET.SubElement(root, "LogCategories")
    for name, description in LOG_CATEGORIES.items():
        ET.SubElement(categories, "Category", name=name, description=description)
    mv = ET.SubElement(root, "ModelVariables")
    for vr, var in enumerate(variables):
        el = ET.SubElement(mv, "ScalarVariable", name=var["name"], valueReference=str(vr),
                           causality=var["causality"], variability=var["fmi_variability"])
        ET.SubElement(el, var["type"])
    ET.SubElement(root, "ModelStructure")
    return root


def native_model_description(role: str, model_id: str, description: str, guid: str,
                             default_experiment: dict[str, str],
                             source_files: list[str]) -> bytes:
    """The ``modelDescription.xml`` of a native (C) FMU of ``role``: the generator
    of the pythonfmu FMUs on the same variable table, no execution tool needed,
    the C sources listed (FMI 2.0 ``SourceFiles``)."""
    variables = table_variables(role)
    capabilities = {**CAPABILITIES, "needsExecutionTool": "false"}
    return complete(skeleton(model_id, variables), variables, model_id, description,
                    f"quad-fmu {__version__} build, native C99 (zig cc)", guid, capabilities,
                    default_experiment, source_files)


def complete(root: ET.Element, variables: list[dict], model_id: str, description: str,
             generation_tool: str, guid: str, capabilities: dict[str, str],
             default_experiment: dict[str, str],
             source_files: list[str] | None = None) -> bytes:
    """Complete a bare model description from the variable table (see the module doc)."""
    elements = root.find("ModelVariables").findall("ScalarVariable")
    root.set("description", description)
    root.set("version", __version__)
    root.set("generationTool", generation_tool)
    root.set("guid", guid)
    cosim = root.find("CoSimulation")
    for key, value in capabilities.items():
        cosim.set(key, value)
    cosim.set("modelIdentifier", model_id)
    if source_files:
        files = ET.SubElement(cosim, "SourceFiles")
        for name in source_files:
            ET.SubElement(files, "File", name=name)

    used_units = set()
    for element, var in zip(elements, variables):
        if not var["description"]:
            raise BuildError(f"{model_id}: variable {var['name']} has no description")
        element.set("description", var["description"])
        element.set("variability", var["fmi_variability"])
        if var["causality"] == "parameter":
            element.set("initial", "exact")
        typed = element.find(var["type"])
        if var["type"] == "Real":
            unit = var["unit"]
            if unit not in UNITS:
                raise BuildError(f"{model_id}: variable {var['name']} has unit {unit!r}, "
                                 f"not one of {', '.join(UNITS)}")
            typed.set("unit", unit)
            used_units.add(unit)
        for key in ("min", "max"):
            if var[key] is not None:
                typed.set(key, _number(var[key]))
        if var["causality"] == "output":
            typed.attrib.pop("start", None)
        elif var["start"] is not None:
            typed.set("start", _number(var["start"]))
        # ScalarVariable attributes in the schema's order, then the type element.
        ordered = {k: element.attrib[k] for k in ("name", "valueReference", "description",
                                                   "causality", "variability", "initial")
                   if k in element.attrib}
        element.attrib.clear()
        element.attrib.update(ordered)

    units = ET.Element("UnitDefinitions")
    for name in sorted(used_units):
        unit = ET.SubElement(units, "Unit", name=name)
        ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
    experiment = ET.Element("DefaultExperiment", default_experiment)

    structure = root.find("ModelStructure")
    structure.clear()
    outputs = [i for i, v in enumerate(variables, start=1) if v["causality"] == "output"]
    outputs_el = ET.SubElement(structure, "Outputs")
    initial_el = ET.SubElement(structure, "InitialUnknowns")
    for index in outputs:
        # No direct feedthrough: an output after a step depends on the inputs set at
        # the step's start, not on those set afterwards.
        ET.SubElement(outputs_el, "Unknown", index=str(index), dependencies="")
        ET.SubElement(initial_el, "Unknown", index=str(index))

    # Children in the order of the FMI 2.0 schema.
    order = ["CoSimulation", "UnitDefinitions", "TypeDefinitions", "LogCategories",
             "DefaultExperiment", "VendorAnnotations", "ModelVariables", "ModelStructure"]
    children = {c.tag: c for c in root}
    children["UnitDefinitions"] = units
    children["DefaultExperiment"] = experiment
    for child in list(root):
        root.remove(child)
    for tag in order:
        if tag in children:
            root.append(children[tag])
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"
