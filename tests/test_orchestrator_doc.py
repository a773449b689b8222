"""docs/orchestrator.md matches the code: its diagram is the machine's, its table names every state."""

from __future__ import annotations

import re
from pathlib import Path

from orient.orchestrator.machine import OrientationMachine, mermaid
from orient.orchestrator.settings import SECTIONS

DOC = Path(__file__).resolve().parents[1] / "docs" / "orchestrator.md"


def test_the_page_shows_the_machine_s_own_diagram() -> None:
    text = DOC.read_text()
    block = re.search(r"```mermaid\n(.*?)\n```", text, re.S)
    assert block and block.group(1) == mermaid(), "regenerate the diagram: orient.orchestrator.machine.mermaid()"


def test_the_table_names_every_state_and_every_settings_section() -> None:
    text = DOC.read_text()
    rows = set(re.findall(r"^\| `(\w+)` \|", text, re.M))
    assert rows == {s.id for s in OrientationMachine.states}
    for section in SECTIONS:
        assert f"`{section}`" in text, section
