"""The package's shape, checked: the layer graph of docs/architecture.md exactly, one-way
imports, no circles, small modules, no howitzer names outside ``models/`` (a second model
must need no change elsewhere), estimators that import no layer but params and no JAX, and
every package folder listed in pyproject.toml.

``LAYERS`` places every module in a layer, in a topological order (a module may import only
from its own layer or from layers below it); ``EDGES`` is the graph itself: which layer imports
which, exactly as docs/architecture.md draws it. Lazy (function-level) imports count too.
"""

from __future__ import annotations

import ast
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "jaxvib"
MAX_LINES = 400

# (layer, module prefixes), top to bottom
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("cli", ("jaxvib.cli", "jaxvib.__main__")),
    ("report", ("jaxvib.report",)),
    ("analysis", ("jaxvib.analysis",)),
    ("estimators", ("jaxvib.estimators",)),
    ("driver", ("jaxvib.driver",)),
    ("study", ("jaxvib.study",)),
    ("sampling", ("jaxvib.sampling",)),
    ("evaluate", ("jaxvib.evaluate",)),
    ("store", ("jaxvib.store",)),
    ("mlrf", ("jaxvib.core.selection", "jaxvib.core.mlrf")),
    ("modal", ("jaxvib.core.modal", "jaxvib.core.spectral")),
    ("assemble", ("jaxvib.core.assemble", "jaxvib.core")),
    ("models", ("jaxvib.models",)),
    ("params", ("jaxvib.params", "jaxvib._version", "jaxvib.jaxsetup", "jaxvib.compile_cache",
                "jaxvib.status")),
)


# layer -> the layers it imports (docs/architecture.md draws this graph; a change to the code's
# graph must change both)
EDGES: dict[str, tuple[str, ...]] = {
    "cli": ("report", "analysis", "estimators", "driver", "study", "evaluate", "store", "mlrf",
            "models", "params"),
    "report": ("analysis", "estimators", "study", "store", "mlrf", "models", "params"),
    "analysis": ("estimators", "study", "sampling", "evaluate", "store", "mlrf", "modal",
                 "assemble", "models", "params"),
    "estimators": ("params",),
    "driver": ("study", "evaluate", "store", "params"),
    "study": ("sampling", "mlrf", "models", "params"),
    "sampling": (),
    "evaluate": ("mlrf", "modal", "assemble", "models", "params"),
    "store": ("params",),
    "mlrf": ("modal", "models"),
    "modal": ("assemble", "models", "params"),
    "assemble": ("models",),
    "models": ("params",),
    "params": (),
}  # fmt: skip


def _modules() -> dict[str, Path]:
    found = {}
    for path in sorted(SRC.rglob("*.py")):
        parts = ("jaxvib", *path.relative_to(SRC).with_suffix("").parts)
        name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
        found[name] = path
    return found


MODULES = _modules()


def _layer(module: str) -> int | None:
    """The layer of the longest prefix that names ``module`` or a package above it."""
    best, length = None, -1
    for rank, (_, prefixes) in enumerate(LAYERS):
        for prefix in prefixes:
            if (module == prefix or module.startswith(prefix + ".")) and len(prefix) > length:
                best, length = rank, len(prefix)
    return best


def _imports(module: str, path: Path) -> set[str]:
    """jaxvib modules imported anywhere in ``path`` (TYPE_CHECKING blocks excluded)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skip: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.dump(node.test):
            skip.update(id(n) for n in ast.walk(node))
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    out: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in skip:
            continue
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names if a.name.startswith("jaxvib"))
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parts = parts[: len(parts) - (node.level - 1)]
                base = ".".join([*parts, base] if base else parts)
            if not base.startswith("jaxvib"):
                continue
            for alias in node.names:  # `from jaxvib import store` imports jaxvib.store
                sub = f"{base}.{alias.name}"
                out.add(sub if sub in MODULES else base)
    out.discard(module)
    return out


GRAPH = {m: _imports(m, p) for m, p in MODULES.items()}


def test_every_module_has_a_layer():
    unplaced = [m for m in MODULES if m != "jaxvib" and _layer(m) is None]
    assert not unplaced, f"modules outside the layering (place them in LAYERS): {unplaced}"


def test_imports_point_down():
    bad = []
    for module, deps in GRAPH.items():
        if module == "jaxvib":  # the public API re-exports from every layer
            continue
        mine = _layer(module)
        for dep in deps:
            theirs = _layer(dep)
            if dep == "jaxvib" or theirs is None or mine is None or theirs < mine:
                bad.append(
                    f"{module} ({LAYERS[mine][0] if mine is not None else '?'}) "
                    f"imports {dep} ({LAYERS[theirs][0] if theirs is not None else '?'})"
                )
    assert not bad, "imports against the one-way flow:\n" + "\n".join(sorted(bad))


def test_the_layer_graph_is_the_documented_one():
    names = [name for name, _ in LAYERS]
    found: dict[str, set[str]] = {name: set() for name in names}
    for module, deps in GRAPH.items():
        mine = _layer(module)
        for dep in deps:
            theirs = _layer(dep)
            if module != "jaxvib" and dep != "jaxvib" and None not in (mine, theirs):
                if mine != theirs:
                    found[names[mine]].add(names[theirs])
    expected = {name: set(EDGES[name]) for name in names}
    diff = {
        name: {"new": sorted(found[name] - expected[name]),
               "gone": sorted(expected[name] - found[name])}
        for name in names if found[name] != expected[name]
    }  # fmt: skip
    assert not diff, f"the layer graph changed (update EDGES and docs/architecture.md): {diff}"
    doc = (SRC.parents[1] / "docs" / "architecture.md").read_text(encoding="utf-8")
    drawn = set(re.findall(r"^\s*(\w+) --> (\w+)\s*$", doc, re.M))
    assert drawn == {(a, b) for a, deps in EDGES.items() for b in deps}, "the drawing differs"


def test_no_import_circles():
    state: dict[str, int] = {}
    cycles = []

    def visit(node: str, stack: list[str]) -> None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(GRAPH.get(node, ())):
            if dep == "jaxvib":
                continue
            if state.get(dep) == 1:
                cycles.append(stack[stack.index(dep) :] + [dep])
            elif dep not in state:
                visit(dep, stack)
        stack.pop()
        state[node] = 2

    for module in sorted(GRAPH):
        if module != "jaxvib" and module not in state:
            visit(module, [])
    assert not cycles, "import circles: " + "; ".join(" -> ".join(c) for c in cycles)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_module_is_small(module):
    lines = MODULES[module].read_text(encoding="utf-8").count("\n")
    assert lines <= MAX_LINES, f"{MODULES[module]} has {lines} lines (> {MAX_LINES})"


def _model_names() -> set[str]:
    """Identifiers that belong to the howitzer: its parameters, bodies, DOFs, groups, presets."""
    from jaxvib.models import MODELS

    names = set()
    for model in MODELS.values():
        if model.name == "howitzer":
            names |= set(model.reference_parameters().names)
            names |= set(model.bodies) | set(model.dof_names) | set(model.groups)
            names |= set(model.presets) | set(model.inputs) | {model.name}
    return {n for n in names if len(n) > 1}


def _string_constants(path: Path) -> set[str]:
    """String literals of a module's code, without docstrings."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    docstrings = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Module | ast.ClassDef | ast.FunctionDef | ast.AsyncFunctionDef):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                docstrings.add(id(body[0].value))
    found = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            if id(node) not in docstrings:
                found.add(node.value)
    return found


def test_no_howitzer_names_outside_models():
    names = _model_names()
    bad = {}
    for module, path in MODULES.items():
        if module.startswith("jaxvib.models"):
            continue
        words = set()
        for text in _string_constants(path):  # "share:ph_Tg>=0.3" holds ph_Tg
            words.update(re.findall(r"[A-Za-z_][A-Za-z0-9_]*", text))
        hits = sorted(names & words)
        if hits:
            bad[module] = hits
    assert not bad, f"howitzer names in model-agnostic code (move them into models/): {bad}"


def test_estimators_import_no_jaxvib_layer_but_params():
    """The estimators are functions of arrays: no model, study, evaluator or sampler."""
    rank = next(i for i, (name, _) in enumerate(LAYERS) if name == "estimators")
    bad = {
        module: sorted(d for d in deps if _layer(d) not in (rank, len(LAYERS) - 1))
        for module, deps in GRAPH.items()
        if _layer(module) == rank
    }
    assert not {m: d for m, d in bad.items() if d}, bad


def test_estimators_load_without_jax():
    """Every estimator module imports in a fresh interpreter without loading JAX."""
    names = sorted(m for m in MODULES if m.startswith("jaxvib.estimators"))
    code = (
        "import importlib, sys\n"
        f"for name in {names!r}:\n"
        "    importlib.import_module(name)\n"
        "print(sorted(m for m in sys.modules if m == 'jax' or m.startswith('jax.')))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True,
        env={**os.environ, "PYTHONPATH": str(SRC.parent)},
    )  # fmt: skip
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_every_package_ships():
    """pyproject.toml lists the packages by name: a new folder of modules must be among them."""
    project = tomllib.loads((SRC.parents[1] / "pyproject.toml").read_text(encoding="utf-8"))
    listed = set(project["tool"]["setuptools"]["packages"])
    found = {m for m, p in MODULES.items() if p.name == "__init__.py"}
    assert found <= listed, f"packages missing from pyproject.toml: {sorted(found - listed)}"


MAX_BODY_LINES = 60  # a function body (signature and docstring left out) read at once


def _long_bodies(path: Path) -> list[str]:
    """The functions of ``path`` whose body exceeds MAX_BODY_LINES, nested ones counted in
    the body that holds them, unless the docstring argues it ("Long because ...")."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        if not isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            continue
        doc = ast.get_docstring(node)
        body = node.body[1:] if doc is not None else node.body
        if not body or (doc is not None and "Long because" in doc):
            continue
        lines = body[-1].end_lineno - body[0].lineno + 1
        if lines > MAX_BODY_LINES:
            found.append(f"{path.relative_to(SRC)}:{node.lineno} {node.name} ({lines} lines)")
    return found


def test_function_bodies_are_short():
    """Issue 31: a function is read at once; a longer one says why in its docstring."""
    long = [entry for path in sorted(SRC.rglob("*.py")) for entry in _long_bodies(path)]
    assert long == [], "bodies over 60 lines without a 'Long because' reason: " + "; ".join(long)


def test_families_are_packages():
    """Issue 31: three or more modules of one folder sharing a name prefix (``family_x.py``)
    are a package that was not made."""
    families = {}
    for path in SRC.rglob("*.py"):
        if "_" in path.stem.strip("_"):
            prefix = path.stem.split("_")[0]
            families.setdefault((path.parent.relative_to(SRC), prefix), []).append(path.stem)
    crowded = {f"{folder}/{prefix}_*": sorted(m) for (folder, prefix), m in families.items()
               if len(m) >= 3}  # fmt: skip
    assert crowded == {}, f"make these packages: {crowded}"
