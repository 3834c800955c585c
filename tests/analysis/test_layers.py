"""analysis and report never reach into devices, sim, campaign or the CLI (they work on tables)."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[2] / "daq"
FORBIDDEN = {
    "analysis": ("daq.devices", "daq.sim", "daq.campaign", "daq.cli", "daq.agent", "daq.report",
                 "daq.transport", "daq.protocols"),
    "report": ("daq.devices", "daq.sim", "daq.campaign", "daq.cli", "daq.agent",
               "daq.transport", "daq.protocols"),
}


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_layer_imports_flow_downward(layer: str) -> None:
    offenders = []
    for path in (PACKAGE / layer).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            names = []
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            offenders += [f"{path.name}:{node.lineno} {n}" for n in names
                          if n.startswith(FORBIDDEN[layer])]
    assert offenders == []
