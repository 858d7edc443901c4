"""The layers run one way (README "Layout"): models -> flight, io -> nodes -> cli.

Read from the source (every import statement, the ones inside functions too), so that a lazy
import running back up a layer fails here and not in a user's process without ROS.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "kinetosis_ros"

# What each layer may not import (package-relative module prefixes, and rclpy for the maths).
FORBIDDEN = {
    "models": ("kinetosis_ros.flight", "kinetosis_ros.io", "kinetosis_ros.nodes",
               "kinetosis_ros.cli", "rclpy"),
    "flight": ("kinetosis_ros.io", "kinetosis_ros.nodes", "kinetosis_ros.cli", "rclpy"),
    "io": ("kinetosis_ros.nodes", "kinetosis_ros.cli", "kinetosis_ros.flight"),
    "nodes": ("kinetosis_ros.cli",),
}
NODE_LINES_MAX = 250   # nodes are adapters: parameters, subscriptions, publishers, timers


def imported_modules(path):
    """Every module an ``import``/``from ... import`` in ``path`` names (absolute form)."""
    tree = ast.parse(path.read_text(), str(path))
    package = ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts[:-1])
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:   # relative: resolve against this module's package
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                names.append(".".join(base + ([node.module] if node.module else [])))
            else:
                names.append(node.module)
    return names


def _modules(layer):
    return sorted((PACKAGE / layer).rglob("*.py"))


@pytest.mark.parametrize("layer", sorted(FORBIDDEN))
def test_no_import_runs_back_up_the_layers(layer):
    bad = [f"{path.relative_to(PACKAGE)} imports {name}"
           for path in _modules(layer) for name in imported_modules(path)
           if any(name == f or name.startswith(f + ".") for f in FORBIDDEN[layer])]
    assert not bad, "\n".join(bad)


def test_nodes_are_thin_adapters():
    sizes = {path.name: len(path.read_text().splitlines()) for path in _modules("nodes")}
    too_long = {name: n for name, n in sizes.items() if n > NODE_LINES_MAX}
    assert not too_long, f"nodes over {NODE_LINES_MAX} lines (move ROS-free code down): {too_long}"


def test_the_checker_sees_a_forbidden_import(tmp_path, monkeypatch):
    """The scan itself: a lazy import inside a function is found, a relative one resolved."""
    fake = tmp_path / "kinetosis_ros" / "models"
    fake.mkdir(parents=True)
    module = fake / "x.py"
    module.write_text("def f():\n    import rclpy\n    from ..nodes import lifecycle\n")
    monkeypatch.setitem(globals(), "PACKAGE", tmp_path / "kinetosis_ros")
    assert imported_modules(module) == ["rclpy", "kinetosis_ros.nodes"]
