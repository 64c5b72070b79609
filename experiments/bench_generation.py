"""Generation time of the named synthetic benchmarks, per frame, on this machine.

    python experiments/bench_generation.py --presets v1 randomised --scenes 8 --frames-per-scene 8 --workers 1

Writes each benchmark into a temporary folder and prints, per preset: wall and CPU seconds per
frame (CPU: this process and its workers, so it is less sensitive to other load than the wall
time) and what that implies for ``--target-scenes`` scenes on ``--target-cores`` cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import tempfile
import time

from mamv2xcalib_jax.synthetic.config import BENCHMARK_PRESETS, benchmark_preset
from mamv2xcalib_jax.synthetic.writer import generate


def _cpu_seconds() -> float:
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=sorted(BENCHMARK_PRESETS), choices=sorted(BENCHMARK_PRESETS))
    parser.add_argument("--scenes", type=int, default=8)
    parser.add_argument("--frames-per-scene", type=int, default=8)
    parser.add_argument("--workers", type=int, default=1)
    parser.add_argument("--target-scenes", type=int, default=320)
    parser.add_argument("--target-cores", type=int, default=2)
    args = parser.parse_args()
    for name in args.presets:
        config = dataclasses.replace(benchmark_preset(name), scenes=args.scenes, frames_per_scene=args.frames_per_scene)
        with tempfile.TemporaryDirectory() as out:
            cpu, wall = _cpu_seconds(), time.perf_counter()
            summary = generate(out, config, progress=False, workers=args.workers)
            cpu, wall = _cpu_seconds() - cpu, time.perf_counter() - wall
        frames = summary.frames
        target = args.target_scenes * config.frames_per_scene
        print(f"{name}: {frames} frames ({args.scenes} x {args.frames_per_scene}, pixel budget {config.width}x{config.height}, "
              f"{args.workers} worker(s)): wall {wall / frames:.3f} s/frame, CPU {cpu / frames:.3f} s/frame, "
              f"{summary.points_per_frame:.0f} points/frame; {target} frames on {args.target_cores} cores at this CPU "
              f"cost: {cpu / frames * target / args.target_cores / 60:.1f} min")


if __name__ == "__main__":
    main()
