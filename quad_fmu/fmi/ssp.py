"""SSP 1.0 packages: the data a master needs, a writer and a reader.

An SSP is a zip holding ``SystemStructure.ssd`` (the system: components,
connectors, connections, units, parameter bindings, default experiment) and the
files it refers to (here: the FMUs and one ``.ssv`` parameter set per component,
under ``resources/``). :class:`SystemSpec` is what this module reads and writes:
one flat system of FMU components (nested systems, signal dictionaries,
parameter mappings and connection transformations are refused when read, with a
message naming them).

The communication step has no standard SSD attribute; the writer records it in
an annotation of this project's own type, read back by :func:`read_ssp`::

    <ssd:Annotations>
      <ssc:Annotation type="org.quad-fmu.master">
        <qf:Master xmlns:qf="https://quad-fmu.org/ssp/master/1.0"
                   stepSize="0.01" algorithm="jacobi" scenario="vcca2015-fig3"/>
      </ssc:Annotation>
    </ssd:Annotations>

(``stepSize``: the communication step [s] of a fixed-step master; ``algorithm``:
``jacobi`` or ``gauss-seidel``; ``scenario``: the quad-fmu scenario whose
reference and force signals drive the system inputs by default.) Other tools
ignore it, as the SSP standard asks of unknown annotations.

:func:`quadrotor_system` is the closed loop of the two quadrotor FMUs as a
:class:`SystemSpec`, made from any FMU pair with the plant's and the
controller's variables (the connectors are read from the FMUs' model
descriptions), and :func:`write_quadrotor_ssp` packs it.
:func:`schema_errors` validates an SSD or SSV against the SSP 1.0 XSDs that
FMPy ships (needs lxml, which FMPy brings).
"""
from __future__ import annotations

import io
import math
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from .archive import atomic_zip
from .errors import CosimError
from .slaves.variables import MODEL_IDENTIFIERS

NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}
MASTER_NS = "https://quad-fmu.org/ssp/master/1.0"
MASTER_ANNOTATION = "org.quad-fmu.master"
SSD_NAME = "SystemStructure.ssd"
SSP_FILE = "QuadrotorRHC.ssp"
TYPES = ("Real", "Integer", "Boolean", "String", "Enumeration", "Binary")
BASE_UNITS = ("kg", "m", "s", "A", "K", "mol", "cd", "rad")
for _prefix, _uri in {**NS, "qf": MASTER_NS}.items():
    ET.register_namespace(_prefix, _uri)


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix] if prefix in NS else MASTER_NS}}}{tag}"


@dataclass
class Connector:
    """An SSD connector: ``kind`` input/output/parameter/...; ``type`` Real/Integer/...;
    ``unit`` the SSP unit name (Real only) or None."""

    name: str
    kind: str
    type: str | None = "Real"
    unit: str | None = None


@dataclass
class Parameter:
    """A value of a parameter set: ``type`` Real/Integer/Boolean/String; ``value`` the
    Python value (float, int, bool, str)."""

    name: str
    type: str
    value: object
    unit: str | None = None


@dataclass
class Component:
    """An FMU component: ``source`` is the path of the FMU inside the SSP
    (``resources/X.fmu``), ``fmu`` the file to pack (writer) or the extracted
    file (reader, None if the SSP lacks it); ``parameters`` its bound parameter set."""

    name: str
    source: str
    connectors: list[Connector] = field(default_factory=list)
    parameters: list[Parameter] = field(default_factory=list)
    parameter_source: str | None = None
    fmu: Path | None = None
    implementation: str = "CoSimulation"

    def connector(self, name: str) -> Connector | None:
        return next((c for c in self.connectors if c.name == name), None)


@dataclass
class Connection:
    """``start_element`` / ``end_element`` None: a connector of the system itself."""

    start_element: str | None
    start_connector: str
    end_element: str | None
    end_connector: str

    def start(self) -> str:
        return _label(self.start_element, self.start_connector)

    def end(self) -> str:
        return _label(self.end_element, self.end_connector)

    def __str__(self) -> str:
        return f"{self.start()} -> {self.end()}"


def _label(element, connector) -> str:
    return connector if element is None else f"{element}.{connector}"


@dataclass
class SystemSpec:
    """One flat SSP system of FMU components.

    ``units``: SSP unit name -> {base unit: exponent, "factor": f, "offset": o};
    ``step_size`` / ``algorithm`` / ``scenario``: from the org.quad-fmu.master annotation
    (None if absent).
    """

    name: str
    components: list[Component] = field(default_factory=list)
    connectors: list[Connector] = field(default_factory=list)
    connections: list[Connection] = field(default_factory=list)
    units: dict[str, dict] = field(default_factory=dict)
    start_time: float | None = None
    stop_time: float | None = None
    step_size: float | None = None
    algorithm: str | None = None
    scenario: str | None = None
    description: str = ""

    def component(self, name: str) -> Component | None:
        return next((c for c in self.components if c.name == name), None)

    def connector(self, element: str | None, name: str) -> Connector | None:
        if element is None:
            return next((c for c in self.connectors if c.name == name), None)
        comp = self.component(element)
        return None if comp is None else comp.connector(name)


# --- writing -----------------------------------------------------------------------------

def _number(value: float) -> str:
    return repr(float(value))


def _value_text(p: Parameter) -> str:
    if p.type == "Boolean":
        return "true" if p.value else "false"
    if p.type == "Real":
        return _number(p.value)
    return str(int(p.value)) if p.type == "Integer" else str(p.value)


def _type_element(parent, prefix: str, type_: str | None, unit: str | None) -> None:
    if type_ is None:
        return
    attrib = {"unit": unit} if (type_ == "Real" and unit) else {}
    ET.SubElement(parent, _q(prefix, type_), attrib)


def _connectors(parent, connectors: list[Connector]) -> None:
    if not connectors:
        return
    el = ET.SubElement(parent, _q("ssd", "Connectors"))
    for c in connectors:
        ce = ET.SubElement(el, _q("ssd", "Connector"), name=c.name, kind=c.kind)
        _type_element(ce, "ssc", c.type, c.unit)


def _units(parent, tag_prefix: str, units: dict[str, dict], used: set[str]) -> None:
    names = [u for u in units if u in used]
    if not names:
        return
    el = ET.SubElement(parent, _q(tag_prefix, "Units"))
    for name in names:
        ue = ET.SubElement(el, _q("ssc", "Unit"), name=name)
        base = units[name]
        attrib = {k: str(int(base[k])) for k in BASE_UNITS if base.get(k)}
        for k, default in (("factor", 1.0), ("offset", 0.0)):
            if base.get(k, default) != default:
                attrib[k] = _number(base[k])
        ET.SubElement(ue, _q("ssc", "BaseUnit"), attrib)


def ssv_xml(name: str, parameters: list[Parameter], units: dict[str, dict]) -> bytes:
    """An SSV parameter set (``ssv:ParameterSet``)."""
    root = ET.Element(_q("ssv", "ParameterSet"), version="1.0", name=name)
    ps = ET.SubElement(root, _q("ssv", "Parameters"))
    for p in parameters:
        pe = ET.SubElement(ps, _q("ssv", "Parameter"), name=p.name)
        attrib = {"value": _value_text(p)}
        if p.type == "Real" and p.unit:
            attrib["unit"] = p.unit
        ET.SubElement(pe, _q("ssv", p.type), attrib)
    _units(root, "ssv", units, {p.unit for p in parameters if p.type == "Real" and p.unit})
    return _serialize(root)


def _serialize(root) -> bytes:
    ET.indent(root)
    buf = io.BytesIO()
    ET.ElementTree(root).write(buf, encoding="UTF-8", xml_declaration=True)
    return buf.getvalue() + b"\n"


def _ssv_source(comp: Component) -> str:
    return comp.parameter_source or f"resources/{comp.name}.ssv"


def ssd_xml(spec: SystemSpec) -> bytes:
    """The ``SystemStructure.ssd`` of a system (parameter sets referenced by source)."""
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=spec.name,
                      generationTool="quad-fmu")
    if spec.description:
        root.set("description", spec.description)
    system = ET.SubElement(root, _q("ssd", "System"), name=spec.name)
    _connectors(system, spec.connectors)
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for comp in spec.components:
        ce = ET.SubElement(elements, _q("ssd", "Component"), name=comp.name,
                           type="application/x-fmu-sharedlibrary", source=comp.source,
                           implementation=comp.implementation)
        _connectors(ce, comp.connectors)
        if comp.parameters:
            pbs = ET.SubElement(ce, _q("ssd", "ParameterBindings"))
            ET.SubElement(pbs, _q("ssd", "ParameterBinding"),
                          type="application/x-ssp-parameter-set", source=_ssv_source(comp))
    if spec.connections:
        cs = ET.SubElement(system, _q("ssd", "Connections"))
        for c in spec.connections:
            attrib = {}
            if c.start_element is not None:
                attrib["startElement"] = c.start_element
            attrib["startConnector"] = c.start_connector
            if c.end_element is not None:
                attrib["endElement"] = c.end_element
            attrib["endConnector"] = c.end_connector
            ET.SubElement(cs, _q("ssd", "Connection"), attrib)
    used = {c.unit for c in spec.connectors if c.unit}
    used |= {c.unit for comp in spec.components for c in comp.connectors if c.unit}
    _units(root, "ssd", spec.units, used)
    if spec.start_time is not None or spec.stop_time is not None:
        de = ET.SubElement(root, _q("ssd", "DefaultExperiment"))
        if spec.start_time is not None:
            de.set("startTime", _number(spec.start_time))
        if spec.stop_time is not None:
            de.set("stopTime", _number(spec.stop_time))
    master = {k: v for k, v in (("stepSize", None if spec.step_size is None
                                  else _number(spec.step_size)),
                                ("algorithm", spec.algorithm), ("scenario", spec.scenario))
              if v is not None}
    if master:
        anns = ET.SubElement(root, _q("ssd", "Annotations"))
        ann = ET.SubElement(anns, _q("ssc", "Annotation"), type=MASTER_ANNOTATION)
        ET.SubElement(ann, f"{{{MASTER_NS}}}Master", master)
    return _serialize(root)


def write_ssp(spec: SystemSpec, path) -> Path:
    """Pack a system into an .ssp: the SSD, each component's FMU (``comp.fmu``) at its
    ``source`` and its parameter set; written whole or not at all (:func:`atomic_zip`)."""
    path = Path(path)
    with atomic_zip(path) as zf:
        zf.writestr(SSD_NAME, ssd_xml(spec))
        for comp in spec.components:
            if comp.fmu is None or not Path(comp.fmu).is_file():
                raise CosimError(f"component {comp.name}: no FMU file {comp.fmu}")
            zf.write(comp.fmu, comp.source)
            if comp.parameters:
                zf.writestr(_ssv_source(comp),
                            ssv_xml(f"{comp.name} parameters", comp.parameters, spec.units))
    return path


# --- the quadrotor loop as a system ----------------------------------------------------------

def fmu_connectors(fmu, names) -> tuple[list[Connector], dict[str, dict]]:
    """Connectors for the FMU variables ``names`` (kind, type and unit from the FMU's
    model description) and the FMU's unit definitions."""
    from fmpy import read_model_description

    md = read_model_description(str(fmu))
    variables = {v.name: v for v in md.modelVariables}
    units = {}
    for u in md.unitDefinitions:
        b = u.baseUnit
        units[u.name] = ({} if b is None else
                         {**{k: getattr(b, k) for k in BASE_UNITS if getattr(b, k)},
                          "factor": float(b.factor), "offset": float(b.offset)})
    out = []
    for name in names:
        v = variables.get(name)
        if v is None:
            raise CosimError(f"{fmu}: has no variable {name!r}")
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
        out.append(Connector(name, v.causality, v.type, unit if v.type == "Real" else None))
    return out, units


def _parameters(values: dict, fmu) -> list[Parameter]:
    """A parameter set from values by FMU variable name (types and units from the FMU)."""
    from fmpy import read_model_description

    variables = {v.name: v for v in read_model_description(str(fmu)).modelVariables}
    out = []
    for name, value in values.items():
        v = variables[name]
        unit = v.unit or (v.declaredType.unit if v.declaredType is not None else None)
        if v.type == "Real":
            out.append(Parameter(name, "Real", float(value), unit))
        elif v.type == "Boolean":
            out.append(Parameter(name, "Boolean", bool(value)))
        else:
            out.append(Parameter(name, "Integer", int(value)))
    return out


#: Component names of the quadrotor loop, by role: the FMUs' model identifiers.
QUADROTOR_COMPONENTS = MODEL_IDENTIFIERS


def quadrotor_system(fmus: dict, scenario="vcca2015-fig3", *, algorithm: str | None = None,
                     name: str = "QuadrotorRHC") -> SystemSpec:
    """The closed loop of a plant FMU and a controller FMU (``fmus``: role -> .fmu path,
    any pair with the variables of :mod:`quad_fmu.fmi.slaves.variables`) for a scenario.

    Components in the order controller, plant (the Gauss-Seidel order of
    :mod:`quad_fmu.fmi.system` breaks the plant-controller cycle at the first
    component in document order, so that Gauss-Seidel is the built-in master's: the
    controller steps first). System inputs: the references and the forces, and with
    the scenario's ``reference_derivatives`` the references' derivatives
    ``x_ref_dot .. psi_ref_ddot`` too.
    """
    from ..names import (FORCE_NAMES, INPUT_NAMES, REFERENCE_DERIVATIVE_NAMES, REFERENCE_NAMES,
                         STATE_NAMES)
    from ..scenarios import scenario as named_scenario
    from .master import scenario_controller_parameters, scenario_plant_parameters

    sc = named_scenario(scenario) if isinstance(scenario, str) else scenario
    plant_name, ctrl_name = QUADROTOR_COMPONENTS["plant"], QUADROTOR_COMPONENTS["controller"]
    references = REFERENCE_NAMES + (REFERENCE_DERIVATIVE_NAMES if sc.reference_derivatives
                                    else ())
    plant_conn, units = fmu_connectors(fmus["plant"], INPUT_NAMES + FORCE_NAMES + STATE_NAMES)
    ctrl_conn, ctrl_units = fmu_connectors(fmus["controller"],
                                           STATE_NAMES + references + INPUT_NAMES)
    units.update(ctrl_units)
    by_name = {c.name: c for c in plant_conn + ctrl_conn}
    system_inputs = [Connector(n, "input", "Real", by_name[n].unit)
                     for n in references + FORCE_NAMES]
    connections = (
        [Connection(plant_name, n, ctrl_name, n) for n in STATE_NAMES]
        + [Connection(ctrl_name, n, plant_name, n) for n in INPUT_NAMES]
        + [Connection(None, n, ctrl_name, n) for n in references]
        + [Connection(None, n, plant_name, n) for n in FORCE_NAMES])
    components = [
        Component(ctrl_name, f"resources/{Path(fmus['controller']).name}", ctrl_conn,
                  _parameters(scenario_controller_parameters(sc), fmus["controller"]),
                  fmu=Path(fmus["controller"])),
        Component(plant_name, f"resources/{Path(fmus['plant']).name}", plant_conn,
                  _parameters(scenario_plant_parameters(sc), fmus["plant"]),
                  fmu=Path(fmus["plant"])),
    ]
    return SystemSpec(name, components, system_inputs, connections, units,
                      start_time=0.0, stop_time=float(sc.stop), step_size=float(sc.delta),
                      algorithm=algorithm or sc.algorithm, scenario=sc.name,
                      description=f"quad-fmu closed loop, scenario {sc.name}: "
                                  f"{sc.description}")


def write_quadrotor_ssp(fmus: dict, path, scenario="vcca2015-fig3", **kwargs) -> Path:
    """:func:`quadrotor_system` packed into ``path``."""
    return write_ssp(quadrotor_system(fmus, scenario, **kwargs), path)


# --- reading -------------------------------------------------------------------------------

def _read_type(el) -> tuple[str | None, str | None]:
    for t in TYPES:
        te = el.find(f"ssc:{t}", NS)
        if te is not None:
            return t, te.get("unit")
    return None, None


def _read_connectors(el) -> list[Connector]:
    out = []
    for c in el.findall("ssd:Connectors/ssd:Connector", NS):
        t, unit = _read_type(c)
        out.append(Connector(c.get("name"), c.get("kind"), t, unit))
    return out


def _read_units(el, prefix: str) -> dict[str, dict]:
    units = {}
    for u in el.findall(f"{prefix}:Units/ssc:Unit", NS):
        b = u.find("ssc:BaseUnit", NS)
        a = {} if b is None else b.attrib
        units[u.get("name")] = {**{k: int(a[k]) for k in BASE_UNITS if int(a.get(k, 0))},
                                "factor": float(a.get("factor", 1.0)),
                                "offset": float(a.get("offset", 0.0))}
    return units


def _parse_value(type_: str, text: str):
    if type_ == "Real":
        return float(text)
    if type_ == "Integer":
        return int(text)
    if type_ == "Boolean":
        if text not in ("true", "false", "1", "0"):
            raise ValueError(f"not a boolean: {text!r}")
        return text in ("true", "1")
    return text


def _read_parameter_set(root, where: str) -> list[Parameter]:
    out = []
    for p in root.findall("ssv:Parameters/ssv:Parameter", NS):
        for t in TYPES:
            te = p.find(f"ssv:{t}", NS)
            if te is not None:
                try:
                    value = _parse_value(t, te.get("value"))
                except (TypeError, ValueError) as exc:
                    raise CosimError(f"{where}: parameter {p.get('name')}: {exc}") from None
                out.append(Parameter(p.get("name"), t, value, te.get("unit")))
                break
    return out


def schema_errors(xml: bytes, kind: str = "ssd") -> list[str]:
    """Errors of an SSD (``kind="ssd"``) or SSV (``"ssv"``) against FMPy's SSP 1.0 XSDs."""
    from lxml import etree

    import fmpy.ssp
    schema_dir = Path(fmpy.ssp.__file__).parent / "schema"
    name = {"ssd": "SystemStructureDescription.xsd",
            "ssv": "SystemStructureParameterValues.xsd"}[kind]
    schema = etree.XMLSchema(etree.parse(str(schema_dir / name)))
    try:
        doc = etree.fromstring(xml)
    except etree.XMLSyntaxError as exc:
        return [f"not well-formed XML: {exc}"]
    if schema.validate(doc):
        return []
    return [f"line {e.line}: {e.message}" for e in schema.error_log]


def read_ssp(path, extract_to=None, *, validate: bool = False) -> SystemSpec:
    """Read an .ssp (or an extracted folder, or a bare .ssd file) into a SystemSpec.

    The FMUs are extracted to ``extract_to`` (a folder; required for an .ssp) and
    each component's ``fmu`` set to its file there (None if the SSP lacks it).
    ``validate``: also check the SSD and the SSVs against the SSP 1.0 schemas.

    Raises
    ------
    CosimError
        Unreadable file, a schema error (``validate``), or something this master
        does not run (nested systems, signal dictionaries, parameter mappings,
        connection transformations), named.
    """
    path = Path(path)
    if not path.exists():
        raise CosimError(f"{path}: no such SSP file")
    read, ssd_bytes, zf = _open_ssp(path)
    try:
        root, system = _read_ssd_root(path, ssd_bytes, validate)
        spec = SystemSpec(root.get("name") or system.get("name") or path.stem,
                          description=root.get("description") or "")
        spec.units = _read_units(root, "ssd")
        spec.connectors = _read_connectors(system)
        for c in system.findall("ssd:Elements/ssd:Component", NS):
            spec.components.append(_read_component(path, c, read, validate))
        for c in system.findall("ssd:Connections/ssd:Connection", NS):
            spec.connections.append(_read_connection(path, c))
        _read_experiment(root, spec)
        _place_fmus(path, spec, read, zf, extract_to)
        return spec
    finally:
        if zf is not None:
            zf.close()


def _open_ssp(path: Path):
    """How to read the files of an SSP at ``path`` (an existing folder, .ssd or .ssp):
    ``read(name)`` giving a file's bytes (None if absent), the SSD's bytes (None if
    absent) and the open zip file (None unless an .ssp archive)."""
    zf = None
    if path.is_dir():
        def read(name):
            f = path / name
            return f.read_bytes() if f.is_file() else None
        ssd_bytes = read(SSD_NAME)
    elif path.suffix == ".ssd":
        def read(name):
            f = path.parent / name
            return f.read_bytes() if f.is_file() else None
        ssd_bytes = path.read_bytes()
    else:
        try:
            zf = zipfile.ZipFile(path)
        except (zipfile.BadZipFile, OSError) as exc:
            raise CosimError(f"{path}: not an SSP (zip) file: {exc}") from None
        members = set(zf.namelist())

        def read(name):
            return zf.read(name) if name in members else None
        ssd_bytes = read(SSD_NAME)
    return read, ssd_bytes, zf


def _read_ssd_root(path: Path, ssd_bytes: bytes | None, validate: bool):
    """The SSD's root element and its System, checked: present, valid (``validate``),
    an SSP 1.0 SystemStructureDescription of one flat system."""
    if ssd_bytes is None:
        raise CosimError(f"{path}: has no {SSD_NAME}")
    if validate:
        errors = schema_errors(ssd_bytes, "ssd")
        if errors:
            raise CosimError(f"{path}: {SSD_NAME} is not valid SSP 1.0: "
                             + "; ".join(errors))
    try:
        root = ET.fromstring(ssd_bytes)
    except ET.ParseError as exc:
        raise CosimError(f"{path}: {SSD_NAME}: {exc}") from None
    if root.tag != _q("ssd", "SystemStructureDescription"):
        raise CosimError(f"{path}: {SSD_NAME} is not an SSP 1.0 SystemStructureDescription")
    system = root.find("ssd:System", NS)
    if system is None:
        raise CosimError(f"{path}: {SSD_NAME} has no System")
    unsupported = [
        (system.find("ssd:Elements/ssd:System", NS), "a nested System"),
        (system.find("ssd:Elements/ssd:SignalDictionaryReference", NS),
         "a SignalDictionaryReference"),
        (system.find("ssd:ParameterBindings", NS), "ParameterBindings on the system"),
    ]
    for el, what in unsupported:
        if el is not None:
            raise CosimError(f"{path}: {what} ({el.get('name') or el.tag}): this master "
                             f"runs one flat system of FMU components")
    return root, system


def _read_component(path: Path, c, read, validate: bool) -> Component:
    """An SSD Component element (an FMU) with the parameters of its bindings."""
    name = c.get("name")
    ctype = c.get("type", "application/x-fmu-sharedlibrary")
    if ctype != "application/x-fmu-sharedlibrary":
        raise CosimError(f"{path}: component {name}: type {ctype!r} is not an FMU")
    comp = Component(name, c.get("source"), _read_connectors(c),
                     implementation=c.get("implementation", "any"))
    for b in c.findall("ssd:ParameterBindings/ssd:ParameterBinding", NS):
        comp.parameters.extend(_read_binding(path, comp, b, read, validate))
    return comp


def _read_binding(path: Path, comp: Component, b, read, validate: bool) -> list[Parameter]:
    """The parameters of a component's ParameterBinding: from its ``source`` .ssv (then
    recorded as the component's ``parameter_source``) or its inline ParameterValues."""
    where = f"{path}: component {comp.name}: ParameterBinding"
    if b.find("ssd:ParameterMapping", NS) is not None:
        raise CosimError(f"{where}: a ParameterMapping is not supported")
    if b.get("prefix"):
        raise CosimError(f"{where}: prefix {b.get('prefix')!r} is not supported")
    source = b.get("source")
    if source:
        data = read(source)
        if data is None:
            raise CosimError(f"{where}: parameter file {source} is missing "
                             f"from the SSP")
        if validate:
            errors = schema_errors(data, "ssv")
            if errors:
                raise CosimError(f"{where}: {source} is not valid SSP 1.0: "
                                 + "; ".join(errors))
        try:
            ps = ET.fromstring(data)
        except ET.ParseError as exc:
            raise CosimError(f"{where}: {source}: {exc}") from None
        comp.parameter_source = source
        where = f"{path}: {source}"
    else:
        ps = b.find("ssd:ParameterValues/ssv:ParameterSet", NS)
        if ps is None:
            return []
    return _read_parameter_set(ps, where)


def _read_connection(path: Path, c) -> Connection:
    """An SSD Connection element, refused if it holds more than geometry and
    annotations (a transformation)."""
    conn = Connection(c.get("startElement"), c.get("startConnector"),
                      c.get("endElement"), c.get("endConnector"))
    if len(c):
        kinds = [child.tag.split("}")[-1] for child in c
                 if child.tag.split("}")[-1] not in ("ConnectionGeometry",
                                                      "Annotations")]
        if kinds:
            raise CosimError(f"{path}: connection {conn}: {kinds[0]} is not "
                             f"supported")
    return conn


def _read_experiment(root, spec: SystemSpec) -> None:
    """Set the spec's start and stop time (DefaultExperiment) and its step size,
    algorithm and scenario (the org.quad-fmu.master annotation) from the SSD."""
    de = root.find("ssd:DefaultExperiment", NS)
    if de is not None:
        spec.start_time = float(de.get("startTime")) if de.get("startTime") else None
        spec.stop_time = float(de.get("stopTime")) if de.get("stopTime") else None
    for ann in root.findall("ssd:Annotations/ssc:Annotation", NS):
        if ann.get("type") == MASTER_ANNOTATION:
            m = ann.find(f"{{{MASTER_NS}}}Master")
            if m is not None:
                if m.get("stepSize"):
                    spec.step_size = float(m.get("stepSize"))
                spec.algorithm = m.get("algorithm")
                spec.scenario = m.get("scenario")


def _place_fmus(path: Path, spec: SystemSpec, read, zf, extract_to) -> None:
    """Set each component's ``fmu``: its file in the folder (folder or .ssd), extracted
    to ``extract_to`` (an .ssp archive), or None if the SSP lacks it."""
    if extract_to is not None or zf is not None:
        if extract_to is None:
            raise CosimError(f"{path}: read_ssp needs extract_to for an .ssp archive")
        Path(extract_to).mkdir(parents=True, exist_ok=True)
    for comp in spec.components:
        data = read(comp.source) if comp.source else None
        if data is None:
            comp.fmu = None
        elif zf is None:
            comp.fmu = (path if path.is_dir() else path.parent) / comp.source
        else:
            target = Path(extract_to) / comp.name / Path(comp.source).name
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(data)
            comp.fmu = target


def same_unit(units: dict[str, dict], a: str | None, b: str | None) -> bool:
    """Two unit names denote the same unit: equal names, or equal SSP definitions."""
    if a == b:
        return True
    if a is None or b is None:
        return False
    da, db = units.get(a), units.get(b)
    return da is not None and db is not None and da == db and not math.isnan(
        da.get("factor", 1.0))
