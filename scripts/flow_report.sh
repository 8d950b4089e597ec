#!/usr/bin/env bash
# Re-measures the DAJI-Flow report (models/daji-flow-g1/REPORT.md) with `daji eval` in lockstep,
# fixed seeds: instruction following on the two validation sets (data/phrases/validation.toml,
# validation_requests.toml) and on the test sets
# (data/phrases/test_requests.toml, test_everyday.toml; every behaviour x 5 seeds x 20 s each),
# streaming (10 rollouts of 60 s, a new instruction every 5 s) beside the composite teacher, the
# self-conditioning ablation (the paper's Table 5) when scripts/train_flow.sh --ablation has
# trained it, the understanding check, the figure and the video. About 20 minutes on 2 cores.
# A test set is reported once per model: its files, once written, are kept (choices are made on
# the validation set only).
#   scripts/flow_report.sh [MODEL_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
model=${1:-models/daji-flow-g1}
ablation=$model-self-conditioning
out=$model/report
mkdir -p "$out"
daji=target/release/daji
graph=configs/g1_daji_lockstep.toml
follow=(--behaviours all --seeds 5 --seconds 20)
stream=(--behaviours random:10 --switch-every 5 --seconds 60 --seeds 1)
# The composite teacher DAJI-Act was distilled from: PPO, FastSAC on the sidesteps. Its rows
# depend on DAJI-Act and the seeds only: kept when present (delete report/teacher_* to redo).
teacher=(--teacher --sidestep-walker configs/policies/holosoma_g1_walk_fastsac.toml --sidestep-gain 2)
[ -f "$out/teacher_follow.json" ] ||
  $daji eval "$graph" "${follow[@]}" "${teacher[@]}" --json "$out/teacher_follow.json" | tee "$out/teacher_follow.txt"
$daji eval "$graph" "${follow[@]}" --phrasings validation --flow-model "$model" \
  --json "$out/follow_validation.json" | tee "$out/follow_validation.txt"
$daji eval "$graph" "${follow[@]}" --phrasings data/phrases/validation_requests.toml --flow-model "$model" \
  --json "$out/follow_validation_requests.json" | tee "$out/follow_validation_requests.txt"
for set in data/phrases/test_requests.toml data/phrases/test_everyday.toml; do
  name=$(basename $set .toml)
  [ -f "$out/follow_$name.txt" ] ||
    $daji eval "$graph" "${follow[@]}" --phrasings $set --flow-model "$model" \
      --json "$out/follow_$name.json" | tee "$out/follow_$name.txt"
done
[ -f "$out/teacher_stream.json" ] ||
  $daji eval "$graph" "${stream[@]}" "${teacher[@]}" --json "$out/teacher_stream.json" | tee "$out/teacher_stream.txt"
$daji eval "$graph" "${stream[@]}" --flow-model "$model" --json "$out/stream.json" | tee "$out/stream.txt"
# The paper's Table 5: the same run with scheduled self-conditioning.
if [ -f "$ablation/manifest.toml" ]; then
  $daji eval "$graph" "${follow[@]}" --phrasings validation --flow-model "$ablation" \
    --json "$out/self_conditioning_follow.json" | tee "$out/self_conditioning_follow.txt"
  $daji eval "$graph" "${stream[@]}" --flow-model "$ablation" --json "$out/self_conditioning_stream.json" |
    tee "$out/self_conditioning_stream.txt"
  cp "$ablation/train_log.csv" "$out/self_conditioning_train_log.csv"
fi
$daji flow scope "$model" --lexicon | tee "$out/scope.txt"
# The video: a scripted instruction sequence, one instruction every 5 s, and the same on 5 seeds.
$daji eval "$graph" --flow-model "$model" --seeds 1 --seconds 15 --switch-every 5 \
  --behaviours seq:walk_forward,raise_arms,turn_left \
  --video "$model/instructions.gif" | tee "$out/video.txt"
$daji eval "$graph" --flow-model "$model" --seeds 5 --seconds 15 --switch-every 5 \
  --behaviours seq:walk_forward,raise_arms,turn_left --json "$out/video_seeds.json" | tee "$out/video_seeds.txt"
python3 scripts/plot_flow_report.py "$model" "$model/report.svg"
python3 scripts/flow_report_md.py "$model" > "$out/tables.md"
