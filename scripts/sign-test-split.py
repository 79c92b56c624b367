#!/usr/bin/env python3
"""Paired exact sign test of two eval runs' per-episode success, on the training tasks, the
novel tasks and all of them (`nrvlm-policy table` pairs runs over all tasks only).

Usage: scripts/sign-test-split.py FIRST.episodes.jsonl SECOND.episodes.jsonl
Both files must hold the same episodes (`eval --out X.json` writes X.episodes.jsonl)."""
import json
import math
import sys

# The paper's eight training tasks; the other seven are novel.
TRAIN = {
    "close_box", "close_door", "open_drawer", "push_button", "slide_cabinet_open",
    "turn_tap", "take_umbrella_out_of_umbrella_stand", "open_wine_bottle",
}


def load(path):
    with open(path) as f:
        return {e["episode"]: e for e in map(json.loads, f)}


def sign_test_p(only_first, only_second):
    """Two-sided exact binomial test on the discordant pairs."""
    n = only_first + only_second
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(only_first, only_second) + 1)) / 2**n
    return min(1.0, 2 * tail)


def main():
    if len(sys.argv) != 3:
        sys.exit(__doc__)
    a, b = load(sys.argv[1]), load(sys.argv[2])
    if a.keys() != b.keys():
        sys.exit(f"{sys.argv[1]} and {sys.argv[2]} hold different episodes")
    for name, keep in [("train", lambda t: t in TRAIN), ("novel", lambda t: t not in TRAIN),
                       ("all", lambda t: True)]:
        keys = [k for k in a if keep(a[k]["task"])]
        first = sum(a[k]["success"] for k in keys)
        second = sum(b[k]["success"] for k in keys)
        only_first = sum(a[k]["success"] and not b[k]["success"] for k in keys)
        only_second = sum(b[k]["success"] and not a[k]["success"] for k in keys)
        print(f"{name}: {first}/{len(keys)} against {second}/{len(keys)}; only first "
              f"{only_first}, only second {only_second}; p = {sign_test_p(only_first, only_second):.3f}")


if __name__ == "__main__":
    main()
