"""The package's import rules, read from the source: no arrow from training to evaluation or back,
none from a lower layer up to the commands, and configs that import no I/O library."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parents[1] / "mamv2xcalib_jax"


def _imports() -> dict[str, set[str]]:
    """module name -> the mamv2xcalib_jax modules it imports (at any depth in the file)."""
    graph = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        module = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mamv2xcalib_jax"):
                found.add(node.module)
            elif isinstance(node, ast.Import):
                found.update(a.name for a in node.names if a.name.startswith("mamv2xcalib_jax"))
        graph[module] = found
    return graph


def _in(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


GRAPH = _imports()


@pytest.mark.parametrize("source, forbidden", [
    ("mamv2xcalib_jax.training", "mamv2xcalib_jax.evaluation"),
    ("mamv2xcalib_jax.evaluation", "mamv2xcalib_jax.training"),
    ("mamv2xcalib_jax.inference", "mamv2xcalib_jax.training"),
    ("mamv2xcalib_jax.inference", "mamv2xcalib_jax.evaluation"),
    ("mamv2xcalib_jax.readers", "mamv2xcalib_jax.pipeline"),
    ("mamv2xcalib_jax.geometry", "mamv2xcalib_jax.pipeline"),
    ("mamv2xcalib_jax.models", "mamv2xcalib_jax.training"),
])
def test_no_import_crosses_the_layers(source, forbidden):
    crossing = {m: sorted(i for i in imports if _in(i, forbidden))
                for m, imports in GRAPH.items() if _in(m, source)}
    assert not {m: i for m, i in crossing.items() if i}


def test_every_import_names_a_module_that_exists():
    missing = {m: sorted(i for i in imports if i not in GRAPH) for m, imports in GRAPH.items()}
    assert not {m: i for m, i in missing.items() if i}


def test_only_the_cli_imports_the_commands():
    importers = {m for m, imports in GRAPH.items()
                 if not _in(m, "mamv2xcalib_jax.commands") and any(_in(i, "mamv2xcalib_jax.commands") for i in imports)}
    assert importers <= {"mamv2xcalib_jax.cli"}


def test_the_graph_has_no_cycle():
    graph = {m: {i for i in imports if i in GRAPH} for m, imports in GRAPH.items()}
    state: dict[str, int] = {}

    def visit(module: str, path: list[str]) -> None:
        state[module] = 1
        for target in graph[module]:
            if target == module or _in(module, target):  # a package's own __init__ re-exports
                continue
            if state.get(target) == 1:
                raise AssertionError(" -> ".join(path + [target]))
            if target not in state:
                visit(target, path + [target])
        state[module] = 2

    for module in graph:
        if module not in state:
            visit(module, [module])


def test_importing_the_configs_imports_no_io_library():
    code = ("import sys; import mamv2xcalib_jax.experiment, mamv2xcalib_jax.pipeline.config; "
            "print(sorted(m for m in ('cv2', 'pypcd4', 'orbax') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=PACKAGE.parent).stdout.strip()
    assert out == "[]"
