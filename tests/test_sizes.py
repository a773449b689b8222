"""The house's shape: no function over 80 lines and no class with more than 30 fields in the four packages.

Today's offenders are named below, to be emptied later (others are editing those files now); the list is
checked both ways, so a fixed one must leave it and a new one cannot join it unseen."""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("protocols", "firmware_emulator", "rig", "orient")
MAX_FUNCTION_LINES = 80
MAX_CLASS_FIELDS = 30

# (file, name): its size when listed
ALLOWED = {
    ("firmware_emulator/bench/world.py", "_step"): 124,
    ("firmware_emulator/ne1000.py", "_execute"): 118,
    ("firmware_emulator/prior_proscan.py", "ProScanOptions"): 38,
    ("orient/commands/train_detector.py", "run"): 91,
}


def offenders() -> dict[tuple[str, str], int]:
    """Functions (methods and nested ones too) over the line bound, classes with more annotated fields."""
    found: dict[tuple[str, str], int] = {}
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            rel = str(path.relative_to(ROOT))
            for node in ast.walk(ast.parse(path.read_text(), filename=rel)):
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    lines = node.end_lineno - node.lineno + 1
                    if lines > MAX_FUNCTION_LINES:
                        found[(rel, node.name)] = lines
                elif isinstance(node, ast.ClassDef):
                    n = sum(isinstance(b, ast.AnnAssign) for b in node.body)
                    if n > MAX_CLASS_FIELDS:
                        found[(rel, node.name)] = n
    return found


def test_no_function_over_80_lines_and_no_class_over_30_fields() -> None:
    new = {k: v for k, v in offenders().items() if k not in ALLOWED}
    assert not new, f"over {MAX_FUNCTION_LINES} lines / {MAX_CLASS_FIELDS} fields: {new}"


def test_the_allow_list_holds_only_today_s_offenders() -> None:
    now = offenders()
    fixed = sorted(k for k in ALLOWED if k not in now)
    assert not fixed, f"no longer over the bound: take {fixed} off the allow-list"
    assert not any(f.startswith("orient/orchestrator/") for f, _ in ALLOWED), "the orchestrator has no exception"
