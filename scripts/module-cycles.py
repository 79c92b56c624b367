#!/usr/bin/env python3
"""Import circles between the source files of each crate of the workspace.

A file depends on another file of the same crate when it names an item defined there
by a path: `use crate::b::X`, `crate::b::f()`, `super::X`, `child::Y`. An item reached
through a re-export (`pub use inner::X` in a parent) counts as its defining file's. A
module and its own submodules are one house (a trait in `backend/mod.rs` that each
`backend/*.rs` implements and `open` dispatches to): edges between them do not count;
every other pair of files must not depend on each other, directly or round a longer
circle. Paths in a file's inline test module are read against that file.

    scripts/module-cycles.py            every crate of the workspace; exit 1 on a circle
    scripts/module-cycles.py --graph    also print each file's dependencies
"""
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CRATES = [".", "core", "nn", "metrics", "sim", "gen", "policy"]
IDENT = r"[A-Za-z_][A-Za-z0-9_]*"


def module_files(src):
    """Module path (tuple) -> file, for one crate's src/ (the library, or the binary)."""
    mods = {}
    for dirpath, _, files in os.walk(src):
        for f in files:
            if not f.endswith(".rs"):
                continue
            rel = os.path.relpath(os.path.join(dirpath, f), src)
            parts = rel[:-3].split(os.sep)
            if parts in (["lib"], ["main"]):
                parts = []
            elif parts[-1] == "mod":
                parts = parts[:-1]
            mods.setdefault(tuple(parts), os.path.join(dirpath, f))
    return mods


def strip_comments(text):
    """The text without comments, string contents and char literals (one pass, so a
    `//` inside a string or a `"` inside a comment is read as what it is)."""
    out, i, n = [], 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            i = n if j < 0 else j
        elif text.startswith("/*", i):
            depth, i = 1, i + 2
            while i < n and depth:
                if text.startswith("/*", i):
                    depth, i = depth + 1, i + 2
                elif text.startswith("*/", i):
                    depth, i = depth - 1, i + 2
                else:
                    i += 1
        elif (m := re.match(r'b?r(#*)"', text[i:i + 8])) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            end = '"' + m.group(1)
            j = text.find(end, i + len(m.group(0)))
            out.append('""')
            i = n if j < 0 else j + len(end)
        elif c == '"':
            i += 1
            while i < n and text[i] != '"':
                i += 2 if text[i] == "\\" else 1
            out.append('""')
            i += 1
        elif c == "'" and (m := re.match(r"'(\\.[^']*|[^\\'])'", text[i:i + 12])):
            out.append("' '")
            i += len(m.group(0))
        else:
            out.append(c)
            i += 1
    return "".join(out)


def expand_use(tree):
    """`a::{b, c::{d as f, e}}` -> [a::b, a::c::d@f, a::c::e] (as segment lists; an
    alias stays on the last segment after `@`)."""
    tree = re.sub(r"\s+as\s+", "@", tree)
    tree = re.sub(r"\s+", "", tree)
    out = []

    def walk(prefix, s):
        depth, start, items = 0, 0, []
        for i, ch in enumerate(s):
            if ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
            elif ch == "," and depth == 0:
                items.append(s[start:i])
                start = i + 1
        items.append(s[start:])
        for item in items:
            if not item:
                continue
            if "{" in item:
                head, rest = item.split("{", 1)
                head = [p for p in head.split("::") if p]
                walk(prefix + head, rest[: rest.rfind("}")])
            else:
                out.append(prefix + [p for p in item.split("::") if p])

    walk([], tree)
    return out


def paths_in(text):
    """Every crate/super/self path of a text, as segment lists."""
    found = []
    for m in re.finditer(r"\buse\s+([^;]*);", text):
        found.extend(p[:-1] + [p[-1].split("@")[0]] for p in expand_use(m.group(1)) if p)
    body = re.sub(r"\buse\s+[^;]*;", " ", text)
    for m in re.finditer(rf"\$?\b((?:crate|super|self|[a-z_][a-z0-9_]*)(?:::{IDENT})+)", body):
        found.append(m.group(1).lstrip("$").split("::"))
    return found


def resolve(segments, here, mods, reexports=None, depth=0):
    """The module (with a file) a path names, or None for another crate's. `here` ends
    in "#inline" for the text of a file's inline module, whose `super` is the file."""
    inline = bool(here) and here[-1] == "#inline"
    module = list(here[:-1] if inline else here)
    segs = list(segments)
    if not segs:
        return None
    if segs[0] == "crate":
        base, segs = [], segs[1:]
    elif segs[0] in ("super", "self"):
        base = module
        if inline and segs[0] == "super":
            segs = segs[1:]
        while segs and segs[0] in ("super", "self"):
            if segs[0] == "super":
                base = base[:-1]
            segs = segs[1:]
    elif tuple(module + [segs[0]]) in mods:
        # A path relative to this module: `child::X` (2018 edition paths).
        base = module
    else:
        return None
    path = base + segs
    for n in range(len(path), -1, -1):
        if tuple(path[:n]) in mods:
            target = tuple(path[:n])
            # An item a module re-exports (`pub use child::X`) is the defining module's.
            if n < len(path) and reexports is not None and depth < 8:
                via = reexports.get(target, {}).get(path[n])
                if via is not None:
                    return resolve(list(via) + path[n:], (), mods, reexports, depth + 1) or target
            return target
    return None


def reexports_of(mods, texts):
    """Per module, each name it re-exports -> the path (crate-absolute) it comes from."""
    out = {}
    for mod, text in texts.items():
        names = {}
        for m in re.finditer(r"\bpub(?:\([a-z]+\))?\s+use\s+([^;]*);", text):
            for path in expand_use(m.group(1)):
                item, _, alias = path[-1].partition("@")
                name = alias or item
                target = resolve(path[:-1] + [item], mod, mods)
                if target is not None and name not in ("*", "self"):
                    names[name] = list(target)
        out[mod] = names
    return out


def nested(a, b):
    """Whether one module contains the other (a parent and its descendants)."""
    return a[: len(b)] == b or b[: len(a)] == a


def crate_graph(src):
    mods = module_files(src)
    graph = {m: set() for m in mods}
    texts = {m: strip_comments(open(f, encoding="utf-8").read()) for m, f in mods.items()}
    reexports = reexports_of(mods, texts)
    for mod, file in mods.items():
        text = texts[mod]
        # An inline module at the file's top level (tests): its `super` is this file.
        inline = re.search(rf"(?m)^(?:pub(?:\([a-z]+\))?\s+)?mod\s+{IDENT}\s*\{{", text)
        parts = [(text, mod)] if not inline else [(text[: inline.start()], mod), (text[inline.end():], mod + ("#inline",))]
        for chunk, here in parts:
            for p in paths_in(chunk):
                target = resolve(p, here, mods, reexports)
                if target is not None and not nested(target, mod):
                    graph[mod].add(target)
    return mods, graph


def circles(graph):
    """Tarjan's strongly connected components of two or more nodes."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]
    sys.setrecursionlimit(10000)

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main():
    show = "--graph" in sys.argv[1:]
    bad = 0
    files = 0
    for crate in CRATES:
        src = os.path.join(ROOT, crate, "src")
        # The binary of a package with a library is its own crate root.
        roots = [src]
        for root in roots:
            mods, graph = crate_graph(root)
            files += len(mods)
            name = lambda m: os.path.relpath(mods[m], ROOT)
            if show:
                for m in sorted(graph):
                    print(f"{name(m)} -> {', '.join(name(t) for t in sorted(graph[m])) or '-'}")
            for comp in circles(graph):
                bad += 1
                print(f"circle in {crate}: " + " <-> ".join(name(m) for m in comp))
    if bad:
        print(f"{bad} import circle(s) among {files} files", file=sys.stderr)
        return 1
    print(f"no import circle among {files} files of {len(CRATES)} crates")
    return 0


if __name__ == "__main__":
    sys.exit(main())
