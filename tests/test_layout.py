"""The import rules that keep the architecture's one-way flow: server and workers meet in `core`.

    sandbox  imports nothing of the project; of the rest only msgpack, RestrictedPython and the libraries
             a program may import
    core     imports nothing of server, web or worker
    worker   imports nothing of server or web
    server   imports nothing of worker, but for its command-line entry points (server/cli/)
    web      imports nothing of worker
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROJECT = ("core", "sandbox", "server", "web", "worker")
FORBIDDEN = {
    "sandbox": {"core", "server", "web", "worker"},
    "core": {"server", "web", "worker"},
    "worker": {"server", "web"},
    "server": {"worker"},
    "web": {"worker"},
}
ENTRY_POINTS = ("server/cli/",)  # may import any part, as `encore` starts them all


def imports_of(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module.split(".")[0])
    return names & set(PROJECT)


def modules() -> list[Path]:
    return sorted(p for package in PROJECT for p in (ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("path", modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_follow_the_one_way_flow(path):
    relative = str(path.relative_to(ROOT))
    if relative.startswith(ENTRY_POINTS):
        return
    package = relative.split("/")[0]
    crossing = imports_of(path) & FORBIDDEN[package]
    assert not crossing, f"{relative} imports {', '.join(sorted(crossing))}"


LIBRARIES = {"numpy", "scipy", "cv2", "matplotlib"}  # what programs and analysis code may import (sandbox/policy.py)


def test_the_sandbox_needs_only_the_standard_library_its_wire_format_and_the_importable_libraries():
    import sys

    allowed = set(sys.stdlib_module_names) | {"msgpack", "RestrictedPython", "sandbox"} | LIBRARIES
    for path in (ROOT / "sandbox").rglob("*.py"):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                roots = {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                roots = {node.module.split(".")[0]}
            else:
                continue
            assert roots <= allowed, f"{path.relative_to(ROOT)} imports {roots - allowed}"
