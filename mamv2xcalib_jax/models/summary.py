"""Parameter counts per module, from ``jax.eval_shape`` of the initialiser: even the paper
preset costs no memory."""

from __future__ import annotations

import math

import jax

from mamv2xcalib_jax.models.config import ModelConfig
from mamv2xcalib_jax.models.network import init_variables


def abstract_variables(config: ModelConfig, stage: int) -> dict:
    """The variable tree of the stage-``stage`` network as ``jax.ShapeDtypeStruct`` leaves."""
    return jax.eval_shape(lambda key: init_variables(config, stage, key), jax.random.key(0))


def count(tree) -> int:
    """Number of scalars in a tree of arrays or shape structs."""
    return sum(math.prod(leaf.shape) for leaf in jax.tree_util.tree_leaves(tree))


def parameter_table(params: dict, depth: int = 2) -> list[tuple[str, int]]:
    """(module path, parameter count) rows, down to ``depth`` levels, each parent before its children."""
    rows: list[tuple[str, int]] = []

    def visit(tree: dict, prefix: str, level: int) -> None:
        for name in tree:
            path = f"{prefix}{name}"
            rows.append((path, count(tree[name])))
            if level < depth and isinstance(tree[name], dict) and len(tree[name]) > 1:
                visit(tree[name], path + "/", level + 1)

    visit(params, "", 1)
    return rows


def format_table(params: dict, depth: int = 2) -> str:
    """The parameter table as aligned text, ending with the total."""
    rows = parameter_table(params, depth) + [("total", count(params))]
    width = max(len("  " * p.count("/") + p.rsplit("/", 1)[-1]) for p, _ in rows)
    lines = [f"{'module':<{width}}  {'parameters':>12}"]
    for path, n in rows:
        label = "  " * path.count("/") + path.rsplit("/", 1)[-1]
        lines.append(f"{label:<{width}}  {n:>12,}")
    return "\n".join(lines)
