#!/usr/bin/env bash
# Re-measures the DAJI-Flow report (models/daji-flow-g1/REPORT.md) with `daji eval` in
# lockstep, fixed seeds: instruction following on held-out phrasings, on the fresh ones and
# on the validation ones (every behaviour × 5 seeds × 20 s each), streaming (10 rollouts of 60 s, a new instruction every 5 s) beside the
# composite teacher with hard switches, the model unguided (w = 1) if it has a guidance, the
# no-self-conditioning ablation on both, the open-loop probe, the figure and the video. About
# 75 minutes on 2 cores (85 with the ablation; 8 minutes less when the teacher rows are kept).
# Stage 1 (the paper's recipe) and its no-self-conditioning branch are evaluated too when
# scripts/train_flow.sh's folders for them exist (the Table 5 ablation at stage 1).
#   scripts/flow_report.sh [MODEL_DIR] [ABLATION_DIR] [STAGE1_DIR] [ABLATION_STAGE1_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
model=${1:-models/daji-flow-g1}
ablation=${2:-models/daji-flow-g1-nosc}
stage1=${3:-models/daji-flow-g1-stage1}
ablation1=${4:-models/daji-flow-g1-nosc-stage1}
out=$model/report
mkdir -p "$out"
daji=target/release/daji
graph=configs/g1_daji_lockstep.toml
follow=(--behaviours all --seeds 5 --seconds 20)
stream=(--behaviours random:10 --switch-every 5 --seconds 60 --seeds 1)
# The composite teacher DAJI-Act stage 5 was distilled from: PPO, FastSAC on the sidesteps.
teacher=(--teacher --sidestep-walker configs/policies/holosoma_g1_walk_fastsac.toml --sidestep-gain 2)
# The teacher rows depend on DAJI-Act and the seeds only, not on the Flow model: kept when
# present (delete report/teacher_* to re-measure them).
[ -f "$out/teacher_follow.json" ] ||
  $daji eval "$graph" "${follow[@]}" "${teacher[@]}" --json "$out/teacher_follow.json" | tee "$out/teacher_follow.txt"
$daji eval "$graph" "${follow[@]}" --flow-model "$model" --json "$out/flow_follow.json" | tee "$out/flow_follow.txt"
# The same on the second held-out set, on which no choice was made (FRESH_PHRASES).
$daji eval "$graph" "${follow[@]}" --phrasings fresh --flow-model "$model" --json "$out/fresh_follow.json" | tee "$out/fresh_follow.txt"
# And on the validation set that choices between runs are made on (VAL_PHRASES).
$daji eval "$graph" "${follow[@]}" --phrasings val --flow-model "$model" --json "$out/val_follow.json" | tee "$out/val_follow.txt"
[ -f "$out/teacher_stream.json" ] ||
  $daji eval "$graph" "${stream[@]}" "${teacher[@]}" --json "$out/teacher_stream.json" | tee "$out/teacher_stream.txt"
$daji eval "$graph" "${stream[@]}" --flow-model "$model" --json "$out/flow_stream.json" | tee "$out/flow_stream.txt"
if [ -f "$ablation/manifest.toml" ]; then
  $daji eval "$graph" "${follow[@]}" --flow-model "$ablation" --json "$out/nosc_follow.json" | tee "$out/nosc_follow.txt"
  $daji eval "$graph" "${stream[@]}" --flow-model "$ablation" --json "$out/nosc_stream.json" | tee "$out/nosc_stream.txt"
  cp "$ablation/train_log.csv" "$out/nosc_train_log.csv"
  [ ! -f "$ablation/train_log_stage1.csv" ] || cp "$ablation/train_log_stage1.csv" "$out/nosc_train_log_stage1.csv"
fi
if [ -f "$stage1/manifest.toml" ]; then
  $daji eval "$graph" "${follow[@]}" --flow-model "$stage1" --json "$out/stage1_follow.json" | tee "$out/stage1_follow.txt"
  $daji eval "$graph" "${stream[@]}" --flow-model "$stage1" --json "$out/stage1_stream.json" | tee "$out/stage1_stream.txt"
fi
if [ -f "$ablation1/manifest.toml" ]; then
  $daji eval "$graph" "${follow[@]}" --flow-model "$ablation1" --json "$out/nosc_stage1_follow.json" | tee "$out/nosc_stage1_follow.txt"
  $daji eval "$graph" "${stream[@]}" --flow-model "$ablation1" --json "$out/nosc_stage1_stream.json" | tee "$out/nosc_stage1_stream.txt"
  cp "$ablation1/train_log.csv" "$out/nosc_stage1_train_log.csv"
fi
# The same model unguided (w = 1, the paper's sampling) and at w = 3, when its manifest sets
# a guidance.
if grep -q '^null_text' "$model/manifest.toml"; then
  for w in 1 3; do
    $daji eval "$graph" "${follow[@]}" --flow-model "$model" --guidance $w --json "$out/flow_w${w}_follow.json" | tee "$out/flow_w${w}_follow.txt"
  done
fi
# The open-loop probe (no simulator): which behaviour Flow plans for each behaviour's
# phrasings, from an empty history and after switches: every held-out phrasing from every
# start, and one training phrasing per start.
$daji train probe --model "$model" --every-phrasing --json "$out/probe.json" | tee "$out/probe.txt"
$daji train probe --model "$model" --phrasings train --json "$out/probe_train.json" | tee "$out/probe_train.txt"
for set in fresh val; do
  $daji train probe --model "$model" --phrasings $set --every-phrasing --json "$out/probe_$set.json" | tee "$out/probe_$set.txt"
done
# The video: a scripted instruction sequence, one instruction every 5 s (held-out phrasings).
$daji eval "$graph" --flow-model "$model" --seeds 1 --seconds 15 --switch-every 5 \
  --behaviours seq:walk_forward,raise_arms,turn_left \
  --video "$model/instructions.gif" | tee "$out/flow_video.txt"
python3 scripts/plot_flow_report.py "$model" "$model/report.svg"
python3 scripts/flow_report_md.py "$model" > "$out/tables.md"
