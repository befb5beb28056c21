#!/usr/bin/env python3
"""No circles in the import graph between a crate's files, and no source file over 400 lines.

Each `crate::…`, `super::…` and `self::…` path in a file's code (comments and the
`#[cfg(test)] mod tests { … }` at its end left out) is an edge to the module file it names; a
strongly connected set of more than one file is a circle.

    .ci/import-cycles.py learner/src sim/src …   (exits 1 naming each circle and long file)
"""

import os
import re
import sys

MAX_LINES = 400


def modules(root: str) -> dict[str, str]:
    """Module path ("env::robot") → file, for every .rs file under a crate's src folder."""
    out = {}
    for folder, _, files in os.walk(root):
        for name in files:
            if name.endswith(".rs"):
                path = os.path.join(folder, name)
                parts = os.path.relpath(path, root)[:-3].split(os.sep)
                if parts[-1] in ("mod", "lib", "main"):
                    parts = parts[:-1]
                out["::".join(parts)] = path
    return out


def resolve(path: str, current: str, mods: dict[str, str]) -> str | None:
    """The module file a `crate::a::b`, `super::x` or `self::y` path lands in (the longest prefix
    that is a file)."""
    segs = path.split("::")
    here = current.split("::") if current else []
    if segs[0] == "crate":
        base, segs = [], segs[1:]
    elif segs[0] == "self":
        base, segs = here, segs[1:]
    else:
        base = here[:-1]
        segs = segs[1:]
        while segs and segs[0] == "super":
            base, segs = base[:-1], segs[1:]
    best = None
    for i in range(len(segs) + 1):
        candidate = "::".join(base + segs[:i])
        if candidate in mods:
            best = candidate
    return best


def edges(mods: dict[str, str]) -> dict[str, set[str]]:
    out = {}
    for module, file in mods.items():
        code = open(file).read()
        code = re.sub(r"#\[cfg\(test\)\]\s*mod tests \{.*", "", code, flags=re.S)
        code = re.sub(r"//[^\n]*", "", code)
        paths = re.findall(r"\b((?:crate|super|self)(?:::\w+)+)", code)
        for base, inner in re.findall(r"\buse ((?:crate|super|self)(?:::\w+)*)::\{([^}]*)\}", code):
            paths += [f"{base}::{item.strip().split('::')[0]}" for item in inner.split(",") if item.strip()]
        deps = set()
        for p in paths:
            target = resolve(p, module, mods)
            # A module's own file and those of its parents are where it lives, not imports.
            if target and target != module and not module.startswith(target + "::"):
                deps.add(target)
        out[module] = deps
    return out


def circles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components of more than one module."""
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def main() -> None:
    failed = False
    for root in sys.argv[1:]:
        mods = modules(root)
        graph = edges(mods)
        for component in circles(graph):
            failed = True
            print(f"{root}: a circle of imports: " + "; ".join(f"{m} → {', '.join(sorted(graph[m] & set(component)))}" for m in component))
        for file in mods.values():
            n = sum(1 for _ in open(file))
            if n > MAX_LINES:
                failed = True
                print(f"{file}: {n} lines (at most {MAX_LINES})")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
