"""Code metrics of the package (issue 12): the import graph between packages, its cycles, the share
of imports inside functions, files over 400 lines and functions over 60 lines.

Static (``ast``, nothing is imported). A "package" is a sub-package of ``valvetrain_twin``
(cam, dynamics, ...) or a top-level module (``demo``, ``config``, ...). Every import statement
counts, wherever it sits (module top, function body, ``if``/``try`` blocks); relative imports are
resolved against the file's place. Module-level cycles (inside a package, e.g. cam/event <->
cam/table) are listed beside the package-level ones.

Run: .venv/bin/python benchmarks/code_metrics.py [--root valvetrain_twin] [--json] [--long-file 400]
     [--long-function 60]
"""

from __future__ import annotations

import argparse
import ast
import json
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "valvetrain_twin"


def module_name(path: Path, root: Path) -> str:
    rel = path.relative_to(root.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def package_of(mod: str, top: str) -> str:
    """``valvetrain_twin.cam.event`` -> ``cam``; ``valvetrain_twin.demo`` -> ``demo``; the root -> top."""
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else top


def _resolve(base: str, name: str | None, modules: set[str]) -> str | None:
    """The longest existing module prefix of ``base.name``."""
    full = f"{base}.{name}" if name else base
    parts = full.split(".")
    while parts:
        cand = ".".join(parts)
        if cand in modules:
            return cand
        parts.pop()
    return None


def scan_imports(path: Path, root: Path, modules: set[str]):
    """Yield (target module, line, inside_function) for each in-package import of ``path``;
    also returns the counts of all import statements (any target) at top / inside functions."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    me = module_name(path, root)
    pkg = me if path.name == "__init__.py" else me.rpartition(".")[0]
    top = root.name
    found = []
    counts = {"top": 0, "function": 0}

    def visit(node, in_func):
        for child in ast.iter_child_nodes(node):
            f = in_func or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda))
            if isinstance(child, (ast.Import, ast.ImportFrom)):
                counts["function" if in_func else "top"] += 1
                targets = []
                if isinstance(child, ast.Import):
                    targets = [a.name for a in child.names if a.name.split(".")[0] == top]
                    targets = [_resolve(t, None, modules) for t in targets]
                elif child.level == 0:
                    if (child.module or "").split(".")[0] == top:
                        base = child.module
                        targets = [_resolve(base, a.name, modules) for a in child.names]
                else:
                    base_parts = pkg.split(".")
                    base_parts = base_parts[: len(base_parts) - (child.level - 1)]
                    base = ".".join(base_parts + ([child.module] if child.module else []))
                    targets = [_resolve(base, a.name, modules) for a in child.names]
                for t in targets:
                    if t is not None and t != me:
                        found.append((t, child.lineno, in_func))
            visit(child, f)

    visit(tree, False)
    return found, counts


def long_functions(path: Path, limit: int):
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            if n > limit:
                out.append((node.name, node.lineno, n))
    return out


def _cycles(graph: dict[str, set[str]]):
    """Strongly connected components with more than one node (Tarjan, iterative enough for here)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def strong(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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
                out.append(sorted(comp))

    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))
    for v in sorted(graph):
        if v not in index:
            strong(v)
    return sorted(out)


def measure(root: Path = ROOT, long_file: int = 400, long_function: int = 60) -> dict:
    files = sorted(p for p in root.rglob("*.py") if "__pycache__" not in p.parts)
    modules = {module_name(p, root) for p in files}
    top = root.name
    pkg_edges: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    mod_graph: dict[str, set[str]] = defaultdict(set)
    edge_where: dict[tuple[str, str], list[str]] = defaultdict(list)
    n_top = n_func = n_internal_top = n_internal_func = 0
    big_files, big_funcs = [], []
    for p in files:
        me = module_name(p, root)
        found, counts = scan_imports(p, root, modules)
        n_top += counts["top"]
        n_func += counts["function"]
        for t, line, in_func in found:
            if in_func:
                n_internal_func += 1
            else:
                n_internal_top += 1
            mod_graph[me].add(t)
            a, b = package_of(me, top), package_of(t, top)
            if a != b and t != top:
                pkg_edges[a][b] += 1
                edge_where[(a, b)].append(f"{p.relative_to(root.parent)}:{line}")
        lines = len(p.read_text(encoding="utf-8").splitlines())
        if lines > long_file:
            big_files.append((str(p.relative_to(root.parent)), lines))
        for name, line, n in long_functions(p, long_function):
            big_funcs.append((f"{p.relative_to(root.parent)}:{line}", name, n))
    pkg_graph = {a: set(bs) for a, bs in pkg_edges.items()}
    total = n_top + n_func
    return {
        "files": len(files),
        "package_imports": {a: dict(sorted(bs.items())) for a, bs in sorted(pkg_edges.items())},
        "package_cycles": _cycles(pkg_graph),
        "module_cycles": _cycles({k: set(v) for k, v in mod_graph.items()}),
        "edge_sites": {f"{a} -> {b}": v for (a, b), v in sorted(edge_where.items())},
        "imports_total": total,
        "imports_in_functions": n_func,
        "imports_in_functions_share": round(n_func / total, 3) if total else 0.0,
        "package_imports_in_functions": n_internal_func,
        "package_imports_total": n_internal_top + n_internal_func,
        "files_over_limit": sorted(big_files, key=lambda x: -x[1]),
        "functions_over_limit": sorted(big_funcs, key=lambda x: -x[2]),
        "limits": {"file_lines": long_file, "function_lines": long_function},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=ROOT)
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    ap.add_argument("--long-file", type=int, default=400)
    ap.add_argument("--long-function", type=int, default=60)
    ap.add_argument("--sites", action="store_true", help="list file:line of each cross-package import")
    args = ap.parse_args(argv)
    m = measure(args.root.resolve(), args.long_file, args.long_function)
    if args.json:
        print(json.dumps(m, indent=1))
        return 0
    print(f"files: {m['files']}")
    print("package import graph (importer -> imported: number of names imported, wherever the import sits):")
    for a, bs in m["package_imports"].items():
        print(f"  {a:14s} -> " + ", ".join(f"{b} {n}" for b, n in bs.items()))
    print(f"package cycles: {m['package_cycles'] or 'none'}")
    print(f"module cycles: {m['module_cycles'] or 'none'}")
    print(f"import statements: {m['imports_total']}, inside functions: {m['imports_in_functions']} "
          f"({100 * m['imports_in_functions_share']:.1f} %)")
    print(f"in-package imports (per imported name): {m['package_imports_total']}, inside functions: "
          f"{m['package_imports_in_functions']}")
    print(f"files over {m['limits']['file_lines']} lines: {len(m['files_over_limit'])}")
    for f, n in m["files_over_limit"]:
        print(f"  {n:5d} {f}")
    print(f"functions over {m['limits']['function_lines']} lines: {len(m['functions_over_limit'])}")
    for where, name, n in m["functions_over_limit"]:
        print(f"  {n:5d} {name} ({where})")
    if args.sites:
        print("cross-package import sites:")
        for edge, sites in m["edge_sites"].items():
            print(f"  {edge}: {', '.join(sites)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
