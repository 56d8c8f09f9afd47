"""The package's shape: no import cycle, no private name imported across modules, small modules and functions.

Every import counts, function-level ones included (a cycle held apart by a
late import is still a cycle).  A module over `MAX_MODULE_LINES` lines or a
function over `MAX_FUNCTION_LINES` needs a reason written beside it: a
``# long: <why>`` comment at the top of the module, or on (or just above) the
function's ``def`` line.
"""

from __future__ import annotations

import ast
import os
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "nishita_jax"
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80
REASON = "# long:"


def _modules() -> dict[str, tuple[Path, bool]]:
    """Module name -> (file, is a package's __init__)."""
    out = {}
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        is_package = parts[-1] == "__init__"
        name = ".".join(parts[:-1] if is_package else parts)
        out[name] = (path, is_package)
    return out


MODULES = _modules()


def _imports(name: str) -> list[tuple[str, str, int]]:
    """(imported module, imported name or "", line) for every import of the package in module `name`."""
    path, is_package = MODULES[name]
    tree = ast.parse(path.read_text(), str(path))
    base = name if is_package else name.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, "", node.lineno) for a in node.names if a.name.split(".")[0] == "nishita_jax"]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = base.split(".")
                target = ".".join(parts[: len(parts) - node.level + 1] + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            if target.split(".")[0] == "nishita_jax":
                out += [(target, a.name, node.lineno) for a in node.names]
    return out


def _graph() -> dict[str, set[str]]:
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for m in MODULES:
        for target, name, _ in _imports(m):
            sub = f"{target}.{name}" if name else target
            # `from a import b`: the submodule a.b if there is one, else the module a
            dep = sub if sub in MODULES else target
            if dep in MODULES and dep != m:
                graph[m].add(dep)
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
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
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def test_the_module_walk_sees_the_package():
    assert {"nishita_jax", "nishita_jax.cli", "nishita_jax.pipeline", "nishita_jax.bench", "nishita_jax.examples"} <= set(MODULES)
    assert "nishita_jax.report" in _graph()["nishita_jax.cli"]


def test_no_import_cycle():
    assert _cycles(_graph()) == []


def test_a_cycle_is_found():
    """The checker itself: a late import that closes a loop is a cycle."""
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}
    assert _cycles(graph) == [["a", "b", "c"]]


def test_no_private_name_is_imported_across_modules():
    bad = []
    for m in MODULES:
        for target, name, line in _imports(m):
            private = name.startswith("_") and not name.startswith("__")
            if private and target != m:
                bad.append(f"{MODULES[m][0].relative_to(PACKAGE.parent)}:{line}: from {target} import {name}")
    assert bad == []


def _has_reason(lines: list[str], lineno: int) -> bool:
    """A reason comment on the def line (1-based `lineno`), the line above, or the signature's lines."""
    window = lines[max(0, lineno - 2): lineno + 3]
    return any(REASON in line for line in window)


def _size_problems(name: str) -> list[str]:
    path, _ = MODULES[name]
    text = path.read_text()
    lines = text.splitlines()
    out = []
    if len(lines) > MAX_MODULE_LINES and not any(REASON in line for line in lines[:30]):
        out.append(f"{name}: {len(lines)} lines (over {MAX_MODULE_LINES}, no '{REASON}' reason at the top)")
    for node in ast.walk(ast.parse(text)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            first = min([node.lineno] + [d.lineno for d in node.decorator_list])
            length = node.end_lineno - node.lineno + 1
            if length > MAX_FUNCTION_LINES and not _has_reason(lines, first) and not _has_reason(lines, node.lineno):
                out.append(f"{name}.{node.name}: {length} lines (over {MAX_FUNCTION_LINES}, no '{REASON}' reason on its def line)")
    return out


@pytest.mark.parametrize("name", sorted(MODULES))
def test_modules_and_functions_are_small(name):
    assert _size_problems(name) == []


def test_the_size_check_reads_reasons(tmp_path):
    body = "\n".join(f"    x{k} = {k}" for k in range(90))
    src = f"def long_one():  {REASON} a table of constants\n{body}\n\n\ndef plain():\n{body}\n"
    lines = src.splitlines()
    funcs = [n for n in ast.walk(ast.parse(src)) if isinstance(n, ast.FunctionDef)]
    assert [_has_reason(lines, f.lineno) for f in funcs] == [True, False]


def test_importing_the_package_leaves_jax_precision_alone():
    """Importing nishita_jax (and its command line) does not switch JAX to float64, nor back."""
    import subprocess
    import sys

    code = ("import jax; before = bool(jax.config.jax_enable_x64); import nishita_jax, nishita_jax.cli, nishita_jax.bench; "
            "print(before, bool(jax.config.jax_enable_x64))")
    for flag in ("0", "1"):
        env = {**os.environ, "JAX_ENABLE_X64": flag, "JAX_PLATFORMS": "cpu"}
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr[-2000:]
        assert proc.stdout.split() == [str(flag == "1")] * 2


def test_float64_is_asked_for_explicitly():
    """With x64 off: float32 by default, and float64 refused before any work, naming the switch."""
    import subprocess
    import sys

    code = ("import numpy as np, nishita_jax as nj\n"
            "from nishita_jax.examples import load_example\n"
            "scene = load_example('empty-room')\n"
            "p = nj.prepare(scene, width=1.0)\n"
            "print(p.arrays.direct_targets.dtype, p.operator.dtype)\n"
            "try:\n"
            "    nj.prepare(scene, dtype=np.float64)\n"
            "except nj.ArgumentError as exc:\n"
            "    print('refused:', exc)\n"
            "nj.enable_float64()\n"
            "p = nj.prepare(scene, width=1.0)\n"
            "print(p.arrays.direct_targets.dtype, p.operator.dtype)\n")
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    env.pop("JAX_ENABLE_X64", None)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.splitlines()
    assert lines[0] == "float32 float32"
    assert lines[1].startswith("refused: dtype=float64 needs JAX's float64: call nishita_jax.enable_float64()")
    assert lines[2] == "float64 float64"


def test_the_readme_layout_names_every_module():
    """The README's layout table matches the tree: each module (or package folder) is named in it."""
    text = (PACKAGE.parent / "README.md").read_text()
    layout = text[text.index("## Layout"):]
    layout = layout[: layout.index("\n## ")] if "\n## " in layout else layout
    named = set()
    for cell in (row.split("|")[1] for row in layout.splitlines() if row.startswith("| `")):
        named |= {name.strip("`") for name in cell.replace(",", " ").split() if name.startswith("`")}
    missing = []
    for path in sorted(PACKAGE.glob("*.py")):
        if path.name != "__init__.py" and path.name not in named:
            missing.append(path.name)
    for path in sorted(p for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").exists()):
        if f"{path.name}/" not in named:
            missing.append(f"{path.name}/")
    assert missing == []
    stale = [n for n in named if n.endswith(".py") and not (PACKAGE / n).exists() and not list(PACKAGE.glob(f"*/{n}"))]
    assert stale == []
