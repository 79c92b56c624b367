#!/usr/bin/env python3
"""Paired exact sign test of two eval runs' per-episode success, on the training tasks, the
novel tasks and all of them (`nrvlm-policy table` pairs runs over all tasks only).

Usage: scripts/sign-test-split.py [--tasks T,..] FIRST SECOND
FIRST and SECOND are each an X.episodes.jsonl (`eval --out X.json` writes it) or several,
joined by commas, pooled: one run's reports on several datasets (other seeds). The two
sides must hold the same episodes, by name and scene seed, after the --tasks filter."""
import json
import math
import sys

# The paper's eight training tasks; the other seven are novel.
TRAIN = {
    "close_box", "close_door", "open_drawer", "push_button", "slide_cabinet_open",
    "turn_tap", "take_umbrella_out_of_umbrella_stand", "open_wine_bottle",
}


def load(paths, tasks):
    episodes = {}
    for path in paths.split(","):
        with open(path) as f:
            for lineno, line in enumerate(f, 1):
                e = json.loads(line)
                if tasks and e["task"] not in tasks:
                    continue
                # A dataset built with another seed reuses the names over other scenes.
                key = (e["episode"], e["seed"])
                if key in episodes:
                    sys.exit(f"{path}: line {lineno}: episode {e['episode']} (seed {e['seed']}) "
                             "is already in an earlier file")
                episodes[key] = e
    return episodes


def sign_test_p(only_first, only_second):
    """Two-sided exact binomial test on the discordant pairs."""
    n = only_first + only_second
    if n == 0:
        return 1.0
    tail = sum(math.comb(n, i) for i in range(min(only_first, only_second) + 1)) / 2**n
    return min(1.0, 2 * tail)


def main():
    args = sys.argv[1:]
    tasks = set()
    if len(args) == 4 and args[0] == "--tasks":
        tasks = set(args[1].split(","))
        args = args[2:]
    if len(args) != 2:
        sys.exit(__doc__)
    a, b = load(args[0], tasks), load(args[1], tasks)
    if a.keys() != b.keys():
        sys.exit(f"{args[0]} and {args[1]} hold different episodes")
    for name, keep in [("train", lambda t: t in TRAIN), ("novel", lambda t: t not in TRAIN),
                       ("all", lambda t: True)]:
        keys = [k for k in a if keep(a[k]["task"])]
        if not keys:
            continue
        first = sum(a[k]["success"] for k in keys)
        second = sum(b[k]["success"] for k in keys)
        only_first = sum(a[k]["success"] and not b[k]["success"] for k in keys)
        only_second = sum(b[k]["success"] and not a[k]["success"] for k in keys)
        p = sign_test_p(only_first, only_second)
        print(f"{name}: {first}/{len(keys)} against {second}/{len(keys)}; only first "
              f"{only_first}, only second {only_second}; p = {p:.3f}" + (f" ({p:.1e})" if p < 0.001 else ""))


if __name__ == "__main__":
    main()
