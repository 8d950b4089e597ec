#!/usr/bin/env bash
# Trains the shipped DAJI-Flow model (models/daji-flow-g1) and its no-self-conditioning
# ablation (models/daji-flow-g1-nosc) from scratch, on the latents of the shipped DAJI-Act.
# About 1 h 15 min on 2 CPU cores; checkpoints every 250 steps, and rerunning this script
# after an interruption resumes where it stopped.
#   scripts/train_flow.sh
set -euo pipefail
cd "$(dirname "$0")/.."
daji=target/release/daji
main=models/daji-flow-g1
ablation=models/daji-flow-g1-nosc
steps=2000
done_steps() {
  python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['done'])" "$1/checkpoint/state.json" 2>/dev/null || echo 0
}
# The dataset: E_ref means of DAJI-Act over every behaviour and 32 switch sequences (2 s).
[ -f models/latents/index.json ] || $daji train extract --model models/daji-act-g1 --out models/latents
# Main run: teacher-forced for steps 1–1000, then scheduled self-conditioning (p_sc 0 → 1 over
# steps 1000–1400). It snapshots its checkpoint at step 1000.
n=$(done_steps $main)
if [ "$n" -eq 0 ]; then
  $daji train flow --data models/latents --out $main --seed 1 --steps $steps
elif [ "$n" -lt $steps ]; then
  $daji train flow --out $main --resume --steps $steps
fi
# Ablation: the same run from that snapshot on, without self-conditioning.
n=$(done_steps $ablation)
if [ "$n" -eq 0 ]; then
  $daji train flow --out $ablation --branch-from $main/checkpoint/before-self-conditioning --no-self-conditioning
elif [ "$n" -lt $steps ]; then
  $daji train flow --out $ablation --resume --steps $steps
fi
