#!/usr/bin/env bash
# Trains the shipped DAJI-Act model (models/daji-act-g1) from scratch: the two curriculum
# stages of its MODEL_CARD.md. About 2 h on 2 CPU cores; each stage checkpoints every
# iteration, and rerunning this script after an interruption resumes where it stopped.
#   scripts/train_act.sh [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-models/daji-act-g1}
daji=target/release/daji
done_iters() {
  python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['done'])" "$out/checkpoint/state.json" 2>/dev/null || echo 0
}
# Stage 1: 60 iterations, behaviour segments of 3–8 s.
n=$(done_iters)
if [ "$n" -eq 0 ]; then
  $daji train act --out "$out" --seed 1 --iterations 60
elif [ "$n" -lt 60 ]; then
  $daji train act --out "$out" --resume --iterations 60
fi
# Stage 2: 35 more, half the segments 10–20 s long, standing gestures twice as often.
$daji train act --out "$out" --resume --iterations 95 --long-segments 0.5 --gesture-weight 2
