#!/usr/bin/env python3
"""Finds module cycles inside each crate of the workspace; exit status 1 if there is one.

Every source file is a module (`src/a/mod.rs` and `src/a.rs` are `a`, `src/a/b.rs` is `a::b`,
`lib.rs`/`main.rs` the crate root). Module M uses N when M's file names `crate::N…`,
`super::…` or `self::…` resolving into N, or `C::…` for a child C of M outside a `pub use` (a
re-export is not a use). Naming an item the root re-exports from `m` is a use of `m`. Comments and unit tests are ignored.
"""
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
PATH = r"[A-Za-z_][A-Za-z_0-9]*(?:::[A-Za-z_][A-Za-z_0-9]*)*"


def crates():
    for toml in sorted(ROOT.glob("**/Cargo.toml")):
        if {"target", ".deps"} & set(toml.parts):
            continue
        src = toml.parent / "src"
        if src.is_dir():
            yield toml.parent.relative_to(ROOT), src


def module_of(src, f):
    parts = list(f.relative_to(src).with_suffix("").parts)
    if parts[-1] in ("mod", "lib", "main"):
        parts.pop()
    return tuple(parts)


def paths(text, prefix):
    """Paths after `prefix::`, expanding one level of `{a, b::c}` groups."""
    out = []
    for m in re.finditer(r"\b" + prefix + r"::(\{[^}]*\}|" + PATH + ")", text):
        g = m.group(1)
        if g.startswith("{"):
            out += [p.strip() for p in g[1:-1].split(",") if p.strip()]
        else:
            out.append(g)
    return [p.split("::") for p in out]


def resolve(base, parts, modules, reexports):
    """The deepest module named by `base` + `parts`, following root re-exports."""
    best = tuple(base)
    cur = tuple(base)
    for p in parts:
        cur = cur + (p,)
        if cur in modules:
            best = cur
        else:
            if best == () and p in reexports:
                return reexports[p]
            break
    return best


def cycles(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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

    sys.setrecursionlimit(10000)
    for v in list(graph):
        if v not in index:
            visit(v)
    return out


def name(m):
    return "::".join(m) or "crate"


def main():
    bad = False
    for crate, src in crates():
        # Unit tests (`#[cfg(test)] mod tests`, at the end of a file) may use anything.
        files = {
            module_of(src, f): re.sub(r"//[^\n]*", "", f.read_text().split("#[cfg(test)]")[0])
            for f in sorted(src.rglob("*.rs"))
        }
        modules = set(files)
        reexports = {}
        for m in re.finditer(r"pub use (?:self::)?([a-z_0-9]+)::(\{[^}]*\}|\w+)", files.get((), "")):
            if (m.group(1),) in modules:
                for item in re.findall(r"\w+", m.group(2)):
                    reexports[item] = (m.group(1),)
        graph = {m: set() for m in modules}
        for m, text in files.items():
            targets = [resolve((), p, modules, reexports) for p in paths(text, "crate")]
            if m:
                targets += [resolve(m[:-1], p, modules, reexports) for p in paths(text, "super")]
            targets += [resolve(m, p, modules, reexports) for p in paths(text, "self")]
            # Re-exports (`pub use child::Item;`) only name a child's items for users outside.
            calls = re.sub(r"pub use [^;]*;", "", text)
            for child in (c for c in modules if len(c) == len(m) + 1 and c[:-1] == m):
                if re.search(r"(?<![:\w])" + child[-1] + r"::", calls):
                    targets.append(child)
            graph[m] |= {t for t in targets if t != m}
        found = cycles(graph)
        edges = sum(len(v) for v in graph.values())
        print(f"{crate}: {len(modules)} modules, {edges} uses, "
              + ("no cycles" if not found else "CYCLES: " + "; ".join(" ↔ ".join(map(name, c)) for c in found)))
        bad |= bool(found)
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
