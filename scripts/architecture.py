"""The import graph of ``src/oreos``, checked against the stage order, and drawn.

    python scripts/architecture.py                      # check: exit 1 on a circle or an upward import
    python scripts/architecture.py --draw docs/img/architecture.png

Every import counts, also those inside functions and under ``TYPE_CHECKING``: a lazy import that
goes upward is still an upward import. The stage order is :data:`oreos.STAGES` (written there only).
The root package ``oreos`` (``__version__``, the lazy public API) may be imported by any stage, and
its own lazy imports are the public façade, so they are not edges.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
TOP_LEVEL_FILES = {"__init__.py", "errors.py", "geometry.py", "log.py"}


@dataclass(frozen=True)
class Edge:
    """``importer`` imports ``imported`` (module names), at ``line`` of the importer's file."""

    importer: str
    imported: str
    line: int


def module_sources(src: Path = SRC, package: str = "oreos") -> dict[str, str]:
    """Every module of ``package`` under ``src``: dotted name -> source text."""
    out: dict[str, str] = {}
    base = src / package
    for path in sorted(base.rglob("*.py")):
        rel = path.relative_to(src).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path.read_text(encoding="utf-8")
    return out


def _is_package(name: str, modules: Mapping[str, str], packages: set[str]) -> bool:
    return name in packages


def imports_of(sources: Mapping[str, str], packages: Iterable[str] = (), root: str = "oreos") -> list[Edge]:
    """The edges of every import of ``root``'s modules in ``sources`` (name -> text).

    ``from a.b import c`` is an edge to ``a.b.c`` when that is a module, else to ``a.b``. Relative
    imports are resolved (``packages`` names the modules that are packages, for their level)."""
    pkgs = set(packages)
    edges: list[Edge] = []
    for name, text in sources.items():
        tree = ast.parse(text)
        here = name.split(".") if name in pkgs else name.split(".")[:-1]
        for node in ast.walk(tree):
            targets: list[tuple[str, int]] = []
            if isinstance(node, ast.Import):
                targets = [(a.name, node.lineno) for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                mod = node.module or ""
                if node.level:
                    base = here[: len(here) - (node.level - 1)] if node.level > 1 else here
                    mod = ".".join([*base, mod] if mod else base)
                for a in node.names:
                    sub = f"{mod}.{a.name}"
                    targets.append((sub if sub in sources else mod, node.lineno))
            for target, line in targets:
                if target == root or target.startswith(root + "."):
                    if name == root:
                        continue  # the root's lazy public API is a façade, not an edge
                    edges.append(Edge(name, target, line))
    return edges


def stage_of(module: str, stages: Sequence[Sequence[str]], root: str = "oreos") -> int | None:
    """Index of ``module``'s stage in ``stages`` (None: the root package itself, or not in any stage)."""
    parts = module.split(".")
    if len(parts) < 2:
        return None
    for i, stage in enumerate(stages):
        if parts[1] in stage:
            return i
    return None


def upward_imports(edges: Iterable[Edge], stages: Sequence[Sequence[str]]) -> list[Edge]:
    """The edges from a stage to a later one."""
    bad = []
    for e in edges:
        a, b = stage_of(e.importer, stages), stage_of(e.imported, stages)
        if a is not None and b is not None and b > a:
            bad.append(e)
    return bad


def circles(edges: Iterable[Edge]) -> list[list[str]]:
    """Groups of modules that import each other, directly or round a loop (Tarjan's SCCs of size > 1,
    and modules that import themselves)."""
    graph: dict[str, set[str]] = {}
    for e in edges:
        graph.setdefault(e.importer, set()).add(e.imported)
        graph.setdefault(e.imported, set())
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1 or v in graph[v]:
                found.append(sorted(group))

    sys.setrecursionlimit(max(10_000, sys.getrecursionlimit()))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def unstaged(sources: Mapping[str, str], stages: Sequence[Sequence[str]]) -> list[str]:
    """Modules below the root whose first part is in no stage."""
    return sorted({m.split(".")[1] for m in sources if "." in m and stage_of(m, stages) is None})


def stage_graph(edges: Iterable[Edge], stages: Sequence[Sequence[str]]) -> dict[tuple[str, str], int]:
    """Imports between packages (first parts), counted: (importer, imported) -> number of edges."""
    out: dict[tuple[str, str], int] = {}
    for e in edges:
        a, b = e.importer.split(".")[1], e.imported.split(".")[1] if "." in e.imported else "oreos"
        if a != b and b != "oreos":
            out[(a, b)] = out.get((a, b), 0) + 1
    return out


def draw(edges: Sequence[Edge], stages: Sequence[Sequence[str]], path: Path) -> None:
    """The import matrix of the packages in stage order: row = importing package, column = imported one,
    the number = how many import statements. Every number lies below the diagonal: imports go down only."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names = [pkg for stage in stages for pkg in stage]
    at = {n: i for i, n in enumerate(names)}
    counts = np.zeros((len(names), len(names)), int)
    for (a, b), n in stage_graph(edges, stages).items():
        if a in at and b in at:
            counts[at[a], at[b]] = n
    fig, ax = plt.subplots(figsize=(8.2, 7.4))
    shown = np.where(counts > 0, np.log1p(counts), np.nan)
    ax.imshow(shown, cmap="Blues", vmin=0, vmax=np.log1p(counts.max()) * 1.15)
    for i in range(len(names)):
        for j in range(len(names)):
            if counts[i, j]:
                ax.text(j, i, str(counts[i, j]), ha="center", va="center", fontsize=7,
                        color="white" if counts[i, j] > 30 else "#123")
    bounds = np.cumsum([len(s) for s in stages])[:-1] - 0.5
    for b in bounds:
        ax.axhline(b, color="#ccc", lw=0.5)
        ax.axvline(b, color="#ccc", lw=0.5)
    ax.plot([-0.5, len(names) - 0.5], [-0.5, len(names) - 0.5], color="#c44", lw=0.8)
    ax.set_xticks(range(len(names)), names, rotation=60, ha="right", family="monospace", fontsize=8)
    ax.set_yticks(range(len(names)), names, family="monospace", fontsize=8)
    ax.set_xlabel("imported package (stage order, lowest first)")
    ax.set_ylabel("importing package")
    ax.set_title("Imports between packages of src/oreos: all below the diagonal (downward only)", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--draw", type=Path, help="write the stage diagram to this PNG")
    args = parser.parse_args(argv)
    from oreos import STAGES

    sources = module_sources()
    packages = {p.parent.relative_to(SRC).as_posix().replace("/", ".") for p in (SRC / "oreos").rglob("__init__.py")}
    edges = imports_of(sources, packages)
    problems = [f"upward: {e.importer} (line {e.line}) imports {e.imported}" for e in upward_imports(edges, STAGES)]
    problems += [f"circle: {' <-> '.join(c)}" for c in circles(edges)]
    problems += [f"not in oreos.STAGES: {p}" for p in unstaged(sources, STAGES)]
    for p in problems:
        print(p)
    if args.draw:
        draw(edges, STAGES, args.draw)
        print(f"wrote {args.draw}")
    print(f"{len(sources)} modules, {len(edges)} imports, {len(problems)} problems")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
