#!/usr/bin/env python
"""Write docs/architecture.md from the code: parts, modules, public signatures, the import graph.

  python scripts/gen_architecture.py            # rewrite docs/architecture.md
  python scripts/gen_architecture.py --check    # exit 1 if the committed file is not what the code gives

Read statically (``ast``): nothing is imported, so the page is the same on every machine, with or
without torch, a GPU or the simulator. tests/core/test_core_architecture_doc.py keeps the page current.
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("vla_lie_head", "libero_eval")
OUT = ROOT / "docs" / "architecture.md"
HEADER = """# Architecture (generated)

Generated from the code by `python scripts/gen_architecture.py`; do not edit by hand
(`tests/core/test_core_architecture_doc.py` fails when this page and the code disagree). The conventions the
parts share (twist order, action layout, gripper, units, seeds, file formats) are in `docs/conventions.md`.

A *part* is a subpackage (`vla_lie_head.heads`) or a top-level module (`vla_lie_head.policy`). Signatures are
as written in the source; each entry's text is the first line of its docstring.
"""


def module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def part_of(module: str) -> str:
    """``vla_lie_head.heads.score`` -> ``vla_lie_head.heads``; ``vla_lie_head.policy`` is a part of its own;
    the harness's top-level modules (``libero_eval.runner``, ...) are the part ``libero_eval``."""
    pieces = module.split(".")
    if len(pieces) < 2:
        return module
    if ROOT.joinpath(*pieces[:2]).is_dir():
        return ".".join(pieces[:2])
    return pieces[0] if pieces[0] == "libero_eval" else ".".join(pieces[:2])


def first_line(node: ast.AST) -> str:
    doc = ast.get_docstring(node) if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef,
                                                       ast.AsyncFunctionDef)) else None
    return " ".join(doc.strip().split("\n\n")[0].split()) if doc else ""


def signature(fn: ast.FunctionDef | ast.AsyncFunctionDef, drop_self: bool = False) -> str:
    args = fn.args
    if drop_self and args.args and args.args[0].arg in ("self", "cls"):
        args = ast.arguments(posonlyargs=args.posonlyargs, args=args.args[1:], vararg=args.vararg,
                             kwonlyargs=args.kwonlyargs, kw_defaults=args.kw_defaults, kwarg=args.kwarg,
                             defaults=args.defaults[-len(args.args[1:]):] if args.args[1:] and args.defaults else [])
    text = ast.unparse(args)
    ret = f" -> {ast.unparse(fn.returns)}" if fn.returns is not None else ""
    return f"({text}){ret}"


def _is_dataclass(cls: ast.ClassDef) -> bool:
    return any("dataclass" in ast.unparse(d) for d in cls.decorator_list)


def _default(value: ast.expr | None) -> str:
    """`` = 0.5`` for a literal default, `` = ...`` for a computed one (a factory), nothing without one."""
    if value is None:
        return ""
    simple = (ast.Constant, ast.Name, ast.Attribute, ast.UnaryOp, ast.Tuple)
    return f" = {ast.unparse(value)}" if isinstance(value, simple) and len(ast.unparse(value)) <= 40 else " = ..."


def describe_class(cls: ast.ClassDef) -> list[str]:
    bases = ", ".join(ast.unparse(b) for b in cls.bases)
    init = next((n for n in cls.body if isinstance(n, ast.FunctionDef) and n.name == "__init__"), None)
    sig = signature(init, drop_self=True) if init else ""
    lines = [f"* class `{cls.name}{'(' + bases + ')' if bases else ''}`{' `' + sig + '`' if sig else ''}"
             + (f": {first_line(cls)}" if first_line(cls) else "")]
    if _is_dataclass(cls):
        fields = [ast.unparse(n.target) + ": " + ast.unparse(n.annotation) + _default(n.value)
                  for n in cls.body if isinstance(n, ast.AnnAssign)]
        if fields:
            lines.append(f"  * fields: `{'`, `'.join(fields)}`")
    for n in cls.body:
        if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) and not n.name.startswith("_"):
            kind = "property " if any(ast.unparse(d) == "property" for d in n.decorator_list) else ""
            sig = "" if kind else signature(n, drop_self=True)
            lines.append(f"  * {kind}`{n.name}{sig}`" + (f": {first_line(n)}" if first_line(n) else ""))
    return lines


def describe_module(tree: ast.Module) -> list[str]:
    lines = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_"):
            lines.append(f"* `{node.name}{signature(node)}`" + (f": {first_line(node)}" if first_line(node) else ""))
        elif isinstance(node, ast.ClassDef) and not node.name.startswith("_"):
            lines += describe_class(node)
    return lines


def imports_of(module: str, tree: ast.Module, is_package: bool) -> set[str]:
    """Every project module that ``module`` imports, at the top or inside functions."""
    out = set()
    base = module.split(".") if is_package else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.split(".")[0] in PACKAGES}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = base[: len(base) - node.level + 1]
                target = ".".join(anchor + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] in PACKAGES:
                out.add(target)
    return out


def collect() -> dict[str, tuple[Path, ast.Module]]:
    mods = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            mods[module_name(path)] = (path, ast.parse(path.read_text(), str(path)))
    return mods


def import_graph(mods: dict[str, tuple[Path, ast.Module]], by_part: bool = True) -> dict[str, set[str]]:
    """Who imports whom (top-level and function-level imports), between parts or between modules."""
    graph: dict[str, set[str]] = defaultdict(set)
    for name, (path, tree) in mods.items():
        src = part_of(name) if by_part else name
        for target in imports_of(name, tree, path.name == "__init__.py"):
            while target not in mods and "." in target:
                target = target.rsplit(".", 1)[0]
            dst = part_of(target) if by_part else target
            if dst != src and not (not by_part and mods[target][0].name == "__init__.py"):
                graph[src].add(dst)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected parts (Tarjan), each sorted; parts that import each other, directly or not."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v: str) -> None:
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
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

    for v in sorted(set(graph) | {w for ws in graph.values() for w in ws}):
        if v not in index:
            visit(v)
    return sorted(out)


def render() -> str:
    mods = collect()
    graph = import_graph(mods)
    parts = sorted({part_of(m) for m in mods})
    lines = [HEADER, "## The parts and what each imports", "", "| part | imports (parts of this repository) |",
             "|---|---|"]
    for p in parts:
        lines.append(f"| `{p}` | {', '.join(f'`{d}`' for d in sorted(graph.get(p, ()))) or '-'} |")
    for label, found in (("parts", cycles(graph)), ("modules (package `__init__` re-exports aside)",
                                                    cycles(import_graph(mods, by_part=False)))):
        text = "; ".join(" <-> ".join(f"`{m}`" for m in c) for c in found) if found else "none"
        lines += ["", f"Import cycles between {label}, counting imports inside functions: {text}."]
    for p in parts:
        lines += ["", f"## `{p}`"]
        for name in sorted(m for m in mods if part_of(m) == p):
            path, tree = mods[name]
            entries = describe_module(tree)
            doc = first_line(tree)
            if not entries and not doc:
                continue
            rel = path.relative_to(ROOT).as_posix()
            lines += ["", f"### `{rel}`" + (f": {doc}" if doc else "")]
            if entries:
                lines += [""] + entries
    return "\n".join(lines).rstrip() + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--check", action="store_true", help="compare with the committed page instead of writing it")
    a = p.parse_args(argv)
    text = render()
    if a.check:
        current = OUT.read_text() if OUT.is_file() else ""
        if current != text:
            print(f"{OUT} is out of date: run python scripts/gen_architecture.py", file=sys.stderr)
            return 1
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT} ({len(text.splitlines())} lines)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
