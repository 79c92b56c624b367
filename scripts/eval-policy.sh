#!/usr/bin/env bash
# Every evaluation row of the README's policy table for a trained prompt run and its
# w/o-prompt twin, on the dataset's 375 test episodes (25 per task): the references
# under RLBench's protocol (no retry) and PerAct's (retry ignoring collisions), and the
# controls (wrong variation, wrong task, shuffled, empty step instructions, the generic
# goal, an unseen spoken phrasing, and that phrasing with the objects and parts named),
# each report with its per-episode JSONL, then the table with paired tests against the
# first row. A finished row is not redone, so the script can be run in several
# sittings; NOPROMPT_RUN "-" skips the w/o-prompt rows (for a sitting before that run
# has finished) and the table has the rows there are.
# Usage: scripts/eval-policy.sh DS PROMPT_RUN NOPROMPT_RUN OUT_DIR
set -euo pipefail
[ $# -eq 4 ] || { echo "usage: $0 DS PROMPT_RUN NOPROMPT_RUN OUT_DIR" >&2; exit 2; }
ds=$1 prompt=$2 noprompt=$3 out=$4
cd "$(dirname "$0")/.."
policy=${NRVLM_POLICY:-./target/release/nrvlm-policy}
[ -x "$policy" ] || cargo build --release -p nrvlm-policy
# The control files are made again from the dataset and the seed, so they are kept out
# of git (inputs/ is ignored); the reports and per-episode JSONL are committed.
mkdir -p "$out/inputs"
for mode in wrong-variation wrong-task shuffle empty spoken spoken-named; do
  [ -f "$out/inputs/$mode.jsonl" ] || $policy perturb --data "$ds" --mode "$mode" --out "$out/inputs/$mode.jsonl"
done
row() { # label run [eval options...]
  local label=$1 run=$2
  shift 2
  [ -f "$out/$label.json" ] || $policy eval --run "$run" --data "$ds" --label "$label" --out "$out/$label.json" "$@" > /dev/null
}
row ours "$prompt"
row ours-peract "$prompt" --retry-ignoring-collisions
row wrong-variation "$prompt" --instructions "$out/inputs/wrong-variation.jsonl"
row wrong-task "$prompt" --instructions "$out/inputs/wrong-task.jsonl"
row shuffled "$prompt" --instructions "$out/inputs/shuffle.jsonl"
row empty "$prompt" --instructions "$out/inputs/empty.jsonl"
row generic-goal "$prompt" --generic-goal
row spoken "$prompt" --instructions "$out/inputs/spoken.jsonl"
row spoken-named "$prompt" --instructions "$out/inputs/spoken-named.jsonl"
if [ "$noprompt" != - ]; then
  row wo-prompt "$noprompt"
  row wo-prompt-peract "$noprompt" --retry-ignoring-collisions
fi
# The table of the rows there are, in this order, each paired with the first.
labels=(ours ours-peract wo-prompt wo-prompt-peract wrong-variation wrong-task shuffled empty generic-goal spoken spoken-named)
files=()
for l in "${labels[@]}"; do [ ! -f "$out/$l.json" ] || files+=("$out/$l.json"); done
$policy table "${files[@]}" --format markdown --failures > "$out/table.md"
$policy table "${files[@]}" --format json > "$out/table.json"
cat "$out/table.md"
