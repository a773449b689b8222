"""The import rules of design/architecture.md, enforced on the source tree."""

from __future__ import annotations

import ast
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocols", "firmware_emulator", "rig", "orient")
# The one module that wires an emulated rig together (ports, camera, clock).
WIRING_MODULES = {"rig/emulated.py"}
# Modules through which a codec could do I/O.
IO_MODULES = {
    "os", "io", "sys", "socket", "select", "selectors", "subprocess", "pathlib", "shutil",
    "termios", "tty", "pty", "fcntl", "serial", "threading", "asyncio", "tempfile", "glob",
}
IO_BUILTINS = {"open", "print", "input"}


def _sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


def _imports(path: Path) -> list[tuple[int, str]]:
    """Absolute names of every module `path` imports, with their line numbers."""
    tree = ast.parse(path.read_text(), filename=str(path))
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    package_parts = parts[:-1] if path.name != "__init__.py" else parts
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package_parts[: len(package_parts) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.append((node.lineno, name))
    return found


def _top(name: str) -> str:
    return name.split(".")[0]


def test_packages_exist() -> None:
    for package in PACKAGES:
        assert (ROOT / package / "__init__.py").is_file(), package


@pytest.mark.parametrize("path", _sources("firmware_emulator"), ids=lambda p: str(p.relative_to(ROOT)))
def test_firmware_emulator_knows_only_the_wire(path: Path) -> None:
    bad = [(line, name) for line, name in _imports(path) if _top(name) in {"rig", "orient"}]
    assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


@pytest.mark.parametrize(
    "path", _sources("rig") + _sources("orient"), ids=lambda p: str(p.relative_to(ROOT))
)
def test_only_the_wiring_module_imports_the_emulators(path: Path) -> None:
    rel = str(path.relative_to(ROOT))
    if rel in WIRING_MODULES:
        return
    bad = [(line, name) for line, name in _imports(path) if _top(name) == "firmware_emulator"]
    assert not bad, f"{rel} imports {bad}; only {sorted(WIRING_MODULES)} may"


def test_rig_never_imports_orient() -> None:
    for path in _sources("rig"):
        bad = [(line, name) for line, name in _imports(path) if _top(name) == "orient"]
        assert not bad, f"{path.relative_to(ROOT)} imports {bad}"


@pytest.mark.parametrize("path", _sources("protocols"), ids=lambda p: str(p.relative_to(ROOT)))
def test_protocols_are_pure_standard_library_codecs(path: Path) -> None:
    rel = path.relative_to(ROOT)
    for line, name in _imports(path):
        top = _top(name)
        assert top == "protocols" or top in sys.stdlib_module_names or top == "__future__", (
            f"{rel}:{line} imports {name}: protocols may use the standard library only"
        )
        assert top not in IO_MODULES, f"{rel}:{line} imports {name}: protocols do no I/O"
    tree = ast.parse(path.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name):
            assert node.func.id not in IO_BUILTINS, f"{rel}:{node.lineno} calls {node.func.id}()"


def test_wiring_module_is_the_only_exception() -> None:
    """Keep the list honest: every named wiring module exists once it is written."""
    for rel in WIRING_MODULES:
        path = ROOT / rel
        if path.exists():
            assert any(_top(n) == "firmware_emulator" for _, n in _imports(path))


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _import_graph() -> dict[str, set[str]]:
    """{module: modules of the four packages it imports}, every import counted (inside functions too: an
    import written inside a function to dodge a circle is still a circle). `from pkg import name` counts as an
    import of `pkg.name` when that is a module, else of `pkg`."""
    modules = {_module_name(p): p for package in PACKAGES for p in _sources(package)}
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        package_parts = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
        edges: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, ast.Import):
                edges |= {a.name for a in node.names if a.name in modules}
            elif isinstance(node, ast.ImportFrom):
                base_parts = package_parts[: len(package_parts) - node.level + 1] if node.level else []
                base = ".".join(base_parts + ([node.module] if node.module else []))
                for alias in node.names:
                    if f"{base}.{alias.name}" in modules:
                        edges.add(f"{base}.{alias.name}")
                    elif base in modules:
                        edges.add(base)
        edges.discard(name)
        graph[name] = edges
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    out: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10_000))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_circle_in_the_four_packages() -> None:
    """A package's __init__ importing its own modules is not a circle of files, and a module importing its
    package's __init__ (for a name it re-exports) would be one: counted as it is."""
    graph = _import_graph()
    circles = _cycles({m: {t for t in e if not m.startswith(t + ".")} for m, e in graph.items()})
    assert not circles, f"import circles: {circles}"


# orient/orchestrator drawn as floors, bottom first: a module imports only from its own floor or below.
ORCHESTRATOR_FLOORS = [
    ("ground: the context, its settings, the observers", {"context", "observer", "settings", "tuning"}),
    ("models: judgments and shapes on the context alone", {"turn_check", "zona3d", "zona_model"}),
    ("primitives: observe, command the tip, retract, the safe state", {"primitives"}),
    ("the states' work", {"refocus", "focus_search", "surface_focus", "settle", "cycle",
                          "search"}),
    ("the states' steps and the summary", {"steps", "summary"}),
    ("the machine", {"machine"}),
    ("the entry points", {"api", "__init__"}),
]


def test_every_orchestrator_module_is_on_a_floor() -> None:
    placed = set().union(*(mods for _, mods in ORCHESTRATOR_FLOORS))
    present = {p.stem for p in (ROOT / "orient" / "orchestrator").glob("*.py")}
    assert present == placed, f"not on a floor: {sorted(present - placed)}; gone: {sorted(placed - present)}"


def test_no_import_runs_up_the_orchestrator_s_floors() -> None:
    floor = {f"orient.orchestrator.{m}" if m != "__init__" else "orient.orchestrator": i
             for i, (_, mods) in enumerate(ORCHESTRATOR_FLOORS) for m in mods}
    graph = _import_graph()
    bad = [(m, t, ORCHESTRATOR_FLOORS[floor[m]][0], ORCHESTRATOR_FLOORS[floor[t]][0])
           for m in floor for t in graph.get(m, ()) if t in floor and floor[t] > floor[m]]
    assert not bad, f"imports up a floor (module, imported, its floor, the imported's floor): {bad}"


def test_no_private_name_crosses_files_in_the_orchestrator() -> None:
    """`steps._lost`, `focus_search._look_at`: a name with a leading underscore is its module's own."""
    bad = []
    for path in (ROOT / "orient" / "orchestrator").glob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                bad += [(path.name, node.lineno, a.name) for a in node.names
                        if a.name.startswith("_") and a.name != "__future__" and node.module != "__future__"]
            elif isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name) and node.attr.startswith("_") \
                    and not node.attr.startswith("__") and node.value.id not in {"self", "cls"}:
                bad.append((path.name, node.lineno, f"{node.value.id}.{node.attr}"))
    assert not bad, f"private names used across files: {bad}"


def test_orient_bench_imports_only_packaged_code() -> None:
    """`orient bench` loads the installed `benchmarks` package, never the source root put on sys.path."""
    text = (ROOT / "orient" / "commands" / "bench.py").read_text()
    assert "sys.path" not in text
    import tomllib

    include = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]["include"]
    assert "benchmarks*" in include
    studies = {"lookalike_study", "stage2_offline", "search_psi_trace"}
    assert not {p.stem for p in (ROOT / "benchmarks").glob("*.py")} & studies, "studies live in studies/, not benchmarks/"
