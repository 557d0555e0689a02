"""The ROS shell stays thin: each node file is at most 250 lines and no function in it is
over 60 (the policy lives in runtime/ and records/, the wiring in small ros/ modules)."""

from __future__ import annotations

import ast

import pytest

from tests.support.deploy import ROOT

NODE_FILES = ("etoc_agent/ros/supervisor_node.py", "etoc_agent/ros/agent_node.py")
MAX_FILE_LINES = 250
MAX_FUNCTION_LINES = 60


def long_functions(source: str, limit: int = MAX_FUNCTION_LINES) -> list[str]:
    """``name: n lines`` for each function (nested ones too) over ``limit`` lines,
    counted from its ``def`` line to its last line (lineno..end_lineno)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            assert node.end_lineno is not None
            lines = node.end_lineno - node.lineno + 1
            if lines > limit:
                found.append(f"{node.name}: {lines} lines")
    return found


@pytest.mark.parametrize("rel", NODE_FILES)
def test_a_node_file_is_short(rel: str):
    lines = len((ROOT / rel).read_text().splitlines())
    assert lines <= MAX_FILE_LINES, f"{rel}: {lines} lines (at most {MAX_FILE_LINES})"


@pytest.mark.parametrize("rel", NODE_FILES)
def test_no_function_of_a_node_file_is_long(rel: str):
    assert long_functions((ROOT / rel).read_text()) == [], rel


def test_the_function_check_catches_a_long_one():
    body = "".join(f"    x{k} = {k}\n" for k in range(MAX_FUNCTION_LINES))
    source = f"class A:\n    def short(self):\n        pass\n\n    def long(self):\n{body}"
    source = source.replace("\n    x", "\n        x")
    assert long_functions(source) == [f"long: {MAX_FUNCTION_LINES + 1} lines"]
    assert long_functions(source, limit=MAX_FUNCTION_LINES + 1) == []
