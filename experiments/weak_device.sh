#!/usr/bin/env bash
# The weak-supervision study's GPU half (issue 19): train the families, return their
# parameters; evaluate them anywhere (experiments/results/weak/README.md says how).
#
#   OUT=/tmp/out bash experiments/weak_device.sh                  # every family below
#   FAMILIES="ada_ml_vae_k1 ada_gvae_k1" DEADLINE_S=550 OUT=$OUT bash experiments/weak_device.sh
#
# The families are experiments/weak_families.sh's (SEEDS seeds of beta or gamma
# = 1 or 10, EPOCHS epochs, DTYPE, full grid); "vae" is left out of the default list
# because Table 3's sweep holds it (its beta = 1 models: the same config, init keys and
# data order). Families train one after another (python -m experiments.table3
# --stage=train: training alone, resuming its workdir ROOT/<family>), each stopped when
# the call's DEADLINE_S (from the script's start) minus RESERVE_S is reached. A family
# stopped there resumes from its last checkpoint when the script runs again on the same
# machine (a device call and the next, while it is warm); a finished one (marker
# ROOT/<family>/trained) is skipped. Every family that finished in this call is exported
# (experiments.table3 --stage=export on the CPU) to $OUT/<family>.tar.gz: params_beta1.npz
# (~11 MB for 3 models), metrics.jsonl, config.json, train_short.log. A family that
# failed (e.g. diverged: its last good checkpoint kept) is exported the same way to
# $OUT/<family>.failed.tar.gz, to inspect or to resume elsewhere (say in float32), never
# to evaluate as trained. $OUT/card.txt holds the card, versions, flags, times, exit
# codes, each family's last rate and a failed family's error line.
set -u
: "${OUT:?set OUT to the folder that comes back}"
EPOCHS=${EPOCHS:-100}
SEEDS=${SEEDS:-3}
DTYPE=${DTYPE:-bfloat16}
DEADLINE_S=${DEADLINE_S:-550}
RESERVE_S=${RESERVE_S:-40}  # per family exported at the end, CPU-side
FAMILIES=${FAMILIES:-ada_ml_vae_k1 ada_gvae_k1 ada_gvae_krand factor_vae}
ROOT=${ROOT:-runs/weak}
EXTRA=${EXTRA:-}
export PYTHONUNBUFFERED=1
start=$(date +%s)

# shellcheck source=experiments/weak_families.sh
. "$(dirname "$0")/weak_families.sh"  # family_flags

# shellcheck source=experiments/device_card.sh
. "$(dirname "$0")/device_card.sh"  # device_card
card=$OUT/card.txt
{
  device_card
  echo "epochs $EPOCHS seeds $SEEDS dtype $DTYPE deadline_s $DEADLINE_S extra: $EXTRA"
  echo "start: $(date -u)"
} >"$card" 2>&1

flags_of() { # the family's full flag list, one per line
  local fflags
  fflags=$(family_flags "$1") || return 1
  # shellcheck disable=SC2086  # lists of flags: split on purpose
  printf '%s\n' $fflags --config.num_seeds="$SEEDS" --config.num_epochs="$EPOCHS" \
    --config.dtype="$DTYPE" --config.checkpoint_every_chunks=40 $EXTRA
}

finished=()
failed=()
for fam in $FAMILIES; do
  mapfile -t flags < <(flags_of "$fam")  # empty for an unknown family
  if [ ${#flags[@]} -eq 0 ]; then
    echo "unknown family $fam" >>"$card"
    continue
  fi
  dir=$ROOT/$fam
  mkdir -p "$dir"
  if [ -e "$dir/trained" ]; then
    echo "$fam: trained in an earlier call" >>"$card"
    continue
  fi
  left=$((start + DEADLINE_S - RESERVE_S * (${#finished[@]} + ${#failed[@]} + 1) - $(date +%s)))
  if [ "$left" -lt 60 ]; then
    echo "$fam: not started, ${left} s left" >>"$card"
    continue
  fi
  echo "$fam: ${flags[*]}  (at most $left s)  $(date -u)" >>"$card"
  timeout "$left" python3 -m experiments.table3 --stage=train "${flags[@]}" \
    --workdir="$dir" >>"$dir/train.log" 2>&1
  rc=$?
  echo "$fam train exit: $rc (124 = stopped at the deadline; resumes next call)  $(date -u)" >>"$card"
  grep "samples/s" "$dir/train.log" | tail -n 1 >>"$card"
  if [ "$rc" != 0 ] && [ "$rc" != 124 ]; then  # why it stopped: e.g. TrainingDiverged
    grep -E "^(error: |[A-Za-z_.]+(Error|Diverged): )" "$dir/train.log" | tail -n 1 >>"$card"
    failed+=("$fam")
  fi
  if [ "$rc" = 0 ]; then
    touch "$dir/trained"
    finished+=("$fam")
  fi
done

for fam in "${finished[@]}" "${failed[@]}"; do
  mapfile -t flags < <(flags_of "$fam")
  dir=$ROOT/$fam
  name=$fam
  [ -e "$dir/trained" ] || name=$fam.failed  # not finished: its last good checkpoint
  exp=$dir/export
  rm -rf "$exp" && mkdir -p "$exp"
  JAX_PLATFORMS=cpu python3 -m experiments.table3 --stage=export "${flags[@]}" \
    --workdir="$dir" --out="$exp" >>"$dir/export.log" 2>&1
  echo "$name export exit: $?  $(date -u)" >>"$card"
  awk '!/samples\/s/ || ++n % 40 == 0' "$dir/train.log" >"$exp/train_short.log"
  tar -czf "$OUT/$name.tar.gz" -C "$exp" . 2>>"$card"
done
echo "end: $(date -u)" >>"$card"
cat "$card"
