#!/usr/bin/env bash
# Smoke run of the main job: `daji launch configs/g1_daji.toml --duration 20` in a private
# network namespace with only loopback (DDS never leaves it); passes when the graph exits 0 and
# the simulated G1's pelvis is still above 0.6 m near the end. Needs root (unshare -n).
#   scripts/smoke.sh [GRAPH] [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
graph=${1:-configs/g1_daji.toml}
seconds=${2:-20}
name=$(sed -n 's/^name = "\(.*\)"/\1/p' "$graph" | head -1)
exec unshare -n bash -euo pipefail -c '
  ip link set lo up
  ip route add 224.0.0.0/4 dev lo
  graph=$1 seconds=$2 name=$3
  log=$(mktemp)
  target/release/daji launch "$graph" --duration "$seconds" >"$log" 2>&1 &
  pid=$!
  sleep $((seconds - 4))
  state=$(target/release/daji echo robot_state --graph "$name" --count 1 --timeout 3 || true)
  rc=0; wait $pid || rc=$?
  echo "[smoke] $state"
  if [ $rc -ne 0 ]; then echo "[smoke] daji launch exited $rc:"; tail -20 "$log"; exit 1; fi
  z=$(echo "$state" | sed -n "s/.*pelvis z \([0-9.]*\) m.*/\1/p")
  [ -n "$z" ] || { echo "[smoke] no robot state from graph $name"; tail -20 "$log"; exit 1; }
  awk -v z="$z" "BEGIN { exit !(z > 0.6) }" || { echo "[smoke] the robot is down (pelvis z $z m)"; exit 1; }
  echo "[smoke] ok: $graph ran ${seconds} s, exit 0, pelvis z $z m"
  rm -f "$log"
' smoke "$graph" "$seconds" "$name"
