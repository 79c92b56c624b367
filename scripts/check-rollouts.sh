#!/usr/bin/env bash
# Rolls out Ours (the step-text run), I-BC + F and PerAct + F on the first N test
# episodes of each task of dataset DS and compares every per-episode line with the
# committed one of the same episode (data/results/policy/{steptext/ours,baselines/*}):
# a refactoring must leave them byte for byte. DS is a test split of the full dataset's
# seed, e.g. `nrvlm-sim dataset --out DS --seed 0 --splits test --tasks close_box,lamp_on`.
# Usage: scripts/check-rollouts.sh DS [N]   (exit 1 on any line that differs)
set -euo pipefail
[ $# -ge 1 ] || { echo "usage: $0 DS [N]" >&2; exit 2; }
ds=$1 n=${2:-3}
cd "$(dirname "$0")/.."
policy=${NRVLM_POLICY:-./target/release/nrvlm-policy}
[ -x "$policy" ] || cargo build --release -p nrvlm-policy
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
for m in ours:nrvlm-policy-steptext:steptext/ours ibc-f:nrvlm-ibc-f:baselines/ibc-f peract-f:nrvlm-peract-f:baselines/peract-f; do
  IFS=: read -r label run ref <<< "$m"
  $policy eval --run "data/models/$run" --data "$ds" --episodes-per-task "$n" --label "$label" \
    --out "$W/$label.json" > /dev/null
  python3 - "$W/$label.episodes.jsonl" "data/results/policy/$ref.episodes.jsonl" "$label" <<'PY'
import json, sys
new = open(sys.argv[1]).read().splitlines()
old = {json.loads(l)["episode"]: l for l in open(sys.argv[2]).read().splitlines()}
same = sum(old.get(json.loads(l)["episode"]) == l for l in new)
print(f"{sys.argv[3]}: {same} of {len(new)} episode lines byte-identical to {sys.argv[2]}")
sys.exit(0 if same == len(new) else 1)
PY
done
