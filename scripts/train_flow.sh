#!/usr/bin/env bash
# Trains the shipped DAJI-Flow model (models/daji-flow-g1) in ten stages, and the stage-1
# ablation without self-conditioning (the paper's Table 5), on the latents of the shipped
# DAJI-Act. Measured in models/daji-flow-g1/REPORT.md.
# - Stage 1 (models/daji-flow-g1-stage1): the paper's recipe, 2000 steps of flow matching
#   with scheduled self-conditioning from half-way.
# - Stage 2 (models/daji-flow-g1-stage2): 700 steps from stage 1 with 20 % of the samples on
#   the null text "" for classifier-free guidance (w = 2).
# - Stages 1 and 2 read the instructions padded with [PAD] token features to 128 tokens
#   (--text-pad-to 128): the encoder did that until session 7 found it, and these two stages
#   were trained that way; the flag reproduces them.
# - Stage 3 (models/daji-flow-g1-stage3): 600 steps from stage 2 on the real text features, with the
#   pooled text added to the AdaLN conditioning (--pooled-text; the new branch starts at
#   zero output, so the run starts from stage 2's function), 30 % of the samples just after a
#   behaviour switch and 10 % at start-up (where only the text tells what comes next), 10 %
#   text dropout, teacher-forced (self-conditioning off: at this scale it did not help, see
#   the ablation) at lr 2e-4.
# - Stage 4 (models/daji-flow-g1-stage4): 600 steps from stage 3, 40 % switch and 25 % start-up
#   samples, and the pooled-text branch at 10× the learning rate (--text-lr-mult 10): the
#   part of the network only the instruction drives learns the text → behaviour map faster.
# - Stage 5 (models/daji-flow-g1-stage5): 600 steps from stage 4 with the same options plus an
#   auxiliary loss (--text-aux-weight 0.1): the cross-entropy of a linear behaviour read-out
#   of the pooled-text embedding, so that the embedding tells left from right.
# - Stage 6 (models/daji-flow-g1-stage6): 600 steps from stage 5 with the same options on 15
#   training phrasings per behaviour instead of 7 (--extra-phrasings; the held-out ones stay
#   out).
# - Stage 7 (models/daji-flow-g1-stage7): 600 steps from stage 6 with the same options plus token
#   dropout (--token-dropout 0.8): 80 % of the phrased samples show the cross-attention the
#   null text's tokens while the pooled text keeps the phrasing, so the sentence as a whole
#   must plan the chunk.
# - Stage 8 (models/daji-flow-g1-stage8): 600 steps from stage 7 with the same options on 23
#   training phrasings per behaviour (--more-phrasings).
# - Stage 9 (models/daji-flow-g1-stage9): 600 more steps from stage 8 with the same options.
# - Stage 10 (models/daji-flow-g1): 600 steps from stage 9 with the same options plus Gaussian
#   noise (1 × the feature's RMS) on the pooled text feature, kept out of the span of the
#   behaviours' mean training features (--text-noise 1 --text-noise-off-span): the text
#   branch learns to read a phrasing only by its part along the behaviours' mean features.
# About 79 + 25 + 30 + 18 + 18 + 13 + 11 + 11 + 11 + 11 min on 2 CPU cores, the ablation 40 min more. Checkpoints along the
# way; rerunning this script after an interruption resumes where it stopped.
#   scripts/train_flow.sh
set -euo pipefail
cd "$(dirname "$0")/.."
daji=target/release/daji
stage1=models/daji-flow-g1-stage1
stage2=models/daji-flow-g1-stage2
stage3=models/daji-flow-g1-stage3
stage4=models/daji-flow-g1-stage4
stage5=models/daji-flow-g1-stage5
stage6=models/daji-flow-g1-stage6
stage7=models/daji-flow-g1-stage7
stage8=models/daji-flow-g1-stage8
stage9=models/daji-flow-g1-stage9
main=models/daji-flow-g1
ablation1=models/daji-flow-g1-nosc-stage1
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
# The dataset: E_ref means of DAJI-Act over every behaviour and 32 switch sequences (60 s).
[ -f models/latents/index.json ] || $daji train extract --model models/daji-act-g1 --out models/latents
run $stage1 2000 --data models/latents --seed 1 --text-pad-to 128
run $stage2 700 --data models/latents --init-from $stage1 --lr 1e-4 --warmup 50 \
  --text-dropout 0.2 --guidance 2 --sc-start 0 --sc-full 0.3 --seed 2 --checkpoint-every 175 \
  --text-pad-to 128
run $stage3 600 --data models/latents --init-from $stage2 --pooled-text --lr 2e-4 --warmup 50 \
  --text-dropout 0.1 --guidance 2 --p-switch 0.3 --p-start 0.1 --no-self-conditioning \
  --seed 3 --checkpoint-every 100
run $stage4 600 --data models/latents --init-from $stage3 --pooled-text --text-lr-mult 10 \
  --lr 2e-4 --warmup 50 --text-dropout 0.1 --guidance 2 --p-switch 0.4 --p-start 0.25 \
  --no-self-conditioning --seed 5
run $stage5 600 --data models/latents --init-from $stage4 --pooled-text --text-lr-mult 10 \
  --lr 2e-4 --warmup 50 --text-dropout 0.1 --guidance 2 --p-switch 0.4 --p-start 0.25 \
  --text-aux-weight 0.1 --no-self-conditioning --seed 7
run $stage6 600 --data models/latents --init-from $stage5 --pooled-text --text-lr-mult 10 \
  --lr 2e-4 --warmup 50 --text-dropout 0.1 --guidance 2 --p-switch 0.4 --p-start 0.25 \
  --text-aux-weight 0.1 --no-self-conditioning --extra-phrasings --seed 9
run $stage7 600 --data models/latents --init-from $stage6 --pooled-text --text-lr-mult 10 \
  --lr 2e-4 --warmup 50 --text-dropout 0.1 --guidance 2 --p-switch 0.4 --p-start 0.25 \
  --text-aux-weight 0.1 --no-self-conditioning --extra-phrasings --token-dropout 0.8 --seed 12
run $stage8 600 --data models/latents --init-from $stage7 --pooled-text --text-lr-mult 10 \
  --lr 2e-4 --warmup 50 --text-dropout 0.1 --guidance 2 --p-switch 0.4 --p-start 0.25 \
  --text-aux-weight 0.1 --no-self-conditioning --more-phrasings --token-dropout 0.8 --seed 14
run $stage9 600 --data models/latents --init-from $stage8 --pooled-text --text-lr-mult 10 \
  --lr 2e-4 --warmup 50 --text-dropout 0.1 --guidance 2 --p-switch 0.4 --p-start 0.25 \
  --text-aux-weight 0.1 --no-self-conditioning --more-phrasings --token-dropout 0.8 --seed 16
run $main 600 --data models/latents --init-from $stage9 --pooled-text --text-lr-mult 10 \
  --lr 2e-4 --warmup 50 --text-dropout 0.1 --guidance 2 --p-switch 0.4 --p-start 0.25 \
  --text-aux-weight 0.1 --no-self-conditioning --more-phrasings --token-dropout 0.8 \
  --text-noise 1 --text-noise-off-span --seed 20
cp $stage1/train_log.csv $main/train_log_stage1.csv
cp $stage2/train_log.csv $main/train_log_stage2.csv
cp $stage3/train_log.csv $main/train_log_stage3.csv
cp $stage4/train_log.csv $main/train_log_stage4.csv
cp $stage5/train_log.csv $main/train_log_stage5.csv
cp $stage6/train_log.csv $main/train_log_stage6.csv
cp $stage7/train_log.csv $main/train_log_stage7.csv
cp $stage8/train_log.csv $main/train_log_stage8.csv
cp $stage9/train_log.csv $main/train_log_stage9.csv
# Ablation at stage 1: branch from the snapshot where self-conditioning starts (step 1000)
# and finish the same schedule teacher-forced only, so both runs share everything before it.
n=$(done_steps $ablation1)
if [ "$n" -eq 0 ]; then
  $daji train flow --out $ablation1 --branch-from $stage1/checkpoint/before-self-conditioning --no-self-conditioning
elif [ "$n" -lt 2000 ]; then
  $daji train flow --out $ablation1 --resume --steps 2000
fi
