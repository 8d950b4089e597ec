#!/usr/bin/env bash
# Re-measures the DAJI-Flow report (models/daji-flow-g1/REPORT.md) with `daji eval` in lockstep,
# fixed seeds: instruction following on the development, validation, test and test_everyday
# phrasings (data/phrases/; every behaviour x 5 seeds x 20 s each), streaming (10 rollouts of
# 60 s, a new instruction every 5 s) beside the composite teacher, the no-self-conditioning ablation of the
# pretrain stage when scripts/train_flow.sh's folders for it exist, the open-loop probe, the
# figure and the video. About 90 minutes on 2 cores.
#   scripts/flow_report.sh [MODEL_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
model=${1:-models/daji-flow-g1}
pretrain=models/daji-flow-g1-pretrain
ablation=models/daji-flow-g1-pretrain-no-self-conditioning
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
for set in development validation test data/phrases/test_everyday.toml; do
  name=$(basename $set .toml)
  $daji eval "$graph" "${follow[@]}" --phrasings $set --flow-model "$model" --json "$out/follow_$name.json" | tee "$out/follow_$name.txt"
done
[ -f "$out/teacher_stream.json" ] ||
  $daji eval "$graph" "${stream[@]}" "${teacher[@]}" --json "$out/teacher_stream.json" | tee "$out/teacher_stream.txt"
$daji eval "$graph" "${stream[@]}" --flow-model "$model" --json "$out/stream.json" | tee "$out/stream.txt"
# The paper's Table 5 ablation, at the pretrain stage (the paper's recipe) and its branch
# trained without self-conditioning.
for m in pretrain pretrain_no_self_conditioning; do
  dir=$pretrain; [ "$m" = pretrain ] || dir=$ablation
  [ -f "$dir/manifest.toml" ] || continue
  $daji eval "$graph" "${follow[@]}" --flow-model "$dir" --json "$out/${m}_follow.json" | tee "$out/${m}_follow.txt"
  $daji eval "$graph" "${stream[@]}" --flow-model "$dir" --json "$out/${m}_stream.json" | tee "$out/${m}_stream.txt"
done
[ ! -f "$ablation/train_log.csv" ] || cp "$ablation/train_log.csv" "$out/train_log/pretrain-no-self-conditioning.csv"
# The open-loop probe (no simulator): which behaviour Flow plans for each phrasing, from an
# empty history and after switches.
for set in development validation test; do
  $daji train probe --model "$model" --phrasings $set --every-phrasing --json "$out/probe_$set.json" | tee "$out/probe_$set.txt"
done
$daji train probe --model "$model" --phrasings train --json "$out/probe_train.json" | tee "$out/probe_train.txt"
# The video: a scripted instruction sequence, one instruction every 5 s, and the same on 5 seeds.
$daji eval "$graph" --flow-model "$model" --seeds 1 --seconds 15 --switch-every 5 \
  --behaviours seq:walk_forward,raise_arms,turn_left \
  --video "$model/instructions.gif" | tee "$out/video.txt"
$daji eval "$graph" --flow-model "$model" --seeds 5 --seconds 15 --switch-every 5 \
  --behaviours seq:walk_forward,raise_arms,turn_left --json "$out/video_seeds.json" | tee "$out/video_seeds.txt"
python3 scripts/plot_flow_report.py "$model" "$model/report.svg"
python3 scripts/flow_report_md.py "$model" > "$out/tables.md"
