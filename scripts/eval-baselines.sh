#!/usr/bin/env bash
# Every evaluation row of Table I's four baselines (issue 18) on the dataset's 375 test
# episodes, as scripts/eval-policy.sh does for the NaturalVLM policy: for each method
# whose run has finished training (data/models/nrvlm-<method>/, or RUNS_DIR), the
# references under RLBench's protocol and PerAct's; for the "+ F" methods, which read the
# step instructions, also the step-instruction controls (another variation's, another
# task's, empty, the unseen spoken style, and it with the objects and parts named). The
# plain methods read only the goal, so those controls cannot change their rollouts and
# are not run. A finished row is not redone and an unfinished run is skipped, so the
# script can be run in several sittings. Then Table I (`table --paper`) from these
# reports and the NaturalVLM ones given in POLICY_REPORTS; table-f-vs-plain.md: each
# "+ F" method against its plain version, paired per episode; table-controls.md: each
# "+ F" method's controls against its references, paired likewise.
# Usage: scripts/eval-baselines.sh DS OUT_DIR [POLICY_REPORT.json ...]
set -euo pipefail
[ $# -ge 2 ] || { echo "usage: $0 DS OUT_DIR [POLICY_REPORT.json ...]" >&2; exit 2; }
ds=$1 out=$2
shift 2
cd "$(dirname "$0")/.."
policy=${NRVLM_POLICY:-./target/release/nrvlm-policy}
runs=${RUNS_DIR:-data/models}
[ -x "$policy" ] || cargo build --release -p nrvlm-policy
mkdir -p "$out/inputs"
# The step-instruction controls the "+ F" methods are run with.
control_modes=(wrong-variation wrong-task empty spoken spoken-named)
for mode in "${control_modes[@]}"; do
  [ -f "$out/inputs/$mode.jsonl" ] || $policy perturb --data "$ds" --mode "$mode" --out "$out/inputs/$mode.jsonl"
done
row() { # label run [eval options...]
  local label=$1 run=$2
  shift 2
  [ -f "$out/$label.json" ] || $policy eval --run "$run" --data "$ds" --label "$label" --out "$out/$label.json" "$@" > /dev/null
}
finished() { # run: its state says every step is done
  python3 - "$1/checkpoint/state.json" <<'EOF' 2>/dev/null
import json, sys
s = json.load(open(sys.argv[1]))
sys.exit(0 if s["steps_done"] >= s["steps"] else 1)
EOF
}
files=() refs=()
for method in ibc ibc-f peract peract-f; do
  run=$runs/nrvlm-$method
  if [ ! -f "$run/model.safetensors" ] || ! finished "$run"; then
    echo "$method: no finished run in $run, skipped" >&2
    continue
  fi
  row "$method" "$run"
  row "$method-peract" "$run" --retry-ignoring-collisions
  refs+=("$out/$method.json" "$out/$method-peract.json")
  files+=("$out/$method.json" "$out/$method-peract.json")
  if [ "${method%-f}" != "$method" ]; then
    for mode in "${control_modes[@]}"; do
      row "$method-$mode" "$run" --instructions "$out/inputs/$mode.jsonl"
      files+=("$out/$method-$mode.json")
    done
  fi
done
[ ${#files[@]} -gt 0 ] || { echo "no baseline has finished training" >&2; exit 1; }
$policy table "${files[@]}" --format markdown --failures > "$out/table.md"
# Table I from the references rows only (the controls are in table.md).
$policy table "$@" "${refs[@]}" --paper --format markdown > "$out/table-i.md"
$policy table "$@" "${refs[@]}" --paper --format json > "$out/table-i.json"
# "+ F" against its high-level-only version on the same episodes, per protocol: the first
# report of each table is the reference of its paired sign test.
pairs=$out/table-f-vs-plain.md
: > "$pairs.tmp"
for base in ibc peract; do
  for protocol in "" -peract; do
    a=$out/$base$protocol.json b=$out/$base-f$protocol.json
    [ -f "$a" ] && [ -f "$b" ] || continue
    printf '%s against %s\n\n' "$base-f$protocol" "$base$protocol" >> "$pairs.tmp"
    $policy table "$a" "$b" --format markdown >> "$pairs.tmp"
    echo >> "$pairs.tmp"
  done
done
if [ -s "$pairs.tmp" ]; then mv "$pairs.tmp" "$pairs"; else rm -f "$pairs.tmp"; fi
# Each "+ F" method's step-instruction controls against its own references row (the
# first report), paired per episode: does it read its step instructions?
controls=$out/table-controls.md
: > "$controls.tmp"
for method in ibc-f peract-f; do
  c=("$out/$method.json")
  for mode in "${control_modes[@]}"; do
    [ -f "$out/$method-$mode.json" ] && c+=("$out/$method-$mode.json")
  done
  [ -f "${c[0]}" ] && [ ${#c[@]} -gt 1 ] || continue
  printf '%s: step-instruction controls against its references\n\n' "$method" >> "$controls.tmp"
  $policy table "${c[@]}" --format markdown >> "$controls.tmp"
  echo >> "$controls.tmp"
done
if [ -s "$controls.tmp" ]; then mv "$controls.tmp" "$controls"; else rm -f "$controls.tmp"; fi
cat "$out/table-i.md"
