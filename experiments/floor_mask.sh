#!/usr/bin/env bash
# Issue #18, one device call: what the per-step mask of a run's last chunk costs
# (train.Setup.mask_tail; every benchmark chunk is whole, so the variant drops it), against
# the layout before 2026-12-22 (base) and the new accelerator default (gather_unroll2) in
# the same run, bfloat16 at M = 16 and float32 at M = 15, then the profile without the mask.
# From the repository root, after the wheel setup line of ../shared/device/README.md:
#   OUT=$OUT bash experiments/floor_mask.sh
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=$PWD:${PYTHONPATH:-}
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv | tee $OUT/card.txt
V=gather_unroll2,gather_unroll2_nomask
timeout 130 python3 -m experiments.bench_train_floor --models=16 --dtype=bfloat16 --steps=500 --chunks=3 --variants=$V 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/mask_m16_bf16.log
timeout 130 python3 -m experiments.bench_train_floor --models=15 --dtype=float32 --steps=500 --chunks=3 --variants=$V 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/mask_m15_f32.log
timeout 90 python3 -m experiments.profile_train --models=16 --dtype=bfloat16 --steps=200 --variant=gather_unroll2_nomask --out=/tmp/prof_nomask 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/profile_nomask_bf16.md
# the new default layout as a run picks it on this card (its log line), one epoch of 3 models
timeout 70 python3 -m dvae_jax.main --config=configs/sweep.py --workdir=/tmp/default_layout --config.num_seeds=1 --config.num_epochs=1 --config.eval.disentanglement=False --config.eval.figures=False --config.eval.iso_executed=False --config.eval.task_space_tasks=0 2>&1 | grep -E 'chunks of|samples/s|Error' | tail -4 | tee $OUT/default_layout.log
