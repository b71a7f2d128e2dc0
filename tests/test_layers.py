"""The package's layers: every import points down (or sideways inside a package), never up.

``LAYERS`` is the order, lowest first. A module of ``python/bevloc`` may import its own package
and packages of a lower rank only; this holds for every ``import``/``from`` statement, those inside
functions and ``if TYPE_CHECKING:`` blocks included (a function-level import is still a
dependency: it only hides it from the import-time order). The root ``bevloc/__init__.py`` is the
public API and may import anything; no module inside may import the root.

The checks read the source with ``ast``, so they follow whatever modules exist; a new package
must be given a rank here. Each package is also imported in a fresh interpreter, which proves it
loads on its own, without a lazy ``__getattr__`` to break an import cycle.
"""

from __future__ import annotations

import ast
import importlib.util
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1] / "python" / "bevloc"

#: rank -> packages (a package is a subfolder or a top-level module of bevloc)
LAYERS: list[tuple[str, ...]] = [
    ("errors", "types", "_atomic", "_paths", "_progress", "_core", "config", "trajectory"),
    ("io",),
    ("maps",),
    ("geometry", "grid", "lift", "vo"),
    ("models", "losses", "mining"),
    ("backends",),
    ("matching",),
    ("reference",),  # the classical mode in plain numpy/OpenCV: ClassicalConfig's settings, no kernel
    ("fusion",),
    ("localize",),
    ("data", "synth"),
    ("train",),
    ("eval",),
    ("viewer", "demo", "demo_scene"),
    ("cli", "__main__"),
]
RANK = {pkg: rank for rank, pkgs in enumerate(LAYERS) for pkg in pkgs}


@dataclass(frozen=True)
class Edge:
    source: Path  #: the importing file
    line: int
    package: str  #: the importing module's package
    target: str  #: the imported module, dotted (``bevloc.x.y``), or ``bevloc`` for the root


def _module_name(path: Path) -> tuple[list[str], bool]:
    """(dotted parts of the module, whether it is a package ``__init__``)."""
    parts = ["bevloc", *path.relative_to(ROOT).with_suffix("").parts]
    if parts[-1] == "__init__":
        return parts[:-1], True
    return parts, False


def _is_module(dotted: str) -> bool:
    p = ROOT.joinpath(*dotted.split(".")[1:])
    return p.is_dir() or p.with_suffix(".py").is_file() or p.with_suffix(".pyi").is_file()


def _targets(node: ast.Import | ast.ImportFrom, parts: list[str], is_pkg: bool) -> list[str]:
    """The bevloc modules an import statement loads (absolute, dotted)."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names if a.name.split(".")[0] == "bevloc"]
    if node.level:
        base = parts if is_pkg else parts[:-1]
        base = base[: len(base) - (node.level - 1)]
        module = ".".join(base + ([node.module] if node.module else []))
    else:
        module = node.module or ""
    if module.split(".")[0] != "bevloc":
        return []
    # ``from pkg import name``: name is a submodule when one exists, else an attribute of pkg
    subs = [f"{module}.{a.name}" for a in node.names if _is_module(f"{module}.{a.name}")]
    return subs + ([module] if len(subs) < len(node.names) else [])


def _package(dotted: str) -> str:
    return dotted.split(".")[1] if "." in dotted else "bevloc"


def _modules() -> list[Path]:
    return sorted(p for p in ROOT.rglob("*.py") if "__pycache__" not in p.parts)


def _edges() -> list[Edge]:
    edges = []
    for path in _modules():
        parts, is_pkg = _module_name(path)
        if parts == ["bevloc"]:
            continue  # the root is the public API: exempt
        pkg = parts[1]
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            if isinstance(node, (ast.Import, ast.ImportFrom)):
                edges.extend(Edge(path, node.lineno, pkg, t) for t in _targets(node, parts, is_pkg))
    return edges


def _where(e: Edge) -> str:
    return f"{e.source.relative_to(ROOT.parents[1])}:{e.line}"


def test_every_package_has_a_rank():
    packages = {_module_name(p)[0][1] for p in _modules() if _module_name(p)[0] != ["bevloc"]}
    assert packages - set(RANK) == set(), "give these packages a rank in LAYERS"


def test_imports_point_down():
    bad = []
    for e in _edges():
        target = _package(e.target)
        if target == e.package:
            continue
        if target == "bevloc":
            bad.append(f"{_where(e)}: {e.package} imports the root package bevloc (the public API)")
        elif RANK.get(target, -1) > RANK.get(e.package, len(LAYERS)):
            bad.append(f"{_where(e)}: {e.package} (rank {RANK[e.package]}) imports {e.target} (rank {RANK[target]})")
    assert not bad, "imports that point up the layers:\n" + "\n".join(bad)


def test_the_package_graph_has_no_cycle():
    graph: dict[str, set[str]] = {}
    for e in _edges():
        t = _package(e.target)
        if t != e.package:
            graph.setdefault(e.package, set()).add(t)
    state: dict[str, int] = {}  # 1: on the stack, 2: done
    stack: list[str] = []

    def visit(n: str) -> list[str] | None:
        state[n] = 1
        stack.append(n)
        for m in sorted(graph.get(n, ())):
            if state.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in state and (cycle := visit(m)):
                return cycle
        stack.pop()
        state[n] = 2
        return None

    for n in sorted(graph):
        if n not in state:
            cycle = visit(n)
            assert cycle is None, "package import cycle: " + " -> ".join(cycle)


def test_no_lazy_module_getattr():
    """No package serves names through a module-level ``__getattr__``; the root's (the public
    API's, documented in its docstring) is the one exception."""
    lazy = [str(p.relative_to(ROOT.parents[1])) for p in _modules() if p != ROOT / "__init__.py"
            and any(isinstance(n, ast.FunctionDef) and n.name == "__getattr__" for n in ast.parse(p.read_text()).body)]
    assert not lazy, f"lazy module __getattr__ in {lazy}"


def test_the_rule_catches_an_upward_import():
    """The parser sees a function-level relative import and resolves it to its package."""
    tree = ast.parse("def f():\n    from ..eval.metrics import nees\n    from . import outputs\n")
    fn = tree.body[0]
    assert isinstance(fn, ast.FunctionDef)
    parts = ["bevloc", "localize", "run"]
    got = [t for node in fn.body if isinstance(node, ast.ImportFrom) for t in _targets(node, parts, False)]
    assert got == ["bevloc.eval.metrics", "bevloc.localize.outputs"]
    assert RANK[_package(got[0])] > RANK["localize"]


def _subpackages() -> list[str]:
    return sorted({"bevloc." + p.relative_to(ROOT).parts[0].removesuffix(".py")
                   for p in _modules() if p.relative_to(ROOT).parts[0] not in ("__init__.py", "__main__.py")})


def _import_alone(name: str) -> tuple[str, int, str]:
    code = f"import importlib; importlib.import_module({name!r})"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    return name, r.returncode, r.stderr[-2000:]


def test_each_package_imports_in_a_fresh_interpreter():
    """Without torch (the base install), the packages that need it (train, data, ...) may fail on
    exactly that; everything else must load."""
    torch_missing = importlib.util.find_spec("torch") is None
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_import_alone, _subpackages()))
    failed = [f"{name}:\n{err}" for name, rc, err in results
              if rc != 0 and not (torch_missing and "No module named 'torch'" in err)]
    assert not failed, "packages that do not import on their own:\n" + "\n".join(failed)


def test_public_api_resolves_without_torch():
    """Every name of ``bevloc.__all__`` resolves, and ``import bevloc`` loads no torch (a fresh
    interpreter with torch made unimportable)."""
    code = ("import sys; sys.modules['torch'] = None\n"
            "import bevloc\n"
            "missing = [n for n in bevloc.__all__ if not hasattr(bevloc, n)]\n"
            "assert not missing, missing\n"
            "heavy = sorted(m for m, v in sys.modules.items() if v is not None and m.split('.')[0] in ('torch', 'timm', 'torchvision', 'rerun', 'onnxruntime'))\n"
            "assert not heavy, heavy[:5]\n"
            "print(len(bevloc.__all__))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert int(r.stdout) >= 10


def test_the_tests_mirror_the_source_tree():
    """A test folder per package of ``bevloc`` (``tests/maps`` tests ``bevloc.maps``); top-level
    modules are tested at the top; ``tests/reference`` holds the numpy oracles, not tests."""
    tests = Path(__file__).resolve().parent
    packages = {p.name for p in ROOT.iterdir() if (p / "__init__.py").is_file()}
    folders = {p.name for p in tests.iterdir() if p.is_dir() and not p.name.startswith((".", "_")) and p.name != "reference"}
    assert folders <= packages, f"test folders without a package: {sorted(folders - packages)}"
    assert not list((tests / "reference").glob("test_*.py")), "tests/reference holds oracles, not tests"
