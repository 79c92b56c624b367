#!/usr/bin/env bash
# Fixed-seed runs of every stage and the sha256 of what they write, so a refactoring
# can show that nothing a user sees changed: a small dataset, a few captioner epochs,
# captions from it, a tiny text encoder, a few policy steps, an evaluation, and the
# metrics of the demo corpus. Timing fields (`*_s`, `seconds`, `elapsed`...), `provenance` and the
# scratch folder's path are dropped from JSON before hashing; everything else is hashed
# byte for byte.
#
#   scripts/golden-sums.sh                 print the sums
#   scripts/golden-sums.sh --check FILE    compare with FILE (exit 1 on any difference)
#
# The committed sums are data/results/golden-sums.txt. Takes ~3 minutes on 2 cores.
set -euo pipefail
cd "$(dirname "$0")/.."
check=""
if [ "${1:-}" = "--check" ]; then
  check="$2"
fi
cargo build --release --bins -q
B=$PWD/target/release
W=$(mktemp -d)
trap 'rm -rf "$W"' EXIT
q() { "$@" > /dev/null 2>> "$W/stderr" || { cat "$W/stderr" >&2; echo "failed: $*" >&2; exit 2; }; }

q "$B/nrvlm-sim" dataset --out "$W/ds" --preset small --tasks open_drawer,turn_tap,close_drawer --seed 7 --jobs 2
q "$B/nrvlm-gen" train --data "$W/ds" --out "$W/captioner" --epochs 2 --seed 3 --format json
T=prompts/video-step.txt
q "$B/nrvlm-gen" caption --data "$W/ds" --split test --backend nrvlm --model "$W/captioner" --mode video \
  --template $T --out "$W/captions.jsonl" --temperature 0.8 --seed 5
q "$B/nrvlm-gen" caption --data "$W/ds" --split test --backend retrieval --mode video --template $T \
  --out "$W/retrieval.jsonl"
q "$B/nrvlm-policy" tiny-encoder --data "$W/ds" --out "$W/encoder" --seed 1
q "$B/nrvlm-policy" train --data "$W/ds" --out "$W/policy" --steps 6 --batch 4 --seed 7 --points 256 \
  --text-encoder "$W/encoder" --tasks open_drawer,turn_tap --checkpoint-every 3 --log-every 2
q "$B/nrvlm-policy" eval --run "$W/policy" --data "$W/ds" --max-steps 3 --text-encoder "$W/encoder" \
  --out "$W/eval.json" --format json
"$B/nrvlm-metrics" score --hyp data/demo/captioner-terse.jsonl --ref data/demo/references.jsonl \
  --format json > "$W/metrics.json"

# JSON without timings and scratch paths; other files as they are.
python3 - "$W" > "$W/sums.txt" <<'EOF'
import hashlib, json, os, re, sys
root = sys.argv[1]
TIMING = re.compile(r"(_s|_ms|seconds|elapsed|per_s|wall|time|^provenance)$")
def scrub(v):
    if isinstance(v, dict):
        return {k: scrub(x) for k, x in v.items() if not TIMING.search(k)}
    if isinstance(v, list):
        return [scrub(x) for x in v]
    if isinstance(v, str):
        return v.replace(root, "$W")
    return v
def digest(path):
    data = open(path, "rb").read()
    name = os.path.basename(path)
    if name.endswith(".json") or name.endswith(".jsonl"):
        try:
            text = data.decode()
            if name.endswith(".jsonl"):
                lines = [json.dumps(scrub(json.loads(l)), sort_keys=True) for l in text.splitlines() if l.strip()]
                data = "\n".join(lines).encode()
            else:
                data = json.dumps(scrub(json.loads(text)), sort_keys=True).encode()
        except ValueError:
            pass
    return hashlib.sha256(data).hexdigest()
# One line per file, but one per episode folder of the dataset (the sum of its files'
# names and sums), which keeps the list short.
lines = {}
for dirpath, dirs, files in os.walk(root):
    dirs.sort()
    for f in sorted(files):
        if f in ("stderr", "sums.txt"):
            continue
        p = os.path.join(dirpath, f)
        rel = os.path.relpath(p, root)
        parts = rel.split(os.sep)
        key = os.sep.join(parts[:5]) if parts[0] == "ds" and len(parts) > 5 else rel
        lines.setdefault(key, []).append(f"{digest(p)}  {rel}")
for key in sorted(lines):
    entries = lines[key]
    if len(entries) == 1 and entries[0].endswith(key):
        print(entries[0])
    else:
        h = hashlib.sha256("\n".join(entries).encode()).hexdigest()
        print(f"{h}  {key}/ ({len(entries)} files)")
EOF
if [ -n "$check" ]; then
  if diff <(cat "$check") "$W/sums.txt" > "$W/diff"; then
    echo "golden sums: all $(wc -l < "$W/sums.txt") files match $check"
  else
    echo "golden sums differ from $check:" >&2
    cat "$W/diff" >&2
    exit 1
  fi
else
  cat "$W/sums.txt"
fi
