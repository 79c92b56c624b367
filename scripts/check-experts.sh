#!/usr/bin/env bash
# Expert success of every task and variation over 50 episodes at two seeds, as
# `nrvlm-sim check` reports it; writes data/results/sim/check-seed<S>.jsonl (one JSON
# report per task) and prints a summary. Usage: scripts/check-experts.sh [SEED...]
set -euo pipefail
cd "$(dirname "$0")/.."
sim=./target/release/nrvlm-sim
[ -x "$sim" ] || cargo build --release -p nrvlm-sim
seeds=("$@")
[ $# -gt 0 ] || seeds=(1000 2000)
mkdir -p data/results/sim
for seed in "${seeds[@]}"; do
  out=data/results/sim/check-seed$seed.jsonl
  : > "$out.tmp"
  for task in $($sim tasks --format json | python3 -c 'import json,sys; print(" ".join(t["name"] for t in json.load(sys.stdin)))'); do
    $sim check --task "$task" --episodes 50 --seed "$seed" --format json >> "$out.tmp"
  done
  mv "$out.tmp" "$out"
done
