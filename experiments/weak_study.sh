#!/usr/bin/env bash
# The weak-supervision study of issue 19 on one GPU: five families, one
# `python -m dvae_jax.main` each (train, then evaluate), then the summary table.
#
#   OUT=/tmp/out bash experiments/weak_study.sh                      # all five, 100 epochs, 3 seeds
#   FAMILIES="ada_gvae_k1 ada_ml_vae_k1" EPOCHS=50 OUT=$OUT bash experiments/weak_study.sh
#
# Families (experiments/weak_families.sh; each its own workdir runs/weak/<family>, full
# grid, bfloat16 hidden layers, SEEDS seeds of one swept value, so a family's report.json
# is one value over seeds): vae, factor_vae, ada_gvae_k1, ada_gvae_krand, ada_ml_vae_k1.
# The evaluation is the full report (metric suite, ISO 9283, executed ISO, figures) on
# smaller samples than the defaults, so a family of 3 models evaluates in about a minute
# or two (EVAL, below; the default evaluation takes ~105 s per model on an H100).
# Each family's training stops at TRAIN_S seconds (a rerun on the same machine resumes
# from its checkpoint; a fresh machine starts over), then it is evaluated.
#
# $OUT gets at most 8 files (the device tool's limit): <family>.tar.gz per family
# (report.json, report.md, config.json, metrics.jsonl, figures/, train.log), card.txt
# (card, versions, flags, times, exit codes) and, once every family of FAMILIES has a
# report, weak.md / weak.json (experiments/weak_summary.py). Summarise families from
# several calls anywhere with
#   python -m experiments.weak_summary --out=DIR vae=DIR_VAE ada_gvae_k1=DIR_ADA ...
set -u
: "${OUT:?set OUT to the folder that comes back}"
EPOCHS=${EPOCHS:-100}
SEEDS=${SEEDS:-3}
DTYPE=${DTYPE:-bfloat16}
TRAIN_S=${TRAIN_S:-540}
FAMILIES=${FAMILIES:-vae factor_vae ada_gvae_k1 ada_gvae_krand ada_ml_vae_k1}
ROOT=${ROOT:-runs/weak}
EVAL=${EVAL:---config.eval.num_test_tasks=200 --config.eval.num_decodings=20
  --config.eval.metric_num_train=5000 --config.eval.metric_num_test=2500
  --config.eval.iso_executed=True --config.eval.iso_executed_tasks=3}
EXTRA=${EXTRA:-}
export PYTHONUNBUFFERED=1

# shellcheck source=experiments/weak_families.sh
. "$(dirname "$0")/weak_families.sh"  # family_flags

# shellcheck source=experiments/device_card.sh
. "$(dirname "$0")/device_card.sh"  # device_card
card=$OUT/card.txt
{
  device_card
  echo "epochs $EPOCHS seeds $SEEDS dtype $DTYPE train_s $TRAIN_S eval: $EVAL $EXTRA"
  echo "start: $(date -u)"
} >"$card" 2>&1

summary_args=()
for fam in $FAMILIES; do
  if ! fflags=$(family_flags "$fam"); then
    echo "unknown family $fam" >>"$card"
    continue
  fi
  dir=$ROOT/$fam
  mkdir -p "$dir"
  rm -f "$dir/report.json"  # only this call's evaluation comes back
  # shellcheck disable=SC2206  # lists of flags: split on purpose
  flags=($fflags --config.num_seeds="$SEEDS" --config.num_epochs="$EPOCHS"
    --config.dtype="$DTYPE" $EVAL $EXTRA)
  echo "$fam: ${flags[*]}  $(date -u)" >>"$card"
  # Training, bounded (train mode trains, then evaluates; the bound is on both, so the
  # evaluation runs again below on what was saved).
  timeout "$TRAIN_S" python3 -m dvae_jax.main "${flags[@]}" --workdir="$dir" \
    >"$dir/train.log" 2>&1
  rc=$?
  echo "$fam train+evaluate exit: $rc (124 = stopped at TRAIN_S)  $(date -u)" >>"$card"
  if [ ! -e "$dir/report.json" ]; then  # stopped before or while evaluating
    python3 -m dvae_jax.main "${flags[@]}" --workdir="$dir" --mode=evaluate \
      >>"$dir/train.log" 2>&1
    echo "$fam evaluate exit: $?  $(date -u)" >>"$card"
  fi
  grep "samples/s" "$dir/train.log" | tail -n 1 >>"$card"
  grep "evaluation done" "$dir/train.log" | tail -n 1 >>"$card"
  # Every 40th progress line is enough to read the run.
  awk '!/samples\/s/ || ++n % 40 == 0' "$dir/train.log" >"$dir/train_short.log"
  tar -czf "$OUT/$fam.tar.gz" -C "$dir" --ignore-failed-read report.json report.md \
    config.json metrics.jsonl figures train_short.log 2>>"$card"
  [ -e "$dir/report.json" ] && summary_args+=("$fam=$dir")
done

if [ ${#summary_args[@]} -gt 0 ]; then
  python3 -m experiments.weak_summary --out="$OUT" "${summary_args[@]}" >>"$card" 2>&1
  echo "summary exit: $?" >>"$card"
fi
echo "end: $(date -u)" >>"$card"
cat "$card"
