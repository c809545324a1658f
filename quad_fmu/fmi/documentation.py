"""``documentation/index.html`` of an FMU, generated from what the FMU itself declares.

What the FMU computes is the slave module's own text (the one place each FMU's
equations and stepping are written); the variable tables come from the model
description (so from the variable table, with the value references' order);
what a host needs to run a pythonfmu FMU, and how errors and FMU state behave,
is the same for both FMUs and written once here.
"""
from __future__ import annotations

import html
import sys
import xml.etree.ElementTree as ET

from .. import __version__
from .bundle import Bundle

_HOST = """
<h2>What a host needs</h2>
<p>The FMU is made with <a href="https://github.com/NTNU-IHB/PythonFMU">PythonFMU</a>: its
binary (<code>binaries/linux64/{id}.so</code>, <code>binaries/win64/{id}.dll</code>) runs
the Python code in <code>resources/</code> in an embedded Python interpreter
(<code>needsExecutionTool="true"</code>). The host therefore needs:</p>
<ul>
<li>a 64-bit Python 3.10 or newer (this FMU was built with Python {python}) with
<b>numpy</b> and <b>scipy</b> importable. Nothing else: the FMU bundles the quad_fmu code it runs and
pythonfmu's Python runtime under names of its own, so neither <code>quad_fmu</code> nor
<code>pythonfmu</code> need be installed, and other versions of them in the host do not
interfere;</li>
<li>from a Python host (FMPy, ...): nothing more;</li>
<li>on Linux, from a host that is not Python (OpenModelica, Dymola, Simulink, ...):
libpython loaded into the process before the FMU, for example
<code>LD_PRELOAD=/usr/lib/x86_64-linux-gnu/libpython3.11.so.1.0 omedit</code>, and, if
numpy and scipy are not in that Python's own site-packages, <code>PYTHONPATH</code>
(or <code>PYTHONHOME</code> for a virtual environment's base) pointing at them;</li>
<li>on Windows: the folder of <code>python3X.dll</code> on <code>PATH</code>, likewise with
numpy and scipy.</li>
</ul>
<h2>Errors</h2>
<ul>
<li>A non-finite Real input, or a step size that is negative or not finite, refuses the
step: <code>fmi2DoStep</code> returns <code>fmi2Discard</code> (the status the pythonfmu
runtime gives a refused step) with an error message naming the variable; the state is left
as it was.</li>
<li>A parameter that breaks its rule (m &lt;= 0, a weight &lt;= 0, an unknown model, w_max
not above the hover speed, ...) makes <code>fmi2ExitInitializationMode</code> fail
(<code>fmi2Fatal</code>, the only failure status the pythonfmu runtime has there) with a
message naming it. The instance can still be terminated and freed.</li>
<li>Messages are logged when the instance is created with <code>loggingOn</code>.</li>
</ul>
<h2>FMU state</h2>
<p><code>fmi2GetFMUstate</code>/<code>fmi2SetFMUstate</code> save and restore every value and
the complete internal state, so a run restored at some time continues bit for bit. States
can be serialized (a Python pickle behind a checksum of its bytes) and deserialized by an
instance of the same FMU file; bytes changed after serialization are refused, and restore
nothing. A pickle runs code when it is loaded: deserialize only states you wrote.
<code>fmi2Reset</code> returns to the state after instantiation (parameters at their
defaults); initialize again after it.</p>
"""


#: The host section of a native (C99) FMU.
NATIVE_HOST = """
<h2>What a host needs</h2>
<p>Nothing beyond an FMI 2.0 co-simulation host: this is the native C99 build
(<code>binaries/linux64/{id}.so</code>, <code>binaries/win64/{id}.dll</code>,
<code>binaries/darwin64/{id}.dylib</code>, and the sources in <code>sources/</code>). It
needs no Python, numpy or scipy, links only the C library and libm, allocates nothing
after instantiation, and runs in any host (FMPy, OpenModelica, Dymola, Simulink, a C
program) with <code>needsExecutionTool="false"</code>.</p>
<h2>Errors</h2>
<ul>
<li>A non-finite Real input, or a step size that is negative or not finite, refuses the
step: <code>fmi2DoStep</code> returns <code>fmi2Error</code> with a message naming the
variable; the state is left as it was.</li>
<li>A parameter that breaks its rule makes <code>fmi2ExitInitializationMode</code> return
<code>fmi2Error</code> with the library's message naming it. The instance can still be
reset, terminated and freed.</li>
<li>Logging: a message of status Error or Fatal always reaches the host's logger; the
others follow the categories of <code>LogCategories</code> (<code>logStatusWarning</code>,
... and <code>logAll</code>, the debug messages of status OK, such as a held controller
step). Created with <code>loggingOn</code> false, an instance logs the warnings and no
debug message; with <code>loggingOn</code> true, everything.
<code>fmi2SetDebugLogging(fmi2True, 0, NULL)</code> switches every category on,
<code>fmi2SetDebugLogging(fmi2False, 0, NULL)</code> every one off (errors still come),
a list of categories with <code>fmi2True</code> keeps only those, with
<code>fmi2False</code> switches those off. An unknown category is refused with
<code>fmi2Error</code>, naming it and the known ones, and changes nothing.</li>
</ul>
<h2>FMU state</h2>
<p><code>fmi2GetFMUstate</code>/<code>fmi2SetFMUstate</code> save and restore every value and
the complete internal state (for the controller also the reference differentiator, the
disturbance observer, the integrator, the governor, the step shaper and the Riccati warm
start), so a run restored at some time continues bit for bit. Serialized states are the state's bytes
behind a header with their checksum: the same FMU build and platform only; bytes changed
after serialization are refused, and restore nothing.</p>
"""


def documentation(info: dict, bundle: Bundle | str, model_description: bytes,
                  host: str | None = None) -> str:
    """``documentation/index.html`` of one FMU (see the module doc); ``bundle`` may be
    the model identifier, ``host`` replaces the pythonfmu host section."""
    model_id = bundle if isinstance(bundle, str) else bundle.spec.model_identifier
    md = ET.fromstring(model_description)
    de = md.find("DefaultExperiment").attrib
    rows = {"input": [], "output": [], "parameter": []}
    for el, var in zip(md.find("ModelVariables"), info["variables"]):
        typed = el[0]
        default = typed.get("start", "")
        bounds = ", ".join(f"{k} {typed.get(k)}" for k in ("min", "max") if typed.get(k))
        rows[var["causality"]].append(
            "<tr><td><code>{}</code></td><td>{}</td><td>{}</td><td>{}</td><td>{}</td>"
            "<td>{}</td></tr>".format(html.escape(var["name"]), var["type"],
                                      html.escape(var["unit"] or ""), html.escape(default),
                                      html.escape(bounds), html.escape(var["description"])))
    tables = []
    for causality, title in (("input", "Inputs"), ("output", "Outputs"),
                             ("parameter", "Parameters")):
        tables.append(f"<h3>{title}</h3>\n<table>\n<tr><th>name</th><th>type</th><th>unit</th>"
                      f"<th>start</th><th>bounds</th><th>description</th></tr>\n"
                      + "\n".join(rows[causality]) + "\n</table>")
    python = f"{sys.version_info.major}.{sys.version_info.minor}"
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{model_id}</title>
<style>
body {{ font-family: sans-serif; max-width: 60em; margin: 2em auto; line-height: 1.4; }}
table {{ border-collapse: collapse; }}
td, th {{ border: 1px solid #bbb; padding: 0.2em 0.5em; text-align: left; vertical-align: top; }}
pre {{ background: #f4f4f4; padding: 0.5em; }}
</style>
</head>
<body>
<h1>{model_id}</h1>
<p>{html.escape(info["description"])}.</p>
<p>FMI 2.0 co-simulation FMU, quad-fmu {__version__}. Paper: Nguyen Doan Phuoc, Lai Viet
Thang, Bui Dang Truong, "Optimal Receding Horizon Control for a Quadrotor", VCCA 2015,
DOI 10.15625/vap.2015.0001. Default experiment: {de["startTime"]} s to {de["stopTime"]} s
at a communication step of {de["stepSize"]} s. Vehicle defaults: the paper's simulation
(vcca2015 preset), at rest at the origin.</p>
<h2>What it computes</h2>
<pre>
{html.escape(info["module_doc"].strip())}
</pre>
<h2>Variables</h2>
{chr(10).join(tables)}
{(_HOST if host is None else host).format(id=model_id, python=python)}
</body>
</html>
"""
