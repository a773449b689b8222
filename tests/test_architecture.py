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
