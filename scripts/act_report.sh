#!/usr/bin/env bash
# Re-measures the DAJI-Act report (models/daji-act-g1/REPORT.md): the paper's Table 1 rows for
# the composite teacher and the distilled model with `daji eval` (lockstep, the same seeds and
# pushes for both), the 60 s rollouts, the figure and the video. About 10 minutes on 2 cores.
#   scripts/act_report.sh [MODEL_DIR] [OUT_DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
model=${1:-models/daji-act-g1}
out=${2:-$model/report}
mkdir -p "$out"
daji=target/release/daji
# configs/g1_act_lockstep.toml with the model under test (next to it: relative paths hold).
graph=$(mktemp -p configs .act-report-XXXX.toml)
trap 'rm -f "$graph"' EXIT
sed "s#\.\./models/daji-act-g1#$(realpath "$model")#g" configs/g1_act_lockstep.toml > "$graph"
common=(--behaviours all --seeds 24 --seconds 20 --push 4:0.4)
# The shipped model's teacher: the PPO walker, FastSAC on the pure sidesteps.
teacher=(--teacher --sidestep-walker configs/policies/holosoma_g1_walk_fastsac.toml --sidestep-gain 2)
$daji eval "$graph" "${common[@]}" "${teacher[@]}" --json "$out/teacher_20s.json" | tee "$out/teacher_20s.txt"
$daji eval "$graph" "${common[@]}" --json "$out/student_20s.json" | tee "$out/student_20s.txt"
long=(--behaviours all --seeds 3 --seconds 60 --push 4:0.4)
$daji eval "$graph" "${long[@]}" "${teacher[@]}" --json "$out/teacher_60s.json" | tee "$out/teacher_60s.txt"
$daji eval "$graph" "${long[@]}" --json "$out/student_60s.json" | tee "$out/student_60s.txt"
$daji eval "$graph" --behaviours walk_and_wave --seeds 1 --seconds 12 --video "$model/walk_and_wave.gif" > /dev/null
# The training curves of every stage: the logs of the runs it was fine-tuned from first.
logs=""
for s in distill teacher-sees-executed teacher-sees-executed-again; do
  [ ! -f "$model/report/train_log/$s.csv" ] || logs="$logs$model/report/train_log/$s.csv,"
done
python3 scripts/plot_act_report.py "$logs$model/train_log.csv" "$out/teacher_20s.json" "$out/student_20s.json" "$model/report.svg"
