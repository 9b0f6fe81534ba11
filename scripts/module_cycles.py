#!/usr/bin/env python3
"""Fails when two modules of a crate import each other (issue 13's rule).

For every crate's `src/`, it collects the `crate::` and `super::` paths each module's non-test
code names (including `use a::{b, c}` lists), resolves them to the longest module they reach,
and reports every pair of modules, neither inside the other, that name each other. The same
is checked between the crate's top-level modules, with each one's submodules counted as it.
A module's own children and parents do not count: a module and its submodules are one unit.
Comments and a file's inline test module (from `#[cfg(test)] mod ... {` to the end) are
skipped. It reads paths, not Rust's name resolution: a name imported through a re-export is
counted where the path it is written with leads.

Usage: python3 scripts/module_cycles.py [ROOT]   (exit 1 and a list when a pair is found)
"""

import collections
import os
import re
import sys

CRATES = ["localize", "synth", "scenarios", "."]


def modules(src):
    out = {}
    for root, _, files in os.walk(src):
        for f in files:
            if not f.endswith(".rs"):
                continue
            path = os.path.join(root, f)
            rel = os.path.relpath(path, src)[:-3].split(os.sep)
            if rel[-1] == "mod":
                rel = rel[:-1]
            if rel in (["lib"], ["main"]):
                rel = []
            out[tuple(rel)] = path
    return out


def named_paths(text):
    found = [m.group(1) for m in re.finditer(r"\b((?:crate|super)(?:::\w+)+)", text)]
    for m in re.finditer(r"\b((?:crate|super)(?:::\w+)*)::\{([^}]*)\}", text):
        for name in re.findall(r"(?:^|,)\s*(\w+)", m.group(2)):
            found.append(m.group(1) + "::" + name)
    return found


def cycles(src):
    mods = modules(src)
    edges = collections.defaultdict(set)
    for mod, path in mods.items():
        if mod and mod[-1] == "tests":
            continue
        text = open(path, encoding="utf-8").read()
        # A test module: `#[cfg(test)] mod tests;` names a file (skipped above); an inline
        # one runs to the end of the file, as this workspace writes them.
        inline = re.search(r"#\[cfg\(test\)\]\s*(?:pub(?:\(\w+\))?\s+)?mod\s+\w+\s*\{", text)
        if inline:
            text = text[: inline.start()]
        text = "\n".join(line for line in text.split("\n") if not line.strip().startswith("//"))
        for named in named_paths(text):
            parts = named.split("::")
            if parts[0] == "crate":
                base, parts = (), parts[1:]
            else:
                base = mod
                while parts and parts[0] == "super":
                    base, parts = base[:-1], parts[1:]
            target = base
            for part in parts:
                if target + (part,) not in mods:
                    break
                target += (part,)
            related = mod[: len(target)] == target or target[: len(mod)] == mod
            if target and not related:
                edges[mod].add(target)
    # The same at the crate's top level: `floor::view` naming `simd` and `simd` naming
    # `floor` is a cycle between `floor` and `simd`.
    for a, targets in list(edges.items()):
        for b in list(targets):
            if a[:1] != b[:1]:
                edges[a[:1]].add(b[:1])
    pairs = set()
    for a, targets in edges.items():
        for b in targets:
            if a in edges.get(b, ()):
                pairs.add(tuple(sorted(("::".join(a), "::".join(b)))))
    return sorted(pairs)


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "."
    bad = []
    for crate in CRATES:
        for a, b in cycles(os.path.join(root, crate, "src")):
            bad.append(f"{crate}/src: `{a}` and `{b}` import each other")
    if bad:
        print("\n".join(bad))
        sys.exit(1)
    print("no two modules import each other")


if __name__ == "__main__":
    main()
