#!/usr/bin/env bash
# Reproduces the shipped DAJI-Flow model (models/daji-flow-g1) on the latents of the shipped
# DAJI-Act, and the no-self-conditioning ablation of its first stage (the paper's Table 5).
# Each stage starts from the weights of the one before and is named by what it adds:
#   pretrain            the paper's recipe: 2000 steps of flow matching, scheduled
#                       self-conditioning from half-way
#   guidance            700 steps, 20 % of the samples on the null text "" (classifier-free
#                       guidance, w = 2)
#   pooled-text         600 steps with the pooled text in the AdaLN conditioning (the branch
#                       starts at zero output), 30 % of the samples just after a behaviour
#                       switch and 10 % at start-up, teacher-forced (self-conditioning off)
#   text-lr             600 steps, the pooled-text branch at 10x the learning rate, 40 % switch
#                       and 25 % start-up samples
#   text-readout        600 steps plus 0.1 x the cross-entropy of a linear behaviour read-out
#                       of the pooled-text embedding
#   extra-phrasings     600 steps on 15 training phrasings per behaviour (data/phrases/train.toml)
#   token-dropout       600 steps, 80 % of the phrased samples show the cross-attention the null
#                       text's tokens while the pooled text keeps the phrasing
#   more-phrasings      600 steps on 23 training phrasings per behaviour
#   more-phrasings-longer  600 more steps of the same
#   off-span-noise      600 steps with Gaussian noise (1 x RMS) on the pooled text feature, off
#                       the span of the behaviours' mean training features
#   lexicon             700 steps on the written phrasings and the corpus generated from
#                       data/phrases/lexicon.toml (4 419 texts), without the text noise (with
#                       this much text it only held the branch to the behaviours' means)
#                       -> models/daji-flow-g1, whose understanding check is then calibrated
#                       on that corpus
# pretrain and guidance read the text padded with [PAD] features to 128 tokens (--text-pad-to
# 128), as these weights were trained. About 4 h 50 min on 2 CPU cores, the ablation 40 min
# more. Checkpoints along the way: rerunning after an interruption resumes where it stopped.
#   scripts/train_flow.sh
set -euo pipefail
cd "$(dirname "$0")/.."
daji=target/release/daji
main=models/daji-flow-g1
done_steps() {
  python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['done'])" "$1/checkpoint/state.json" 2>/dev/null || echo 0
}
# Trains (or resumes) a run of `total` steps into `out` with the given options.
run() {
  local out=$1 total=$2
  shift 2
  local n
  n=$(done_steps "$out")
  if [ "$n" -eq 0 ]; then
    $daji train flow --out "$out" --steps "$total" "$@"
  elif [ "$n" -lt "$total" ]; then
    $daji train flow --out "$out" --resume --steps "$total"
  fi
}
# Options every stage from text-lr on shares.
text=(--pooled-text --text-lr-mult 10 --lr 2e-4 --warmup 50 --text-dropout 0.1 --guidance 2
  --p-switch 0.4 --p-start 0.25 --no-self-conditioning)
# The dataset: E_ref means of DAJI-Act over every behaviour and 32 switch sequences (60 s).
[ -f models/latents/index.json ] || $daji train extract --model models/daji-act-g1 --out models/latents
run $main-pretrain 2000 --data models/latents --seed 1 --text-pad-to 128
run $main-guidance 700 --data models/latents --init-from $main-pretrain --lr 1e-4 --warmup 50 \
  --text-dropout 0.2 --guidance 2 --sc-start 0 --sc-full 0.3 --seed 2 --checkpoint-every 175 \
  --text-pad-to 128
run $main-pooled-text 600 --data models/latents --init-from $main-guidance --pooled-text --lr 2e-4 \
  --warmup 50 --text-dropout 0.1 --guidance 2 --p-switch 0.3 --p-start 0.1 --no-self-conditioning \
  --seed 3 --checkpoint-every 100
run $main-text-lr 600 --data models/latents --init-from $main-pooled-text "${text[@]}" --seed 5
run $main-text-readout 600 --data models/latents --init-from $main-text-lr "${text[@]}" \
  --text-aux-weight 0.1 --seed 7
run $main-extra-phrasings 600 --data models/latents --init-from $main-text-readout "${text[@]}" \
  --text-aux-weight 0.1 --extra-phrasings --seed 9
run $main-token-dropout 600 --data models/latents --init-from $main-extra-phrasings "${text[@]}" \
  --text-aux-weight 0.1 --extra-phrasings --token-dropout 0.8 --seed 12
run $main-more-phrasings 600 --data models/latents --init-from $main-token-dropout "${text[@]}" \
  --text-aux-weight 0.1 --more-phrasings --token-dropout 0.8 --seed 14
run $main-more-phrasings-longer 600 --data models/latents --init-from $main-more-phrasings "${text[@]}" \
  --text-aux-weight 0.1 --more-phrasings --token-dropout 0.8 --seed 16
run $main-off-span-noise 600 --data models/latents --init-from $main-more-phrasings-longer "${text[@]}" \
  --text-aux-weight 0.1 --more-phrasings --token-dropout 0.8 --text-noise 1 --text-noise-off-span \
  --seed 20
run $main 700 --data models/latents --init-from $main-off-span-noise "${text[@]}" \
  --text-aux-weight 0.1 --lexicon --token-dropout 0.8 --seed 23 --checkpoint-every 350
$daji flow scope $main --lexicon
mkdir -p $main/report/train_log
for s in pretrain guidance pooled-text text-lr text-readout extra-phrasings token-dropout \
  more-phrasings more-phrasings-longer off-span-noise; do
  cp $main-$s/train_log.csv $main/report/train_log/$s.csv
done
# The ablation: branch from the pretrain snapshot where self-conditioning starts (step 1000)
# and finish the same schedule teacher-forced only, so both runs share everything before it.
ablation=$main-pretrain-no-self-conditioning
n=$(done_steps $ablation)
if [ "$n" -eq 0 ]; then
  $daji train flow --out $ablation --branch-from $main-pretrain/checkpoint/before-self-conditioning --no-self-conditioning
elif [ "$n" -lt 2000 ]; then
  $daji train flow --out $ablation --resume --steps 2000
fi
