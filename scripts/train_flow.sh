#!/usr/bin/env bash
# Trains the current DAJI-Flow recipe (models/daji-flow-g1-pooled) and its
# no-self-conditioning ablation from scratch, on the latents of the shipped DAJI-Act.
# Not the shipped model: models/daji-flow-g1 came from this script at commit daddb29, on
# text features padded to 128 [PAD] tokens (its manifest's pad_to = 128 keeps them). This
# recipe reads the text (40.0 % held-out accuracy against 28.6 %) but falls more (68.6 %
# success against 95.7 %): models/daji-flow-g1/REPORT.md, last section.
# The paper's recipe (flow matching, scheduled self-conditioning from half-way), with three
# additions measured in the report: the pooled text in the AdaLN
# conditioning (--pooled-text), 30 % of the samples just after a behaviour switch
# (--p-switch) and 10 % at start-up (--p-start), where only the text tells what comes next,
# and 10 % of the samples on the null text "" for classifier-free guidance (w = 2). The run
# is planned for 1400 steps (self-conditioning from step 700, full at 980) and cut to 1100 at
# step 1000 (held-out validation was flat, and full self-conditioning costs 4.6 s a step
# here): `--resume --steps 1100` shortens the cosine learning rate to end at 1100. About
# 1 h 10 min on 2 CPU cores, the ablation 20 min more; checkpoints every 200 steps, and
# rerunning this script after an interruption resumes where it stopped.
#   scripts/train_flow.sh
set -euo pipefail
cd "$(dirname "$0")/.."
daji=target/release/daji
main=models/daji-flow-g1-pooled
ablation=models/daji-flow-g1-pooled-nosc
steps=1400
cut=1000
final=1100
done_steps() {
  python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['done'])" "$1/checkpoint/state.json" 2>/dev/null || echo 0
}
# The dataset: E_ref means of DAJI-Act over every behaviour and 32 switch sequences (60 s).
[ -f models/latents/index.json ] || $daji train extract --model models/daji-act-g1 --out models/latents
n=$(done_steps $main)
if [ "$n" -eq 0 ]; then
  $daji train flow --out $main --data models/latents --steps $steps --seed 1 --checkpoint-every 200 \
    --pooled-text --p-switch 0.3 --p-start 0.1 --text-dropout 0.1 --guidance 2 --stop-after $cut
elif [ "$n" -lt $cut ]; then
  $daji train flow --out $main --resume --stop-after $cut
fi
n=$(done_steps $main)
[ "$n" -ge $final ] || $daji train flow --out $main --resume --steps $final
# Ablation: branch from the snapshot where self-conditioning starts (step 700) and follow the
# same schedule (cut at the same step) teacher-forced only, so both runs share everything
# before it.
n=$(done_steps $ablation)
if [ "$n" -eq 0 ]; then
  $daji train flow --out $ablation --branch-from $main/checkpoint/before-self-conditioning \
    --no-self-conditioning --stop-after $cut
elif [ "$n" -lt $cut ]; then
  $daji train flow --out $ablation --resume --stop-after $cut
fi
n=$(done_steps $ablation)
[ "$n" -ge $final ] || $daji train flow --out $ablation --resume --steps $final
