#!/usr/bin/env bash
# Round 26: the cpu preset's train step with and without the YNNPACK-fusion flag, three alternated pairs (ab_ynn_flag.txt).
cd "$(dirname "$0")/../../.."
for i in 1 2 3; do
  for f in "" "--xla_cpu_experimental_ynn_fusion_type="; do
    echo "flag [$f] $(XLA_FLAGS=$f .venv/bin/python -m experiments.profile_whole_step --steps 40 --traced 1 2>&1 | grep 'train step:')"
  done
done
