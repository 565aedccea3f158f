#!/usr/bin/env bash
# The pipeline of most of policies/: APC (latent 32, 16, 64), APC w/o Re, apc32 with the paper's
# student, the PPO baseline and the land gait, as two parallel lanes of single-threaded processes
# (faster in total on 2 cores than one 2-thread run).
# Budgets are wall-time minutes on this project's 2-core machine (see policies/README.md).
# Usage: bash scripts/train_all.sh [extra train.py args]   (after bash scripts/setup.sh)
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/env.sh
mkdir -p runs
export OMP_NUM_THREADS=1
T="python scripts/train.py --threads 1 --quiet"
(
  # stage 1 stops at max_iterations (5000 = 30.7 M env steps: 3000 on Table I's commands, then 2000 with a
  # 20 % hold-station mix) or the budget, whichever comes first; stage 2 runs its 1300 iterations (its
  # learning-rate schedule) with the larger student, about 30-50 min beside the other lane (capped at
  # 75 min). Times as the shipped bundles were run: policies/README.md.
  $T --config apc32 --stage1-minutes "${APC_STAGE1_MIN:-70}" "$@"
  # apc32's stage 1 with other students: in this lane, after apc32, so that its stage 1 is finished
  $T --config apc32_wo_re "$@"   # the same 1300-iteration stage 2 without reconstruction
  $T --config apc32_paper_student "$@"   # the paper's own (smaller) student, for the comparison
) > runs/lane_a.log 2>&1 &
(
  $T --config ppo --stage1-minutes "${APC_STAGE1_MIN:-70}" "$@"   # the same 5000 iterations
  $T --config apc64 --stage1-minutes "${APC_ABLATION_STAGE1_MIN:-15}" "$@"   # stage 2: 300 iterations
  $T --config apc16 --stage1-minutes "${APC_ABLATION_STAGE1_MIN:-15}" "$@"   # stage 2: 300 iterations
  $T --config walk "$@"   # the land gait: 1200 PPO iterations, no stage 2 (capped at 100 min)
  $T --config walk_slope "$@"   # it fine-tuned on the slope from policies/walk: 400 iterations
) > runs/lane_b.log 2>&1 &
wait
echo "[train_all] done"
