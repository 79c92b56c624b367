#!/usr/bin/env bash
# Renders the README's views figure: the four cameras after the expert of every task,
# variation 1, seed 0, tiled two tasks per row in registry order. Needs python3 with
# Pillow (pip install pillow). Usage: scripts/render-views.sh [OUT.png]
set -euo pipefail
cd "$(dirname "$0")/.."
out=${1:-docs/images/views-after-expert.png}
sim=./target/release/nrvlm-sim
[ -x "$sim" ] || cargo build --release -p nrvlm-sim
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
tasks=$($sim tasks --format json | python3 -c 'import json,sys; print(" ".join(t["name"] for t in json.load(sys.stdin)))')
for t in $tasks; do
  $sim render --task "$t" --variation 1 --seed 0 --after-expert --out "$tmp/$t" > /dev/null
done
python3 - "$tmp" "$out" $tasks <<'PY'
import sys
from PIL import Image
tmp, out, tasks = sys.argv[1], sys.argv[2], sys.argv[3:]
cams = ["front", "left_shoulder", "right_shoulder", "wrist"]
rows = (len(tasks) + 1) // 2
sheet = Image.new("RGB", (128 * 8, 128 * rows))
for i, t in enumerate(tasks):
    for j, c in enumerate(cams):
        sheet.paste(Image.open(f"{tmp}/{t}/{c}.png"), ((i % 2) * 512 + j * 128, (i // 2) * 128))
sheet.save(out + ".tmp.png")
PY
mv "$out.tmp.png" "$out"
echo "wrote $out"
