#!/usr/bin/env bash
# Trains the shipped DAJI-Act model (models/daji-act-g1) from scratch: the five stages of its
# MODEL_CARD.md. About 2 h 45 min on 2 CPU cores; each stage checkpoints every iteration, and
# rerunning this script after an interruption resumes where it stopped.
#   scripts/train_act.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-models/daji-act-g1}
stage2=$out-stage2
stage3=$out-stage3
stage4=$out-stage4
daji=target/release/daji
done_iters() {
  python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['done'])" "$1/checkpoint/state.json" 2>/dev/null || echo 0
}
# Stage 1: 60 iterations, behaviour segments of 3–8 s.
n=$(done_iters "$stage2")
if [ "$n" -eq 0 ]; then
  $daji train act --out "$stage2" --seed 1 --iterations 60
elif [ "$n" -lt 60 ]; then
  $daji train act --out "$stage2" --resume --iterations 60
fi
# Stage 2: 35 more, half the segments 10–20 s long, standing gestures twice as often.
n=$(done_iters "$stage2")
[ "$n" -ge 95 ] || $daji train act --out "$stage2" --resume --iterations 95 --long-segments 0.5 --gesture-weight 2
# Stages 3 and 4: fine-tunes of 10 iterations each, with the teacher told the executed command
# (its labels then depend on the visited state only), E_ref frozen (every behaviour's latent,
# and so the DAJI-Flow dataset and model, stay as they were), on a buffer first filled with
# the initial student's own rollouts, standing gestures 3× as often.
fine_tune() {
  local from=$1 to=$2 seed=$3 n
  shift 3
  n=$(done_iters "$to")
  if [ "$n" -eq 0 ]; then
    $daji train act --out "$to" --init-from "$from" --freeze-encoder --teacher-sees-executed \
      --warm-iterations 0 --prefill-ticks 240000 --warmup-steps 250 --iterations 10 --lr 5e-5 \
      --gesture-weight 3 --long-segments 0.5 --seed "$seed" "$@"
  elif [ "$n" -lt 10 ]; then
    $daji train act --out "$to" --resume --iterations 10
  fi
}
fine_tune "$stage2" "$stage3" 3
fine_tune "$stage3" "$stage4" 4
# Stage 5: the same fine-tune with the pure sidesteps labelled by the FastSAC walker, its
# lateral command ×2 (the PPO walker cannot sidestep at the behaviours' 0.3 m/s; FastSAC
# commanded 0.6 reaches 0.27). The references, and so every latent, are unchanged.
fine_tune "$stage4" "$out" 5 --sidestep-walker configs/policies/holosoma_g1_walk_fastsac.toml --sidestep-gain 2
cp "$stage2/train_log.csv" "$out/train_log_stage2.csv"
cp "$stage3/train_log.csv" "$out/train_log_stage3.csv"
cp "$stage4/train_log.csv" "$out/train_log_stage4.csv"
