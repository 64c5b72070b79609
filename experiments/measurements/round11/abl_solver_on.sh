#!/bin/bash
# Issue 10's missing ablation cell: the solver head with the flow loss, on the v1 benchmark (80 drives) as the other cells.
cd /work/main
date
.venv/bin/mamv2xcalib train --stage 1 --preset cpu --benchmark v1 --run-dir runs/abl_solver_on --max-steps 10000 --time-budget 80 --set model.rotation_head=solver train.flow_weight=0.5 > runs/abl_solver_on.log 2>&1
date
.venv/bin/mamv2xcalib eval --run-dir runs/abl_solver_on --benchmark v1 --benchmark-set seed=1 --split train --figures 0 --stage 1 --no-progress 2>&1 | tail -6
date
