#!/usr/bin/env python3
"""Checks two rules of the code's arrangement (issue 19) in every crate of the repository:

1. no import cycle between the modules of a crate: module A uses B (a `use` or a path
   `crate::b::..`, `super::..`, `child::..` in its code) and B uses A, directly or through
   others. `mod x;` declarations and `pub use` re-exports are not uses (a parent that declares
   and re-exports its children does not depend on them); test modules are left out;
2. no non-test function longer than --max-fn lines (default 100), from its `fn` line to its
   closing brace.

Usage: tools/check-structure.py [--max-fn N] [--list-fn M] [--graph] [--repo DIR]
  --list-fn M   also list every non-test function over M lines (a report, not a failure)
  --graph       print each crate's module graph (the edges) too
Exits 1 when a rule is broken, naming the cycle or the function.
It reads the code as text (comments, strings and `#[cfg(test)]` items stripped), the way a
reader would: an edge it prints can be checked at the file and line it names.
"""

import argparse
import os
import re
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SKIP_DIRS = {"target", ".git", ".venv", "node_modules", "generated"}


def strip_code(text):
    """The text with comments, string/char literals and test items blanked (lines kept)."""
    out = []
    i, n = 0, len(text)
    while i < n:
        c = text[i]
        if text.startswith("//", i):
            j = text.find("\n", i)
            j = n if j < 0 else j
            i = j
        elif text.startswith("/*", i):
            depth, j = 1, i + 2
            while j < n and depth:
                if text.startswith("/*", j):
                    depth, j = depth + 1, j + 2
                elif text.startswith("*/", j):
                    depth, j = depth - 1, j + 2
                else:
                    j += 1
            out.append("\n" * text.count("\n", i, j))
            i = j
        elif c == "r" and re.match(r'r#*"', text[i:i + 10]) and (i == 0 or not (text[i - 1].isalnum() or text[i - 1] == "_")):
            m = re.match(r'r(#*)"', text[i:])
            end = text.find('"' + m.group(1), i + len(m.group(0)))
            end = n if end < 0 else end + 1 + len(m.group(1))
            out.append('""' + "\n" * text.count("\n", i, end))
            i = end
        elif c == '"':
            j = i + 1
            while j < n and text[j] != '"':
                j += 2 if text[j] == "\\" else 1
            out.append('""' + "\n" * text.count("\n", i, j))
            i = j + 1
        elif c == "'":
            m = re.match(r"'(\\.[^']*|[^\\'])'", text[i:])
            if m:
                out.append("''")
                i += len(m.group(0))
            else:  # a lifetime
                out.append(c)
                i += 1
        else:
            out.append(c)
            i += 1
    return drop_test_items("".join(out))


def block_end(text, start):
    """Index just past the `{...}` block whose `{` is the first at or after start."""
    i = text.find("{", start)
    semi = text.find(";", start)
    if i < 0 or (0 <= semi < i):
        return (semi + 1) if semi >= 0 else len(text)
    depth = 0
    for j in range(i, len(text)):
        if text[j] == "{":
            depth += 1
        elif text[j] == "}":
            depth -= 1
            if depth == 0:
                return j + 1
    return len(text)


def drop_test_items(text):
    """Blanks every item under #[cfg(test)] (usually `mod tests { .. }`), keeping newlines."""
    while True:
        m = re.search(r"#\[cfg\(test\)\]", text)
        if not m:
            return text
        end = block_end(text, m.end())
        text = text[:m.start()] + "\n" * text.count("\n", m.start(), end) + text[end:]


# ------------------------------------------------------------------------------ crates

def crates():
    """(crate dir, [root files]) of every crate: src/lib.rs and src/main.rs, src/bin/*.rs."""
    found = []
    for cargo in sorted(REPO.rglob("Cargo.toml")):
        if any(part in SKIP_DIRS for part in cargo.relative_to(REPO).parts):
            continue
        src = cargo.parent / "src"
        roots = [p for p in (src / "lib.rs", src / "main.rs") if p.is_file()]
        roots += sorted((src / "bin").glob("*.rs")) if (src / "bin").is_dir() else []
        if roots:
            found.append((cargo.parent, roots))
    return found


def module_files(root):
    """{module path tuple: file} of the crate rooted at `root` (following `mod x;`)."""
    mods = {(): root}
    todo = [((), root)]
    while todo:
        path, f = todo.pop()
        code = strip_code(f.read_text())
        if f.name in ("lib.rs", "main.rs", "mod.rs") or f.parent.name == "bin" and path == ():
            base = f.parent
        else:
            base = f.parent / f.stem
        for m in re.finditer(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+(\w+)\s*;", code, re.M):
            name = m.group(1)
            for cand in (base / f"{name}.rs", base / name / "mod.rs"):
                if cand.is_file():
                    mods[path + (name,)] = cand
                    todo.append((path + (name,), cand))
                    break
    return mods


def use_paths(code):
    """Every path a file uses: (segments, line) from `use` trees (not `pub use`) and inline
    `a::b::c` paths."""
    paths = []
    for m in re.finditer(r"(?m)^(\s*)(pub(?:\([^)]*\))?\s+)?use\s+([^;]+);", code):
        if m.group(2) and m.group(2).strip() == "pub":
            continue  # a re-export
        line = code.count("\n", 0, m.start()) + 1
        tree = re.sub(r"\s*([{},]|::)\s*", r"\1", re.sub(r"\s+", " ", m.group(3).strip()))
        for p in expand_use(tree):
            paths.append((p, line))
    body = re.sub(r"(?m)^\s*(pub(?:\([^)]*\))?\s+)?use\s+[^;]+;", lambda x: "\n" * x.group(0).count("\n"), code)
    for m in re.finditer(r"\b((?:\w+::)+\w+)", body):
        line = body.count("\n", 0, m.start()) + 1
        paths.append((m.group(1).split("::"), line))
    return paths


def expand_use(tree, prefix=()):
    """`a::{b, c::d}` -> [[a, b], [a, c, d]]."""
    if "{" not in tree:
        segs = tree.split(" as ")[0].split("::")
        return [list(prefix) + [s for s in segs if s and s != "*"]]
    head, rest = tree.split("{", 1)
    inner = rest[:rest.rfind("}")]
    head_segs = [s for s in head.split("::") if s]
    parts, depth, cur = [], 0, ""
    for ch in inner:
        if ch == "," and depth == 0:
            parts.append(cur)
            cur = ""
            continue
        depth += ch == "{"
        depth -= ch == "}"
        cur += ch
    parts.append(cur)
    out = []
    for p in parts:
        if p == "self":
            out.append(list(prefix) + head_segs)
        elif p:
            out += expand_use(p, tuple(prefix) + tuple(head_segs))
    return out


def resolve(here, segs, mods):
    """The module (tuple) a path used in module `here` points into, or None (another crate,
    a std path, a local type)."""
    if not segs:
        return None
    if segs[0] == "crate":
        base, rest = (), segs[1:]
    elif segs[0] in ("super", "self"):
        base = here
        rest = list(segs)
        while rest and rest[0] in ("super", "self"):
            if rest[0] == "super":
                base = base[:-1]
            rest = rest[1:]
    elif here + (segs[0],) in mods:
        base, rest = here, segs
    else:
        return None
    target = base
    for s in rest:
        if target + (s,) in mods:
            target = target + (s,)
        else:
            break
    return target


def find_cycles(graph):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, sccs, counter = {}, {}, [], set(), [], [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, {}):
            if w not in index:
                strong(w)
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
                sccs.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in list(graph):
        if v not in index:
            strong(v)
    return sccs


def check_cycles(show_graph):
    broken = 0
    for crate_dir, roots in crates():
        for root in roots:
            mods = module_files(root)
            graph = {m: {} for m in mods}
            for here, f in mods.items():
                code = strip_code(f.read_text())
                for segs, line in use_paths(code):
                    t = resolve(here, segs, mods)
                    if t is not None and t != here:
                        graph[here].setdefault(t, f"{f.relative_to(REPO)}:{line}")
            name = f"{crate_dir.relative_to(REPO) or '.'} ({root.relative_to(crate_dir)})"
            if show_graph:
                print(f"{name}:")
                for a in sorted(graph):
                    for b, where in sorted(graph[a].items()):
                        print(f"  {'::'.join(a) or 'crate'} -> {'::'.join(b) or 'crate'}  ({where})")
            for comp in find_cycles(graph):
                broken += 1
                names = ["::".join(m) or "crate" for m in comp]
                print(f"cycle in {name}: {' , '.join(names)}")
                for a in comp:
                    for b, where in graph[a].items():
                        if b in comp:
                            print(f"    {'::'.join(a) or 'crate'} -> {'::'.join(b) or 'crate'}  ({where})")
    return broken


# ------------------------------------------------------------------------------ functions

FN = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?(?:const\s+)?(?:async\s+)?(?:unsafe\s+)?(?:extern\s+\"C\"\s+)?fn\s+(\w+)", re.M)


def functions():
    """(lines, file, name, first line) of every non-test function of the repository's Rust
    sources (tests/, benches/ and test modules left out)."""
    out = []
    for f in sorted(REPO.rglob("*.rs")):
        rel = f.relative_to(REPO)
        if any(p in SKIP_DIRS or p in ("tests", "benches") for p in rel.parts):
            continue
        code = strip_code(f.read_text())
        for m in FN.finditer(code):
            end = block_end(code, m.end())
            if code[end - 1] != "}":
                continue  # a declaration without a body
            first = code.count("\n", 0, m.start() + len(m.group(0)) - len(m.group(0).lstrip("\n"))) + 1
            last = code.count("\n", 0, end) + 1
            out.append((last - first + 1, str(rel), m.group(1), first))
    return out


def main():
    global REPO
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--max-fn", type=int, default=100)
    ap.add_argument("--list-fn", type=int, default=None)
    ap.add_argument("--graph", action="store_true")
    ap.add_argument("--repo", type=Path, default=REPO, help="another checkout")
    args = ap.parse_args()
    REPO = args.repo.resolve()
    cycles = check_cycles(args.graph)
    fns = sorted(functions(), reverse=True)
    long = [f for f in fns if f[0] > args.max_fn]
    for n, f, name, line in long:
        print(f"function over {args.max_fn} lines: {f}:{line} {name} ({n} lines)")
    if args.list_fn is not None:
        for n, f, name, line in fns:
            if n > args.list_fn:
                print(f"  {n:4} {f}:{line} {name}")
    print(f"{cycles} import cycle(s), {len(long)} function(s) over {args.max_fn} lines, "
          f"{len(fns)} functions, longest {fns[0][0] if fns else 0} lines")
    return 1 if cycles or long else 0


if __name__ == "__main__":
    sys.exit(main())
