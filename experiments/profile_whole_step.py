"""Where the time of the real, whole train step goes: a ``jax.profiler`` trace, op by op.

Builds the training's own jitted step (``training.step.make_train_step``) for a preset's experiment
config and times it on real batches of a benchmark, then traces ``--traced`` steps with
``jax.profiler`` and sums the trace's per-op times by the part of the network each op belongs to.
An op's part is read off the compiled HLO's metadata: the Flax module in its ``op_name``
(``rgb_encoder``, ``gru``, ...) or, outside any module, the innermost function of this project on
its stack (``depth_map``, ``sequence_loss``, ...; optax's ops are "optimiser");
``transpose(`` in the name marks the backward pass.
It also times the batch loader alone (one thread, no prefetch), the host's share of each step.

Run (from the project root): ``.venv/bin/python -m experiments.profile_whole_step [--preset cpu]
[--data DIR] [--steps 30] [--traced 10] [--set field=value ...]``. The numbers are in
experiments/RESULTS.md ("Round 12").
"""

from __future__ import annotations

import argparse
import collections
import gzip
import json
import re
import statistics
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from mamv2xcalib_jax.datasets import load_split_frames, resolve_data_root
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.models.network import build_model, init_variables
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.training.optimizer import make_optimizer
from mamv2xcalib_jax.training.state import create_train_state
from mamv2xcalib_jax.training.step import make_train_step

# Flax modules named in op metadata, most specific first.
MODULE_PARTS = ("rgb_encoder", "context_encoder", "depth_encoder", "motion_encoder", "gru", "flow_head",
                "confidence_head", "stage1_head", "update_block")
_INSTRUCTION = re.compile(r"^\s*(?:ROOT )?%?([\w.\-]+) = .*?metadata=\{([^}]*)\}")


def _table(hlo_text: str, title: str) -> dict[int, str]:
    """One of the HLO text's trailing tables (FileNames, FunctionNames, FileLocations, StackFrames)."""
    start = hlo_text.find(f"\n{title}\n")
    if start < 0:
        return {}
    rows = {}
    for line in hlo_text[start + len(title) + 2 :].splitlines():
        match = re.match(r"^(\d+) (.*)$", line)
        if not match:
            break
        rows[int(match.group(1))] = match.group(2).strip('"')
    return rows


def _project_functions(hlo_text: str):
    """stack_frame_id -> the innermost function of this project (or optax) on that stack, or None."""
    files, functions = _table(hlo_text, "FileNames"), _table(hlo_text, "FunctionNames")
    locations = {k: dict(re.findall(r"(\w+)=(\d+)", v)) for k, v in _table(hlo_text, "FileLocations").items()}
    frames = {k: dict(re.findall(r"(\w+)=(\d+)", v)) for k, v in _table(hlo_text, "StackFrames").items()}

    def resolve(frame_id: int) -> str | None:
        seen = set()
        while frame_id in frames and frame_id not in seen:
            seen.add(frame_id)
            location = locations.get(int(frames[frame_id]["file_location_id"]), {})
            file = files.get(int(location.get("file_name_id", 0)), "")
            if "mamv2xcalib_jax" in file or "optax" in file:
                name = functions.get(int(location.get("function_name_id", 0)), "?")
                return "optimiser" if "optax" in file else name.split(".<locals>.")[-1]
            frame_id = int(frames[frame_id].get("parent_frame_id", 0))
        return None

    return resolve


def op_parts(hlo_text: str) -> dict[str, str]:
    """Instruction name -> "part, forward|backward" from a compiled module's HLO text: the Flax module
    in the op's name, else the innermost function of this project that made it."""
    resolve = _project_functions(hlo_text)
    parts = {}
    for line in hlo_text.splitlines():
        match = _INSTRUCTION.match(line)
        if not match:
            continue
        name, metadata = match.groups()
        op_name = re.search(r'op_name="([^"]*)"', metadata)
        frame = re.search(r"stack_frame_id=(\d+)", metadata)
        op_name = op_name.group(1) if op_name else ""
        part = next((m for m in MODULE_PARTS if f"/{m}/" in op_name or op_name.endswith(f"/{m}")), None)
        if part is None:
            part = (resolve(int(frame.group(1))) if frame else None) or "other"
        parts[name] = f"{part}, {'backward' if 'transpose(' in op_name else 'forward'}"
    return parts


def traced_op_seconds(step_fn, state, batches: list, trace_dir: Path, learning_rate: float):
    """Runs ``step_fn`` over ``batches`` under the profiler; returns (state, {op name: seconds})."""
    with jax.profiler.trace(str(trace_dir), create_perfetto_trace=True):
        for batch in batches:
            state, _ = step_fn(state, batch, learning_rate)
        jax.block_until_ready(state)
    trace = json.load(gzip.open(next(trace_dir.rglob("*.trace.json.gz"))))
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    seconds = collections.Counter()
    for event in events:
        if event.get("ph") == "X":
            seconds[event["name"]] += event.get("dur", 0.0) / 1e6
    return state, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--data", type=Path, default=None, help="benchmark folder (default: the default benchmark)")
    parser.add_argument("--cache-dir", type=Path, default=Path("data_cache"))
    parser.add_argument("--steps", type=int, default=30, help="timed steps (after two warm-up steps)")
    parser.add_argument("--traced", type=int, default=10, help="steps under the profiler")
    parser.add_argument("--top", type=int, default=25, help="the slowest ops listed")
    parser.add_argument("--set", nargs="*", default=[], help="ExperimentConfig overrides (model.x=..., data.x=...)")
    args = parser.parse_args()
    config = experiment_preset(args.preset, 1, args.set)
    root = resolve_data_root(args.data, args.cache_dir)
    frames = load_split_frames(root, "train")
    loader = BatchLoader(frames, config.data, "train", config.train.seed, config.train.max_deg)
    count = args.steps + args.traced + 2
    start = time.perf_counter()
    batches = [loader.batch(step) for step in range(count)]
    loader_s = (time.perf_counter() - start) / count
    loader.close()
    batches = [jax.device_put(batch) for batch in batches]

    model = build_model(config.model, 1)
    optimizer = make_optimizer(config.train)
    state = create_train_state(init_variables(config.model, 1, jax.random.key(0)), optimizer, jax.random.key(1))
    step_fn = make_train_step(model, config, optimizer)
    start = time.perf_counter()
    compiled = step_fn.lower(state, batches[0], config.train.learning_rate).compile()
    compile_s = time.perf_counter() - start
    parts = op_parts(compiled.as_text())
    for batch in batches[:2]:
        state, _ = step_fn(state, batch, config.train.learning_rate)
    jax.block_until_ready(state)
    times = []
    for batch in batches[2 : 2 + args.steps]:
        start = time.perf_counter()
        state, _ = step_fn(state, batch, config.train.learning_rate)
        jax.block_until_ready(state)
        times.append(time.perf_counter() - start)
    step_s = statistics.median(times)
    with tempfile.TemporaryDirectory() as trace_dir:
        state, op_seconds = traced_op_seconds(step_fn, state, batches[2 + args.steps :], Path(trace_dir),
                                              config.train.learning_rate)

    by_part = collections.Counter()
    for name, seconds in op_seconds.items():
        if name in parts:
            by_part[parts[name]] += seconds / args.traced
    total = sum(by_part.values())
    print(f"{args.preset} preset, batch {config.data.batch_size}, {config.model.height}x{config.model.width}, "
          f"{config.model.iters(1)} iterations, head {config.model.rotation_head}, {jax.device_count()} device(s)")
    print(f"train step: median {step_s * 1e3:.1f} ms over {args.steps} steps ({1 / step_s:.2f} steps/s), "
          f"compile {compile_s:.1f} s; batch loader alone {loader_s * 1e3:.1f} ms per batch (one thread)")
    print(f"traced ops: {total * 1e3:.1f} ms per step in {len(op_seconds)} named events "
          f"({total / step_s:.0%} of the step; the rest is dispatch and threads waiting)")
    print(f"{'part':<44} {'ms/step':>8} {'share':>6}")
    for part, seconds in by_part.most_common():
        print(f"{part:<44} {seconds * 1e3:>8.2f} {seconds / total:>6.1%}")
    print("top ops:")
    ranked = sorted(((s / args.traced, n) for n, s in op_seconds.items() if n in parts), reverse=True)[: args.top]
    for seconds, name in ranked:
        print(f"  {seconds * 1e3:7.2f} ms  {name:<40} {parts[name]}")


if __name__ == "__main__":
    main()
