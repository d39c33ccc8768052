"""The layers depend one way, package-wide: every module's imports are walked (ast), not a list of known ones.

* ``ibrl.core`` imports nothing of ibrl above it, and no gymnasium, Hydra or
  omegaconf at import time (module level);
* ``ibrl.metrics`` and ``ibrl.agents`` never import ``ibrl.envs`` or ``ibrl.experiment``;
* ``ibrl.envs`` never imports ``ibrl.experiment``;
* only ``ibrl.experiment`` imports Hydra or omegaconf (anywhere);
* and, in a fresh interpreter, ``import ibrl.core`` loads no gymnasium.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "ibrl"
MODULES = sorted(p for p in PACKAGE.rglob("*.py"))
ABOVE = {"core": ("ibrl.metrics", "ibrl.agents", "ibrl.envs", "ibrl.experiment"),
         "metrics": ("ibrl.agents", "ibrl.envs", "ibrl.experiment"),
         "agents": ("ibrl.envs", "ibrl.experiment"),
         "envs": ("ibrl.experiment",)}
HYDRA = ("hydra", "omegaconf")


def layer_of(path: Path) -> str:
    parts = path.relative_to(PACKAGE).parts
    return parts[0] if len(parts) > 1 else "top"


def imports(path: Path, module_level_only: bool = False, package: str | None = None) -> list[tuple[int, str]]:
    """``(line, module)`` of every import in the file (``from . import x`` resolved against the package)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    if package is None:
        package = ".".join(("ibrl", *path.relative_to(PACKAGE).parts[:-1]))
    nodes = ast.walk(tree)
    if module_level_only:
        # statements run at import: the module body, and bodies of top-level if/try/with blocks
        nodes, todo = [], list(tree.body)
        while todo:
            node = todo.pop()
            nodes.append(node)
            if isinstance(node, (ast.If, ast.Try, ast.With)):
                for field in ("body", "orelse", "finalbody", "handlers"):
                    todo.extend(getattr(node, field, []))
            if isinstance(node, ast.ExceptHandler):
                todo.extend(node.body)
    found = []
    for node in nodes:
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                found.append((node.lineno, ".".join(base + ([node.module] if node.module else []))))
            else:
                found.append((node.lineno, node.module))
    return found


def test_the_walk_sees_every_subpackage():
    assert {layer_of(p) for p in MODULES} >= {"core", "metrics", "agents", "envs", "experiment"}
    assert len(MODULES) > 40


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PACKAGE)))
def test_module_respects_the_layers(path):
    layer = layer_of(path)
    problems = []
    for line, module in imports(path):
        if any(module == m or module.startswith(m + ".") for m in ABOVE.get(layer, ())):
            problems.append(f"line {line}: {layer} imports {module}")
        if layer != "experiment" and module.split(".")[0] in HYDRA:
            problems.append(f"line {line}: only ibrl.experiment may import {module}")
    if layer == "core":
        for line, module in imports(path, module_level_only=True):
            if module.split(".")[0] == "gymnasium":
                problems.append(f"line {line}: core imports gymnasium at import time")
    assert not problems, f"{path.relative_to(PACKAGE)}: " + "; ".join(problems)


def test_the_walk_finds_imports_in_functions_and_relative_ones(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("import numpy\nfrom ..envs import khepera\ntry:\n    import gymnasium\nexcept ImportError:\n"
                     "    pass\ndef f():\n    import omegaconf\n")
    everywhere = [m for _, m in imports(probe, package="ibrl.agents")]
    assert everywhere == ["numpy", "ibrl.envs", "gymnasium", "omegaconf"] or set(everywhere) == {
        "numpy", "ibrl.envs", "gymnasium", "omegaconf"}
    at_import = {m for _, m in imports(probe, module_level_only=True, package="ibrl.agents")}
    assert at_import == {"numpy", "ibrl.envs", "gymnasium"}


def test_import_ibrl_core_loads_no_gymnasium_nor_hydra():
    code = ("import sys, ibrl.core, ibrl.metrics, ibrl.agents; "
            "print(sorted(m for m in ('gymnasium', 'hydra', 'omegaconf', 'ibrl.envs', 'ibrl.experiment') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_import_ibrl_still_registers_the_envs_with_gymnasium():
    for code in ("import ibrl, gymnasium; gymnasium.make('ibrl/Tiger-v0')",
                 "import gymnasium, ibrl; gymnasium.make('ibrl/Tiger-v0')"):
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
