"""House rules of agent/: small modules and functions, and no decision read back from the step log."""

from __future__ import annotations

import ast
from pathlib import Path

AGENT = Path(__file__).resolve().parents[1] / "agent"
MAX_MODULE_LINES, MAX_FUNCTION_LINES = 400, 60


def _modules() -> list[Path]:
    return sorted(AGENT.glob("*.py"))


def test_modules_and_functions_stay_small() -> None:
    too_long = []
    for path in _modules():
        source = path.read_text()
        if (n := len(source.splitlines())) > MAX_MODULE_LINES:
            too_long.append(f"{path.name}: {n} lines")
        for node in ast.walk(ast.parse(source)):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                length = (node.end_lineno or node.lineno) - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    too_long.append(f"{path.name}:{node.lineno} {node.name}: {length} lines")
    assert not too_long, too_long


def test_no_mode_reads_the_step_log() -> None:
    """Decisions read typed state: only the agent writes records, and no mode reads them."""
    readers = [p.name for p in _modules() if p.name.startswith("mode_") and ".records" in p.read_text()]
    assert not readers, readers
