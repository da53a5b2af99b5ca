#!/usr/bin/env bash
# One GPU call for this session's measurements, in order of value, each stage under its own
# time limit so that what ran comes back: the profile of the current training chunk
# (issue #18), the main layout levers against it in the same run, then the evaluation at
# study scale, host path against the vmapped device path (issue #16). From the repository
# root, after the wheel setup line of ../shared/device/README.md:
#   OUT=$OUT bash experiments/session_device.sh
#   STAGES=padded,sweep_bf16 OUT=$OUT bash experiments/session_device.sh   # the next ones
#   STAGES=suite OUT=$OUT bash experiments/session_device.sh   # the suite's first call, 4 layouts
# (sweep_bf16 / sweep_f32: ~9 / ~12 min of training, so a rerun on the same warm machine
# resumes the workdir; the run's own log has the times. SWEEP_S bounds each sweep stage,
# 580 s unless set; the sweeps checkpoint every CKPT_CHUNKS chunks, 20 unless set, so
# that a stage cut by its limit loses at most 10,000 steps; SWEEP_EXTRA is appended to
# their flags, e.g. SWEEP_EXTRA=--config.eval.device_padded_classifiers=True.)
# Done on an H200 on 2026-12-22 (train_gpu.md, evaluate_gpu.md): both sweeps end to end,
# the suite's two layouts, gather_unroll2 in bfloat16; then on an H100 the same day:
# curves,suite, levers2,cmdbuf (LEVERS_M=15,16) and ahead (the task-space compile ahead,
# since removed: no gain). Left: configs/sweep.py end to end on an H100 (sweep_f32 then
# sweep_f32 again, resuming; ~13 min) and study60 (60 models, ~5 min) on an H100.
# (curves: CURVES_EPOCHS, CURVES_CONFIG and CURVES_EXTRA change the run; on a CPU, e.g.
# CURVES_CONFIG=configs/tiny.py CURVES_EXTRA=--config.num_seeds=2 CURVES_EPOCHS=2.)
set -uo pipefail
export PYTHONUNBUFFERED=1 PYTHONPATH=$PWD:${PYTHONPATH:-}
log() { echo "== $(date -u +%H:%M:%S) $*"; }
STAGES=${STAGES:-profile,levers,evaluate}  # which stages, in this order
has() { [[ ",$STAGES," == *",$1,"* ]]; }
nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv > $OUT/card.txt
python3 -c "import sys, jax, flax, optax, orbax.checkpoint as o; print(sys.version.split()[0], 'jax', jax.__version__, 'flax', flax.__version__, 'optax', optax.__version__)" >> $OUT/card.txt
cat $OUT/card.txt
has profile && log "profile of the current chunk, M=16 bfloat16" && timeout 100 python3 -m experiments.profile_train --models=16 --dtype=bfloat16 --steps=200 --variant=base --out=/tmp/prof 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/profile_base_bf16.md
has levers && log "levers, M=16 bfloat16, against the current chunk" && timeout 170 python3 -m experiments.bench_train_floor --models=16 --dtype=bfloat16 --steps=500 --chunks=3 --variants=base,chunk_gather,flat_adam,all 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/levers_m16_bf16.log
has evaluate && log "evaluation at study scale, M=15, full grid" && timeout 150 python3 -m experiments.bench_evaluate --study=15 --host_models=1 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/evaluate_study_m15.log
# issue #16: SAP and explicitness, one solver per factor or one padded solver (fresh processes)
has padded && log "padded classifiers, M=1 and M=15" && timeout 200 bash -c "python3 -m experiments.bench_padded; python3 -m experiments.bench_padded --models=15" 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/padded.log
# issue #16: the 15-model suite's first call, metrics in turn / on threads / padded (fresh processes)
has suite && log "device suite first call, M=15: in turn, threads, padded, both" && timeout ${SUITE_S:-400} python3 -m experiments.bench_suite_first_call --models=15 --layouts=${SUITE_LAYOUTS:-1:0,0:0,1:1,0:1} 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/suite_first_call.log
# issue #18: the layout levers one by one and the two that keep the checkpoints (config fields);
# LEVERS_BF16 / LEVERS_F32 choose the variants of each dtype
has levers2 && log "levers one by one, M=${LEVERS_M:-16} bfloat16 and float32" && timeout ${LEVERS_S:-240} bash -c "python3 -m experiments.bench_train_floor --models=${LEVERS_M:-16} --dtype=bfloat16 --steps=500 --chunks=3 --variants=${LEVERS_BF16:-base,unroll2,chunk_gather,gather_unroll2}; python3 -m experiments.bench_train_floor --models=${LEVERS_M:-16} --dtype=float32 --steps=500 --chunks=3 --variants=${LEVERS_F32:-base,gather_unroll2}" 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/levers2_m16.log
# issue #18: XLA's command buffers for the current chunk: the default flags, every command
# type with graphs of any size, and command buffers off (each a fresh process, one call)
has cmdbuf && log "command buffers, M=16 bfloat16, base" && timeout ${CMDBUF_S:-200} bash -c 'for f in "" "--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,CONDITIONAL,WHILE --xla_gpu_graph_min_graph_size=1" "--xla_gpu_enable_command_buffer="; do XLA_FLAGS="$f" python3 -m experiments.bench_train_floor --models=16 --dtype=bfloat16 --steps=500 --chunks=3 --variants=base; done' 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/cmdbuf_m16_bf16.log
# issue #18: a changed default layout must keep a short run's loss curve within its seed noise:
# CURVES_EPOCHS (10) epochs of CURVES_CONFIG (configs/sweep.py) in the layout before 2026-12-22
# (per-step gather, unroll 1) and with the chunk gather + unroll 2 (since then the accelerator
# default), evaluation cut to its cheap stages, then the two curves compared
CURVE_FLAGS="--config.num_epochs=${CURVES_EPOCHS:-10} --config.eval.disentanglement=False --config.eval.figures=False --config.eval.iso_executed=False --config.eval.task_space_tasks=0 ${CURVES_EXTRA:-}"
has curves && log "loss curves, per-step gather + unroll 1 against chunk gather + unroll 2" && timeout ${CURVES_S:-500} bash -c "python3 -m dvae_jax.main --config=${CURVES_CONFIG:-configs/sweep.py} --workdir=runs/curves_base --config.batch_gather=step --config.scan_unroll=1 $CURVE_FLAGS && python3 -m dvae_jax.main --config=${CURVES_CONFIG:-configs/sweep.py} --workdir=runs/curves_gather_unroll2 --config.batch_gather=chunk --config.scan_unroll=2 $CURVE_FLAGS" 2>&1 | grep -E 'log.py|train.py|Error|error' | awk '!/samples\/s/ || ++n % 10 == 0' > $OUT/curves_train.log; has curves && python3 -m experiments.compare_loss_curves --a=runs/curves_base --b=runs/curves_gather_unroll2 --labels=base,gather_unroll2 --plot=$OUT/curves.png > $OUT/curves.md 2>&1; has curves && tail -3 $OUT/curves.md
# issues #16 and #18: the 15-model sweep end to end (training, then the whole evaluation)
has sweep_bf16 && log "configs/sweep.py end to end, bfloat16" && timeout ${SWEEP_S:-580} python3 -m dvae_jax.main --config=configs/sweep.py --workdir=runs/sweep_bf16 --config.dtype=bfloat16 --config.checkpoint_every_chunks=${CKPT_CHUNKS:-20} ${SWEEP_EXTRA:-} 2>&1 | grep -v -E 'orbax|checkpoint_manager|async_|atomicity|deleter|ocdbt|metadata' | awk '!/samples\/s/ || ++n % 50 == 0' > $OUT/sweep_bf16.log
has sweep_f32 && log "configs/sweep.py end to end, float32 (resumes runs/sweep_f32)" && timeout ${SWEEP_S:-580} python3 -m dvae_jax.main --config=configs/sweep.py --workdir=runs/sweep_f32 --config.checkpoint_every_chunks=${CKPT_CHUNKS:-20} ${SWEEP_EXTRA:-} 2>&1 | grep -v -E 'orbax|checkpoint_manager|async_|atomicity|deleter|ocdbt|metadata' | awk '!/samples\/s/ || ++n % 50 == 0' > $OUT/sweep_f32.log
# issue #16: the whole evaluation of 60 models (full grid), host path (one model) against the
# vmapped device path, first call and repeat
has study60 && log "evaluation at study scale, M=60, full grid" && timeout ${STUDY_S:-330} python3 -m experiments.bench_evaluate --study=60 --host_models=1 2>&1 | grep --line-buffered -v '^I1' | tee $OUT/evaluate_study_m60.log
# what a finished (or partly evaluated) sweep wrote, without its checkpoints (files back are few)
for d in sweep_bf16 sweep_f32; do has $d && [ -d runs/$d ] && tar czf $OUT/${d}_workdir.tar.gz --exclude=checkpoints --exclude=checkpoints_corrupt -C runs $d; done
log done
