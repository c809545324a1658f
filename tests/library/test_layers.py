"""The structure of the code, read from the sources: the import graph of the package and
the bench (ast) has no cycle, the CLI is on top (no module imports ``quad_fmu.cli``),
the library and its FMI layer are free of the bench; no function is longer than
:data:`LONGEST` lines outside the numerical kernels named in :data:`KERNELS`."""
from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
#: Source folder -> the package it is imported as (pyproject.toml's package-dir).
PACKAGES = {"quad_fmu": "quad_fmu", "fmu_src": "quad_fmu.fmi.slaves", "bench": "bench"}


def modules(root: Path = ROOT, packages=PACKAGES) -> dict[str, tuple[Path, bool]]:
    """Dotted module name -> (source file, is a package's __init__)."""
    out = {}
    for folder, dotted in packages.items():
        for path in sorted((root / folder).rglob("*.py")):
            parts = dotted.split(".") + list(path.relative_to(root / folder)
                                             .with_suffix("").parts)
            package = parts[-1] == "__init__"
            if package:
                parts = parts[:-1]
            out[".".join(parts)] = (path, package)
    return out


def imports(name: str, path: Path, package: bool, known) -> set[str]:
    """The modules of ``known`` that module ``name`` imports, anywhere in its source
    (inside functions too). ``from P import x`` imports P.x where that is a module,
    else P; ``import a.b`` imports the longest known prefix of a.b."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = name.split(".") if package else name.split(".")[:-1]
    out = set()

    def known_prefix(dotted: str):
        parts = dotted.split(".")
        for n in range(len(parts), 0, -1):
            if ".".join(parts[:n]) in known:
                return ".".join(parts[:n])
        return None

    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [known_prefix(a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = here[:len(here) - node.level + 1]
                base = ".".join(base_parts + ([node.module] if node.module else []))
            else:
                base = node.module
            targets = []
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                targets.append(sub if sub in known else known_prefix(base))
        else:
            continue
        out.update(t for t in targets if t is not None and t != name)
    return out


def import_graph(root: Path = ROOT, packages=PACKAGES) -> dict[str, set[str]]:
    mods = modules(root, packages)
    return {name: imports(name, path, package, mods) for name, (path, package) in mods.items()}


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of the directed graph as [a, b, .., a], or None (iterative DFS)."""
    colour = {n: 0 for n in graph}                 # 0 new, 1 on the path, 2 done
    for start in sorted(graph):
        if colour[start]:
            continue
        path, stack = [start], [iter(sorted(graph[start]))]
        colour[start] = 1
        while stack:
            nxt = next(stack[-1], None)
            if nxt is None:
                colour[path.pop()] = 2
                stack.pop()
            elif colour.get(nxt, 2) == 1:
                return path[path.index(nxt):] + [nxt]
            elif colour.get(nxt) == 0:
                colour[nxt] = 1
                path.append(nxt)
                stack.append(iter(sorted(graph[nxt])))
    return None


@pytest.fixture(scope="module")
def graph():
    return import_graph()


def test_the_walker_sees_the_imports(graph):
    """Known edges of each kind (absolute, relative from a package and from a module,
    inside a function) are found, so an empty graph cannot pass the tests below."""
    assert "quad_fmu.fmi.master" in graph["quad_fmu.cli"]             # inside a function
    assert "quad_fmu.metrics" in graph["quad_fmu.cli"]                # relative, top level
    assert "quad_fmu.sweep.runner" in graph["quad_fmu.sweep"]         # from a package
    assert "quad_fmu.controller" in graph["bench.tracking"]           # absolute
    assert "bench.run" in graph["bench.__main__"]
    assert "quad_fmu.fmi.native" in graph["quad_fmu.fmi.build"]
    assert "quad_fmu.controller" in graph["quad_fmu.fmi.slaves.variables"]   # fmu_src


def test_find_cycle_finds_one():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None
    assert find_cycle({"a": {"a"}}) == ["a", "a"]


def test_no_import_cycle(graph):
    cycle = find_cycle(graph)
    assert cycle is None, "import cycle: " + " -> ".join(cycle)


def test_nothing_imports_the_cli(graph):
    users = sorted(name for name, deps in graph.items() if "quad_fmu.cli" in deps)
    assert users == [], f"quad_fmu.cli is the top layer, but {users} import it"


def test_the_library_does_not_import_the_bench(graph):
    bench = {name for name in graph if name.split(".")[0] == "bench"}
    users = sorted(name for name, deps in graph.items()
                   if name.startswith("quad_fmu") and name != "quad_fmu.cli" and deps & bench)
    assert users == [], f"library modules import the bench: {users}"


def test_the_library_core_is_free_of_fmi(graph):
    """The modules of quad_fmu itself (not its fmi and sweep layers, nor the CLI) import
    nothing of quad_fmu.fmi."""
    layers = {"quad_fmu.cli", "quad_fmu.fmi", "quad_fmu.sweep"}
    core = [n for n in graph if n == "quad_fmu" or n.count(".") == 1 and n.startswith(
        "quad_fmu.") and n not in layers]
    users = sorted(n for n in core if any(d.startswith("quad_fmu.fmi") for d in graph[n]))
    assert core and users == [], f"library core modules import the FMI layer: {users}"


#: The longest function allowed [lines, from its signature to its last line].
LONGEST = 80
#: Numerical kernels that stay one function (their comments say why).
KERNELS = {("fmu_src/native/linalg.c", "qf_real_schur")}


def python_functions(root: Path = ROOT):
    """(file, name, lines) of every Python function of the package and the bench."""
    for folder in PACKAGES:
        for path in sorted((root / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    yield (path.relative_to(root).as_posix(), node.name,
                           node.end_lineno - node.lineno + 1)


def c_functions(root: Path = ROOT):
    """(file, name, lines) of every function defined in the native C sources: a
    signature starting in column 0, its body from a "{" to a "}" in column 0."""
    signature = re.compile(r"^[A-Za-z_][\w \t\*]*?\b(\w+)\s*\(")
    for path in sorted((root / "fmu_src" / "native").glob("*.c")):
        name = start = None
        for number, line in enumerate(path.read_text().splitlines(), 1):
            found = signature.match(line)
            if found and not line.rstrip().endswith(";"):
                name, start = found.group(1), number
            elif line.startswith("}") and name is not None:
                yield path.relative_to(root).as_posix(), name, number - start + 1
                name = None


def test_the_function_scanners_see_the_functions():
    python = {(f, n): lines for f, n, lines in python_functions()}
    c = {(f, n): lines for f, n, lines in c_functions()}
    assert python[("quad_fmu/cli.py", "main")] > 5
    assert c[("fmu_src/native/linalg.c", "qf_real_schur")] > LONGEST
    assert 10 < c[("fmu_src/native/model.c", "qf_controller_step_rates")] <= LONGEST
    assert len(c) > 50 and len(python) > 500


def test_no_function_is_longer_than_the_limit():
    long = [f"{f}: {n} ({lines} lines)" for f, n, lines in
            [*python_functions(), *c_functions()] if lines > LONGEST and (f, n) not in KERNELS]
    assert long == [], "functions over " + str(LONGEST) + " lines:\n  " + "\n  ".join(long)
