#!/usr/bin/env bash
# Reproduces the shipped DAJI-Flow model (models/daji-flow-g1) from scratch in one run, on the
# latents of the shipped DAJI-Act and the lexicon corpus (data/phrases/lexicon.toml: the written
# training phrasings and 4 419 texts generated from it):
#   5000 steps of flow matching, batch 32, lr 2e-4 cosine after 50 warm-up steps;
#   10 % of the samples on the null text "" (classifier-free guidance, w = 2 when sampling);
#   the pooled text in the AdaLN conditioning, its branch at 10x the learning rate;
#   40 % of the samples just after a behaviour switch and 25 % at start-up, teacher-forced
#   (no self-conditioning);
#   0.1 x the cross-entropy of a linear behaviour read-out of the pooled-text embedding;
#   80 % of the phrased samples show the cross-attention the null text's tokens while the
#   pooled text keeps the phrasing;
# then calibrates the understanding check on the corpus. About 58 minutes on 2 CPU cores;
# checkpoints every 250 steps: rerunning after an interruption resumes where it stopped.
#   scripts/train_flow.sh              the shipped model
#   scripts/train_flow.sh --ablation   also the same run with scheduled self-conditioning
#                                      (the paper's recipe; its Table 5), another 60 minutes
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
recipe=(--data models/latents --pooled-text --text-lr-mult 10 --lr 2e-4 --warmup 50
  --text-dropout 0.1 --guidance 2 --p-switch 0.4 --p-start 0.25 --text-aux-weight 0.1 --lexicon
  --token-dropout 0.8 --seed 31)
# The dataset: E_ref means of DAJI-Act over every behaviour and 32 switch sequences (60 s).
[ -f models/latents/index.json ] || $daji train extract --model models/daji-act-g1 --out models/latents
run $main 5000 "${recipe[@]}" --no-self-conditioning
$daji flow scope $main --lexicon
if [ "${1:-}" = --ablation ]; then
  run $main-self-conditioning 5000 "${recipe[@]}"
fi
