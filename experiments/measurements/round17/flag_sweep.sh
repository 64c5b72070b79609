#!/bin/bash
# Issue 14: XLA:CPU flags on the cpu preset's train step (data_parallel_step.py on one device), one run each
# with the baseline first and last. Result: flag_sweep.txt (an unknown flag aborts XLA: that line says so).
cd "$(dirname "$0")/../../.."
for flags in "" "--xla_cpu_enable_concurrency_optimized_scheduler=true" "--xla_cpu_experimental_ynn_fusion_type=" \
    "--xla_cpu_use_onednn=true" "--xla_cpu_use_xnnpack=true" "--xla_cpu_use_multi_output_fusion=true" \
    "--xla_cpu_scheduler_type=2" "--xla_cpu_enable_concurrency_optimized_scheduler=true --xla_cpu_experimental_ynn_fusion_type=" ""; do
  echo "## flags: [$flags] $(date +%T)"
  XLA_FLAGS="$flags" timeout 400 .venv/bin/python experiments/measurements/round17/data_parallel_step.py 25 2>&1 | tail -2
done
