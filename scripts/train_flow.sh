#!/usr/bin/env bash
# Trains the shipped DAJI-Flow model (models/daji-flow-g1) and its no-self-conditioning
# ablation (models/daji-flow-g1-nosc) from scratch, on the latents of the shipped DAJI-Act.
# Two stages each: stage 1 is the paper's recipe (2000 steps); stage 2 goes on from its
# weights with text dropout (the null text ∅ = "" for 20 % of the samples), so that
# deployment can use classifier-free guidance. About 2 h 30 min on 2 CPU cores in all;
# checkpoints every 250 steps, and rerunning this script after an interruption resumes
# where it stopped.
#   scripts/train_flow.sh
set -euo pipefail
cd "$(dirname "$0")/.."
daji=target/release/daji
stage1=models/daji-flow-g1-stage1
main=models/daji-flow-g1
ablation1=models/daji-flow-g1-nosc-stage1
ablation=models/daji-flow-g1-nosc
steps=2000
steps2=700
done_steps() {
  python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['done'])" "$1/checkpoint/state.json" 2>/dev/null || echo 0
}
# run OUT TOTAL_STEPS ARGS…: starts OUT with ARGS, or resumes it, or does nothing if done.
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
# The dataset: E_ref means of DAJI-Act over every behaviour and 32 switch sequences (2 s).
[ -f models/latents/index.json ] || $daji train extract --model models/daji-act-g1 --out models/latents
# Stage 1: teacher-forced for steps 1–1000, then scheduled self-conditioning (p_sc 0 → 1
# over steps 1000–1400). It snapshots its checkpoint at step 1000.
run $stage1 $steps --data models/latents --seed 1
# Stage 2: 700 steps from stage 1's weights, lr 1e-4, text dropout 0.2, self-conditioning
# p_sc 0 → 1 over its first 30 %; the manifest's default guidance w = 2.
stage2=(--init-from $stage1 --lr 1e-4 --warmup 50 --text-dropout 0.2 --guidance 2 --sc-start 0 --sc-full 0.3 --seed 2 --checkpoint-every 175)
run $main $steps2 "${stage2[@]}"
cp $stage1/train_log.csv $main/train_log_stage1.csv
# Ablation: the same two stages without self-conditioning (stage 1 branches from the
# snapshot, so both runs share everything before self-conditioning starts). The committed
# report has the stage-1 ablation only; its stage 2 was not run yet.
n=$(done_steps $ablation1)
if [ "$n" -eq 0 ]; then
  $daji train flow --out $ablation1 --branch-from $stage1/checkpoint/before-self-conditioning --no-self-conditioning
elif [ "$n" -lt $steps ]; then
  $daji train flow --out $ablation1 --resume --steps $steps
fi
run $ablation $steps2 "${stage2[@]/$stage1/$ablation1}" --no-self-conditioning
cp $ablation1/train_log.csv $ablation/train_log_stage1.csv
