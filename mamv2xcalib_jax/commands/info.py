"""`mamv2xcalib info`: the network's parameters per module and the total, without allocating them."""

from __future__ import annotations

import argparse

from mamv2xcalib_jax.config import override
from mamv2xcalib_jax.models.config import PRESETS, model_preset
from mamv2xcalib_jax.models.summary import abstract_variables, count, format_table

HELP = "print the network's parameter count per module (no memory is allocated)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--preset", default="paper", choices=sorted(PRESETS), help="model preset")
    parser.add_argument("--stage", type=int, default=2, choices=(1, 2), help="network stage")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="override ModelConfig fields, e.g. --set temporal=timesformer iters_stage2=1")
    parser.add_argument("--depth", type=int, default=2, help="module nesting levels to list")


def run(args: argparse.Namespace) -> int:
    config = override(model_preset(args.preset), args.set)
    variables = abstract_variables(config, args.stage)
    print(f"preset {args.preset}, stage {args.stage}, input {config.height}x{config.width}, "
          f"temporal {config.temporal}, cost volume {config.cost_volume}")
    print(format_table(variables["params"], args.depth))
    if "batch_stats" in variables:
        print(f"(BatchNorm statistics, not parameters: {count(variables['batch_stats']):,})")
    return 0
