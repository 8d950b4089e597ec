#!/usr/bin/env bash
# Trains the shipped DAJI-Flow model (models/daji-flow-g1) and its no-self-conditioning
# ablation (models/daji-flow-g1-nosc) from scratch, on the latents of the shipped DAJI-Act.
# The paper's recipe (flow matching, scheduled self-conditioning from half-way) for 1400
# steps, with three additions measured in the report: the pooled text in the AdaLN
# conditioning (--pooled-text), 30 % of the samples just after a behaviour switch
# (--p-switch) and 10 % at start-up (--p-start), where only the text tells what comes next,
# and 10 % of the samples on the null text "" for classifier-free guidance (w = 2). About
# 1 h on 2 CPU cores, the ablation 25 min more; checkpoints every 200 steps, and rerunning
# this script after an interruption resumes where it stopped.
#   scripts/train_flow.sh
set -euo pipefail
cd "$(dirname "$0")/.."
daji=target/release/daji
main=models/daji-flow-g1
ablation=models/daji-flow-g1-nosc
steps=1400
done_steps() {
  python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['done'])" "$1/checkpoint/state.json" 2>/dev/null || echo 0
}
# The dataset: E_ref means of DAJI-Act over every behaviour and 32 switch sequences (60 s).
[ -f models/latents/index.json ] || $daji train extract --model models/daji-act-g1 --out models/latents
n=$(done_steps $main)
if [ "$n" -eq 0 ]; then
  $daji train flow --out $main --data models/latents --steps $steps --seed 1 --checkpoint-every 200 \
    --pooled-text --p-switch 0.3 --p-start 0.1 --text-dropout 0.1 --guidance 2
elif [ "$n" -lt $steps ]; then
  $daji train flow --out $main --resume --steps $steps
fi
# Ablation: branch from the snapshot where self-conditioning starts (step 700) and finish the
# same schedule teacher-forced only, so both runs share everything before it.
n=$(done_steps $ablation)
if [ "$n" -eq 0 ]; then
  $daji train flow --out $ablation --branch-from $main/checkpoint/before-self-conditioning --no-self-conditioning
elif [ "$n" -lt $steps ]; then
  $daji train flow --out $ablation --resume --steps $steps
fi
