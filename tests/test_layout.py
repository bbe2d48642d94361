"""The layout's import directions, read from the source with ``ast`` (nothing is imported).

Every project ``.py`` file (the top-level modules, the packages, ``tools/``, ``benchmarks/``;
not ``tests/``) is parsed and all its imports are collected: at module level and inside
functions, ``import x`` and ``from x import y``, relative ones resolved against the module's
package, and ``from pkg import name`` counted as the submodule ``pkg.name`` when
``pkg/name.py`` exists. Imports of anything that is not a project module (the standard library,
third-party packages, ``conftest``) are ignored. Then:

* ``roversim`` (the simulator) imports only itself and ``formats``;
* the autopilots (``autopilots``, ``explorer``) import neither the CLI, the server, the
  missions, the simulator, the live view nor ``replay``;
* ``formats`` imports nothing of the project but itself;
* only ``tools``, ``benchmarks`` and the tests import ``rover_drive`` (the CLI);
* ``server`` imports neither ``mission``, ``rover_drive`` nor ``roversim``;
* there is no import cycle between the project's modules.
"""
from __future__ import annotations

import ast
import dataclasses
from collections import defaultdict
from pathlib import Path

import pytest

from conftest import REPO

SKIP_DIRS = {".git", "tests", "__pycache__"}


# --------------------------------------------------------------------------- #
# The collector
# --------------------------------------------------------------------------- #
@dataclasses.dataclass(frozen=True)
class Import:
    """One project module imported by one statement: ``importer`` imports ``target``."""

    importer: str  # dotted module name ("autopilots.base"; a package is its __init__)
    target: str  # the project module imported
    path: str  # the importer's file, relative to the repo
    line: int
    statement: str  # the import statement's source, on one line
    # "module" (run on import, class bodies included), "function" (inside a function: run when
    # called) or "type-checking" (under ``if TYPE_CHECKING:``: never run)
    kind: str = "module"

    def where(self) -> str:
        tag = {"function": " (in a function)", "type-checking": " (under TYPE_CHECKING)"}
        return f"{self.path}:{self.line}: {self.statement}{tag.get(self.kind, '')}"


def module_name(relative: Path) -> str:
    """``autopilots/base.py`` -> ``autopilots.base``; ``autopilots/__init__.py`` -> ``autopilots``."""
    parts = list(relative.with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_files(root: Path = REPO) -> dict[str, Path]:
    """The project's modules: dotted name -> file (tests, .git and caches left out)."""
    files: dict[str, Path] = {}
    for path in sorted(root.rglob("*.py")):
        relative = path.relative_to(root)
        if SKIP_DIRS.intersection(relative.parts[:-1]):
            continue
        files[module_name(relative)] = path
    return files


def project_modules(files: dict[str, Path]) -> set[str]:
    """The module names, plus the folders holding them (``tools``: namespace packages)."""
    names = set(files)
    for name in files:
        parts = name.split(".")
        names.update(".".join(parts[:i]) for i in range(1, len(parts)))
    return names


def _resolve(name: str, modules: set[str]) -> str | None:
    """The longest prefix of ``name`` that is a project module, or None (not the project's)."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        candidate = ".".join(parts[:i])
        if candidate in modules:
            return candidate
    return None


def collect_imports(source: str, module: str, modules: set[str], is_package: bool = False,
                    path: str = "<string>", script_folder: str | None = None) -> list[Import]:
    """The project modules that ``source`` (the module ``module``) imports, one ``Import`` per
    statement and module, in the order of the source.

    ``modules`` is the set of project module names; ``is_package`` says that ``source`` is a
    package's ``__init__``. ``script_folder`` is the folder (``tools``) of a script in a folder
    without ``__init__``: run as a script, its folder is on ``sys.path``, so an unknown
    ``import sibling`` is ``tools/sibling.py`` when that exists.
    """
    tree = ast.parse(source, filename=path)
    package = module if is_package else module.rpartition(".")[0]
    found: list[Import] = []

    def add(node: ast.stmt, target: str | None, kind: str) -> None:
        if target is not None:
            statement = " ".join((ast.get_source_segment(source, node) or ast.dump(node)).split())
            found.append(Import(module, target, path, node.lineno, statement, kind))

    def absolute(name: str) -> str | None:
        target = _resolve(name, modules)
        if target is None and script_folder and f"{script_folder}.{name.split('.')[0]}" in modules:
            target = _resolve(f"{script_folder}.{name}", modules)
        return target

    def relative(name: str) -> str | None:
        return _resolve(name, modules)

    def visit(node: ast.AST, kind: str) -> None:
        for child in ast.iter_child_nodes(node):
            inner = kind
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                inner = "function"
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                inner = "type-checking"  # the body only; its else branch is visit()ed below
            if isinstance(child, ast.Import):
                for alias in child.names:
                    add(child, absolute(alias.name), kind)
            elif isinstance(child, ast.ImportFrom):
                if child.level:
                    base = package.split(".") if package else []
                    base = base[:len(base) - (child.level - 1)] if child.level > 1 else base
                    base_name = ".".join(base + ([child.module] if child.module else []))
                    resolve = relative
                else:
                    base_name, resolve = child.module or "", absolute
                base_target = resolve(base_name) if base_name else None
                for alias in child.names:
                    # "from pkg import name": the submodule pkg.name when there is one
                    sub = resolve(f"{base_name}.{alias.name}" if base_name else alias.name)
                    add(child, sub if sub is not None and sub != base_target else base_target,
                        kind)
            if isinstance(child, ast.If) and inner == "type-checking":
                for stmt in child.body:
                    visit(ast.Module(body=[stmt], type_ignores=[]), inner)
                for stmt in child.orelse:
                    visit(ast.Module(body=[stmt], type_ignores=[]), kind)
            else:
                visit(child, inner)

    visit(tree, "module")
    unique: dict[tuple[int, str], Import] = {}  # one entry per (statement, module)
    for imp in found:
        unique.setdefault((imp.line, imp.target), imp)
    return list(unique.values())


def _is_type_checking(test: ast.expr) -> bool:
    return ((isinstance(test, ast.Name) and test.id == "TYPE_CHECKING")
            or (isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"))


def all_imports(root: Path = REPO) -> list[Import]:
    """Every project import of every project file under ``root``."""
    files = project_files(root)
    modules = project_modules(files)
    imports: list[Import] = []
    problems = []
    for name, path in files.items():
        relative = path.relative_to(root)
        folder = relative.parent
        script_folder = (".".join(folder.parts) if folder.parts
                         and not (root / folder / "__init__.py").is_file() else None)
        try:
            imports += collect_imports(path.read_text(encoding="utf-8"), name, modules,
                                       is_package=path.name == "__init__.py", path=str(relative),
                                       script_folder=script_folder)
        except SyntaxError as exc:
            problems.append(f"{relative}:{exc.lineno}: cannot be parsed: {exc.msg}")
    assert not problems, "\n".join(problems)
    return imports


_FILES = project_files()
_MODULES = project_modules(_FILES)


@pytest.fixture(scope="module")
def imports() -> list[Import]:
    return all_imports()


# --------------------------------------------------------------------------- #
# The graph and its cycles
# --------------------------------------------------------------------------- #
def import_graph(imports: list[Import]) -> dict[str, dict[str, list[Import]]]:
    """importer -> imported module -> the statements behind the edge.

    An import of ``pkg.sub`` runs ``pkg/__init__`` first, so it is also an edge to ``pkg`` --
    unless the importer is inside ``pkg`` (``pkg`` is already being imported then: ``pkg``'s
    ``from .sub import X`` plus ``pkg.sub`` being imported is no cycle). An explicit import of
    ``pkg`` from inside ``pkg`` is a real statement and a real edge. A module importing itself
    is no edge, nor is an import under ``if TYPE_CHECKING:`` (never run). Imports inside
    functions are edges: they run, only later.
    """
    graph: dict[str, dict[str, list[Import]]] = defaultdict(lambda: defaultdict(list))
    for imp in imports:
        if imp.kind == "type-checking":
            continue
        parts = imp.target.split(".")
        targets = [imp.target] + [".".join(parts[:i]) for i in range(1, len(parts))
                                  if not _inside(imp.importer, ".".join(parts[:i]))]
        for target in targets:
            if target != imp.importer:
                graph[imp.importer][target].append(imp)
    return graph


def _inside(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def strongly_connected(graph: dict[str, object]) -> list[list[str]]:
    """Tarjan's strongly connected components (iterative), each sorted; ``graph`` maps a node
    to its successors (any iterable). Only the components that hold a cycle are returned: more
    than one node, or a node with an edge to itself."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    components: list[list[str]] = []
    nodes = set(graph) | {t for succ in graph.values() for t in succ}
    counter = 0
    for start in sorted(nodes):
        if start in index:
            continue
        work = [(start, iter(sorted(graph.get(start, ()))))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, successors = work[-1]
            for succ in successors:
                if succ not in index:
                    index[succ] = low[succ] = counter
                    counter += 1
                    stack.append(succ)
                    on_stack.add(succ)
                    work.append((succ, iter(sorted(graph.get(succ, ())))))
                    break
                if succ in on_stack:
                    low[node] = min(low[node], index[succ])
            else:
                work.pop()
                if work:
                    parent = work[-1][0]
                    low[parent] = min(low[parent], low[node])
                if low[node] == index[node]:
                    component = []
                    while True:
                        member = stack.pop()
                        on_stack.discard(member)
                        component.append(member)
                        if member == node:
                            break
                    if len(component) > 1 or node in graph.get(node, ()):
                        components.append(sorted(component))
    return sorted(components)


def a_cycle(graph: dict[str, object], component: list[str]) -> list[str]:
    """One cycle through the component's first node, as [a, b, ..., a] (breadth first: short)."""
    members = set(component)
    start = component[0]
    previous: dict[str, str] = {}
    frontier = [start]
    while frontier:
        following = []
        for node in frontier:
            for succ in sorted(graph.get(node, ())):
                if succ == start:
                    path = [node]
                    while path[-1] != start:
                        path.append(previous[path[-1]])
                    return [start] + path[::-1][1:] + [start] if node != start else [start, start]
                if succ in members and succ not in previous:
                    previous[succ] = node
                    following.append(succ)
        frontier = following
    raise AssertionError(f"no cycle through {start} in {component}")


def describe_cycles(graph: dict[str, dict[str, list[Import]]]) -> list[str]:
    """Each cycle of ``graph``: its modules, one concrete loop and the statements behind it."""
    lines = []
    for component in strongly_connected(graph):
        loop = a_cycle(graph, component)
        lines.append(f"import cycle among {', '.join(component)}: {' -> '.join(loop)}")
        for a, b in zip(loop, loop[1:]):
            for imp in graph[a][b]:
                via = "" if imp.target == b else f" (imports {imp.target}, which runs {b})"
                lines.append(f"    {a} -> {b}: {imp.where()}{via}")
    return lines


# --------------------------------------------------------------------------- #
# The tests of the tools themselves
# --------------------------------------------------------------------------- #
def test_cycle_detector_finds_a_cycle_and_only_cycles():
    assert strongly_connected({"a": ["b"], "b": ["a"]}) == [["a", "b"]]
    assert strongly_connected({"a": ["b"], "b": ["c"]}) == []
    assert strongly_connected({"a": ["a"]}) == [["a"]]
    graph = {"a": ["b"], "b": ["c"], "c": ["a", "d"], "d": ["e"], "e": ["d"], "f": ["a"]}
    assert strongly_connected(graph) == [["a", "b", "c"], ["d", "e"]]
    assert a_cycle(graph, ["a", "b", "c"]) == ["a", "b", "c", "a"]
    # deep chains do not hit the recursion limit (the detector is iterative)
    chain = {str(i): [str(i + 1)] for i in range(5000)}
    assert strongly_connected(chain) == []
    chain["5000"] = ["0"]
    assert strongly_connected(chain) == [sorted(str(i) for i in range(5001))]


def test_collector_sees_every_kind_of_import():
    modules = {"pkg", "pkg.sub", "pkg.other", "formats", "formats.telemetry", "top"}
    source = '''
import os
import numpy as np
import top
from formats import telemetry, not_a_module
from . import other
from .other import thing

def later():
    import formats.telemetry as t
    from .. import top as again

class K:
    from pkg import other as o
    def method(self):
        from pkg.other import x

if TYPE_CHECKING:
    from top import T
else:
    import top
'''
    found = collect_imports(source, "pkg.sub", modules)
    got = [(i.target, i.line, i.kind) for i in found]
    assert got == [("top", 4, "module"), ("formats.telemetry", 5, "module"), ("formats", 5, "module"),
                   ("pkg.other", 6, "module"), ("pkg.other", 7, "module"),
                   ("formats.telemetry", 10, "function"), ("top", 11, "function"),
                   ("pkg.other", 14, "module"), ("pkg.other", 16, "function"),
                   ("top", 19, "type-checking"), ("top", 21, "module")]
    assert found[5].where() == "<string>:10: import formats.telemetry as t (in a function)"
    # in a package's __init__, "." is the package itself
    init = collect_imports("from .sub import X\nfrom . import other, y\n", "pkg", modules,
                           is_package=True)
    assert [(i.target, i.line) for i in init] == [("pkg.sub", 1), ("pkg.other", 2), ("pkg", 2)]
    # a script in a folder without __init__ imports its siblings by their bare names
    script = collect_imports("import helper\nimport os\n", "tools.run",
                             {"tools", "tools.run", "tools.helper"}, script_folder="tools")
    assert [i.target for i in script] == ["tools.helper"]


def test_graph_counts_parent_packages_only_from_outside():
    modules = {"pkg", "pkg.sub", "app"}
    imports = (collect_imports("from .sub import X\n", "pkg", modules, is_package=True)
               + collect_imports("import os\n", "pkg.sub", modules)
               + collect_imports("from pkg.sub import X\n", "app", modules))
    graph = import_graph(imports)
    assert {a: sorted(b) for a, b in graph.items()} == {"pkg": ["pkg.sub"], "app": ["pkg", "pkg.sub"]}
    assert describe_cycles(graph) == []
    # but a submodule importing a name from its package's __init__ is a real cycle
    imports += collect_imports("from pkg import X\n", "pkg.sub", modules)
    lines = describe_cycles(import_graph(imports))
    assert lines[0] == "import cycle among pkg, pkg.sub: pkg -> pkg.sub -> pkg", lines
    assert any("<string>:1: from pkg import X" in line for line in lines), lines


def test_collector_reads_the_whole_project(imports):
    """A sanity check of the scan itself: it sees the packages, tools and function-level
    imports, so that the rules below are not vacuous."""
    assert {"rover_drive", "roversim.simulator", "autopilots.base", "tools.make_golden",
            "benchmarks.bench_server", "mission.inprocess"} <= set(_FILES)
    assert not any(name.startswith("tests") for name in _FILES)
    edges = {(i.importer, i.target, i.kind) for i in imports}
    assert ("autopilots.report", "autopilots.base", "module") in edges  # relative
    assert ("mission.inprocess", "roversim.simulator", "module") in edges
    assert ("tools.make_golden", "mission.inprocess", "function") in edges


def test_scan_of_a_project_on_disk_finds_its_cycle_and_its_bad_import(tmp_path):
    """The whole chain on files: a cycle through a function-level import, and a simulator
    importing the server, are both reported with file, line and statement."""
    files = {"pkg/__init__.py": "from .a import A\n",
             "pkg/a.py": "import os\nfrom pkg.b import B\nA = 1\n",
             "pkg/b.py": "B = 2\n\ndef late():\n    from . import a\n    return a\n",
             "roversim/__init__.py": "",
             "roversim/sim.py": "import numpy\nfrom server import rover_server\n",
             "server/__init__.py": "", "server/rover_server.py": "import pkg\n",
             "tests/test_x.py": "import pkg.b\n", "tools/t.py": "import helper\n",
             "tools/helper.py": "import pkg.a\n"}
    for name, text in files.items():
        (tmp_path / name).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / name).write_text(text)
    found = all_imports(tmp_path)
    assert not any(i.path.startswith("tests") for i in found)
    assert ("tools.t", "tools.helper") in {(i.importer, i.target) for i in found}
    lines = describe_cycles(import_graph(found))
    assert lines == ["import cycle among pkg.a, pkg.b: pkg.a -> pkg.b -> pkg.a",
                     "    pkg.a -> pkg.b: pkg/a.py:2: from pkg.b import B",
                     "    pkg.b -> pkg.a: pkg/b.py:4: from . import a (in a function)"], lines
    assert violations(found, {"roversim"}, allowed={"roversim", "formats"}) == [
        "roversim/sim.py:2: from server import rover_server  "
        "(roversim.sim imports server.rover_server)"]


# --------------------------------------------------------------------------- #
# The rules
# --------------------------------------------------------------------------- #
def top(module: str) -> str:
    return module.split(".")[0]


def violations(imports: list[Import], importers: set[str], allowed: set[str] | None = None,
               forbidden: set[str] | None = None) -> list[str]:
    """The imports by a module under one of ``importers`` (top-level names) of a project module
    outside ``allowed``, or inside ``forbidden``."""
    bad = []
    for imp in imports:
        if top(imp.importer) not in importers:
            continue
        target = top(imp.target)
        if (allowed is not None and target not in allowed) or (forbidden and target in forbidden):
            bad.append(f"{imp.where()}  ({imp.importer} imports {imp.target})")
    return bad


def test_roversim_imports_only_itself_and_formats(imports):
    # roversim/inprocess.py and roversim/mission.py (stubs that raise ImportError) import nothing
    # of the project, so they need no exception.
    bad = violations(imports, {"roversim"}, allowed={"roversim", "formats"})
    assert not bad, ("the simulator must not know the autopilot side (it may import only roversim "
                     "and formats):\n" + "\n".join(bad))


def test_autopilots_import_no_server_mission_simulator_or_cli(imports):
    bad = violations(imports, {"autopilots", "explorer"},
                     forbidden={"rover_drive", "server", "mission", "roversim", "liveview", "replay"})
    assert not bad, ("an autopilot must not import the CLI, the server, the missions, the "
                     "simulator, the live view or replay:\n" + "\n".join(bad))


def test_formats_import_nothing_of_the_project(imports):
    bad = violations(imports, {"formats"}, allowed={"formats"})
    assert not bad, "formats/ is shared by both sides and imports only itself:\n" + "\n".join(bad)


def test_only_tools_and_benchmarks_import_the_cli(imports):
    importers = {top(name) for name in _FILES} - {"tools", "benchmarks", "rover_drive"}
    bad = violations(imports, importers, forbidden={"rover_drive"})
    assert not bad, ("rover_drive.py is the command line only: nothing but tools/, benchmarks/ "
                     "and tests/ imports it:\n" + "\n".join(bad))


def test_server_imports_no_mission_cli_or_simulator(imports):
    bad = violations(imports, {"server"}, forbidden={"mission", "rover_drive", "roversim"})
    assert not bad, "server/ must not import mission, rover_drive or roversim:\n" + "\n".join(bad)


def test_no_import_cycles(imports):
    lines = describe_cycles(import_graph(imports))
    assert not lines, "import cycles between the project's modules:\n" + "\n".join(lines)
