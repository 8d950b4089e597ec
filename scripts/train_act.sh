#!/usr/bin/env bash
# Reproduces the shipped DAJI-Act model (models/daji-act-g1) from scratch. Each stage is named
# by what it does (MODEL_CARD.md has the details):
#   distill                      60 iterations of in-loop distillation from the composite
#                                teacher (behaviour segments 3–8 s), then 35 more with half the
#                                segments 10–20 s long and standing gestures twice as often
#   teacher-sees-executed        10-iteration fine-tune: the teacher is told the executed
#                                command, E_ref frozen (every latent, and so DAJI-Flow's data,
#                                stays as it was), standing gestures 3x as often
#   teacher-sees-executed-again  the same fine-tune once more (seed 4)
#   fastsac-sidesteps            the same fine-tune with the pure sidesteps labelled by the
#                                FastSAC walker, its lateral command x2 -> OUT_DIR
# About 2 h 45 min on 2 CPU cores; each stage checkpoints every iteration, and rerunning this
# script after an interruption resumes where it stopped.
#   scripts/train_act.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-models/daji-act-g1}
distill=$out-distill
executed=$out-teacher-sees-executed
executed2=$out-teacher-sees-executed-again
daji=target/release/daji
done_iters() {
  python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['done'])" "$1/checkpoint/state.json" 2>/dev/null || echo 0
}
n=$(done_iters "$distill")
if [ "$n" -eq 0 ]; then
  $daji train act --out "$distill" --seed 1 --iterations 60
elif [ "$n" -lt 60 ]; then
  $daji train act --out "$distill" --resume --iterations 60
fi
n=$(done_iters "$distill")
[ "$n" -ge 95 ] || $daji train act --out "$distill" --resume --iterations 95 --long-segments 0.5 --gesture-weight 2
# The fine-tunes run on a buffer first filled with the initial student's own rollouts.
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
fine_tune "$distill" "$executed" 3
fine_tune "$executed" "$executed2" 4
fine_tune "$executed2" "$out" 5 --sidestep-walker configs/policies/holosoma_g1_walk_fastsac.toml --sidestep-gain 2
mkdir -p "$out/report/train_log"
cp "$distill/train_log.csv" "$out/report/train_log/distill.csv"
cp "$executed/train_log.csv" "$out/report/train_log/teacher-sees-executed.csv"
cp "$executed2/train_log.csv" "$out/report/train_log/teacher-sees-executed-again.csv"
