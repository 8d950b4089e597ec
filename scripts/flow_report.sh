#!/usr/bin/env bash
# Re-measures the DAJI-Flow report (models/daji-flow-g1/REPORT.md) with `daji eval` in
# lockstep, fixed seeds: instruction following on held-out phrasings (every behaviour × 5
# seeds × 20 s), streaming (10 rollouts of 60 s, a new instruction every 5 s) beside the
# composite teacher with hard switches, the no-self-conditioning ablation on both, the
# figure and the video. About 15 minutes on 2 cores (25 with the ablation).
#   scripts/flow_report.sh [MODEL_DIR] [ABLATION_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
model=${1:-models/daji-flow-g1}
ablation=${2:-models/daji-flow-g1-nosc}
out=$model/report
mkdir -p "$out"
daji=target/release/daji
graph=configs/g1_daji_lockstep.toml
follow=(--behaviours all --seeds 5 --seconds 20)
stream=(--behaviours random:10 --switch-every 5 --seconds 60 --seeds 1)
$daji eval "$graph" "${follow[@]}" --teacher --json "$out/teacher_follow.json" | tee "$out/teacher_follow.txt"
$daji eval "$graph" "${follow[@]}" --flow-model "$model" --json "$out/flow_follow.json" | tee "$out/flow_follow.txt"
$daji eval "$graph" "${stream[@]}" --teacher --json "$out/teacher_stream.json" | tee "$out/teacher_stream.txt"
$daji eval "$graph" "${stream[@]}" --flow-model "$model" --json "$out/flow_stream.json" | tee "$out/flow_stream.txt"
if [ -f "$ablation/manifest.toml" ]; then
  $daji eval "$graph" "${follow[@]}" --flow-model "$ablation" --json "$out/nosc_follow.json" | tee "$out/nosc_follow.txt"
  $daji eval "$graph" "${stream[@]}" --flow-model "$ablation" --json "$out/nosc_stream.json" | tee "$out/nosc_stream.txt"
  cp "$ablation/train_log.csv" "$out/nosc_train_log.csv"
fi
# The video: a scripted instruction sequence, one instruction every 5 s (held-out phrasings).
$daji eval "$graph" --flow-model "$model" --seeds 1 --seconds 15 --switch-every 5 \
  --behaviours seq:walk_forward,raise_arms,turn_left \
  --video "$model/instructions.gif" | tee "$out/video.txt"
python3 scripts/plot_flow_report.py "$model" "$model/report.svg"
python3 scripts/flow_report_md.py "$model" > "$out/tables.md"
