#!/usr/bin/env bash
# Table 3's GPU half in one device call: train the sweep, export its parameters to $OUT.
#
#   OUT=/tmp/out bash experiments/table3_device.sh          # the paper's grid, 3 seeds
#   BETAS='(1.,5.)' EPOCHS=70 TRAIN_S=330 bash experiments/table3_device.sh
#   EXTRA='--config.rec_sigma=0.057' WORKDIR=runs/sigma bash experiments/table3_device.sh
#   FULL_EVAL=1 OUT=/tmp/out bash experiments/table3_device.sh   # the whole evaluation here
#
# Trains CONFIG (configs/sweep.py) with BETAS x SEEDS models for EPOCHS epochs in
# DTYPE (and any further --config flags in EXTRA, split on spaces) into runs/table3
# (resuming what is there), at most TRAIN_S seconds (training and
# the GPU-side evaluation without the disentanglement metrics). From EXPORT_AFTER s on,
# a background loop exports the latest checkpoint's parameters to $OUT every minute
# (experiments/table3.py --stage=export, on the CPU), so a call cut short still returns
# the models of its last checkpoint; a final export follows the run. $OUT then holds
# params_beta<b>.npz, metrics.jsonl, config.json, report_gpu.json (if the evaluation
# finished), train.log and card.txt (card, versions, times, exit codes): 8 files at most,
# as the device tool returns. With FULL_EVAL=1 the run's own evaluation is the whole one
# (metric suite on the device, figures), and run.tar.gz (report.json, report.md,
# figures/) takes report_gpu.json's place. Evaluate the exported models anywhere with
#   python -m experiments.table3 --stage=evaluate <the same flags> --params_dir=DIR ...
set -u
: "${OUT:?set OUT to the folder that comes back}"
CONFIG=${CONFIG:-configs/sweep.py}
BETAS=${BETAS:-(1.,5.,10.)}
SEEDS=${SEEDS:-3}
EPOCHS=${EPOCHS:-100}
DTYPE=${DTYPE:-bfloat16}
TRAIN_S=${TRAIN_S:-540}
EXPORT_AFTER=${EXPORT_AFTER:-150}
WORKDIR=${WORKDIR:-runs/table3}
EXTRA=${EXTRA:-}
FULL_EVAL=${FULL_EVAL:-0}
export PYTHONUNBUFFERED=1

flags=(--config="$CONFIG" --config.betas="$BETAS" --config.num_seeds="$SEEDS"
  --config.num_epochs="$EPOCHS" --config.dtype="$DTYPE")
# shellcheck disable=SC2206  # EXTRA is a list of flags: split on purpose
flags+=($EXTRA)
# shellcheck source=experiments/device_card.sh
. "$(dirname "$0")/device_card.sh"  # device_card
card=$OUT/card.txt
{
  device_card
  echo "flags: ${flags[*]}"
  echo "start: $(date -u)"
} >"$card" 2>&1

rm -f "$WORKDIR/report.json"  # only this run's evaluation comes back
tmp=$(mktemp -d)
export_params() { # one writer at a time: the loop below, then the final call
  JAX_PLATFORMS=cpu python -m experiments.table3 --stage=export "${flags[@]}" \
    --workdir="$WORKDIR" --out="$tmp/exp" >>"$tmp/export.log" 2>&1 && cp "$tmp"/exp/* "$OUT"/
}
(
  sleep "$EXPORT_AFTER"
  while [ ! -e "$tmp/done" ]; do
    export_params
    for _ in $(seq 12); do [ -e "$tmp/done" ] && break; sleep 5; done
  done
) &
loop=$!

eval_flags=(--config.eval.disentanglement=False --config.eval.figures=False)
[ "$FULL_EVAL" = 1 ] && eval_flags=()
timeout "$TRAIN_S" python3 -m dvae_jax.main "${flags[@]}" --workdir="$WORKDIR" \
  "${eval_flags[@]}" >"$OUT/train.log" 2>&1
echo "train exit: $? (124 = stopped at TRAIN_S)  $(date -u)" >>"$card"
touch "$tmp/done"
wait "$loop"
export_params
echo "export exit: $?  $(date -u)" >>"$card"
if [ "$FULL_EVAL" = 1 ]; then
  [ -e "$WORKDIR/report.json" ] && tar -czf "$OUT/run.tar.gz" -C "$WORKDIR" report.json report.md figures
else
  cp "$WORKDIR/report.json" "$OUT/report_gpu.json" 2>/dev/null
fi
tail -n 3 "$tmp/export.log" >>"$card"
grep "samples/s" "$OUT/train.log" | tail -n 1 >>"$card"
cat "$card"
