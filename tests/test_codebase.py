"""House rules that a grep can check (STYLE.md §7): import direction, no import cycle, no private
name imported across modules, module size, no global RNG, thin CLI."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "eaa_cli"
MODULES = sorted(PKG.rglob("*.py"))

# Layers from top to bottom; a module may import only from its own layer or lower ones.
LAYERS = {
    "cli": 4,  # the eaa_cli/cli/ package
    "stages": 3,
    "sweep": 3,
    "pipelines": 3,
    "advising": 2,
    "trees": 2,
    "learners": 2,
    "envs": 1,
    "defaults": 1,  # the per-env-family defaults table (reads the env registry)
    "store": 0,
    "events": 0,
    "errors": 0,
    "registry": 0,
    "seeding": 0,
    "numerics": 0,
    "sources": 0,
    "__init__": 5,  # the package root re-exports the public API (lazily)
}

BANNED_RNG = re.compile(
    r"np\.random\.(seed|rand|randn|randint|choice|shuffle|permutation|uniform|normal|random)\b"
    r"|\brandom\.(seed|random|randint|choice|shuffle|uniform)\("
    r"|torch\.manual_seed|\bhash\("
)


def _layer(path: Path) -> str:
    rel = path.relative_to(PKG)
    return rel.parts[0].removesuffix(".py")


def _imports(path: Path) -> list[str]:
    tree = ast.parse(path.read_text())
    names = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names += [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.append("." * node.level + node.module)  # relative: ".sim_physics"
    return names


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_imports_flow_one_way(path: Path) -> None:
    own = LAYERS[_layer(path)]
    for name in _imports(path):
        if name.startswith("eaa_cli."):
            target = name.split(".")[1]
            assert LAYERS[target] <= own or target == _layer(path), (
                f"{path.name} ({_layer(path)}) imports {name}: imports must flow "
                "cli -> stages -> advising/trees/learners -> envs"
            )


# --- the module graph --------------------------------------------------------------------------

MAX_LINES = 1000
"""no module of eaa_cli/ is longer (STYLE.md: one concept per module)"""

# Known exceptions (none today). A test below fails when an entry is no longer needed, so they
# cannot go stale.
KNOWN_LONG: set[str] = set()
KNOWN_CYCLES: set[frozenset[str]] = set()
KNOWN_PRIVATE_IMPORTS: set[tuple[str, str]] = set()


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PKG.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


NAMES = {_module_name(p): p for p in MODULES}


def _imported(path: Path) -> Iterator[tuple[str, str | None]]:
    """(module, attribute) for every eaa_cli import in ``path``, function-local ones included.

    ``from eaa_cli.a import b`` yields ``("eaa_cli.a.b", None)`` when ``b`` is a module, else
    ``("eaa_cli.a", "b")``; ``import eaa_cli.a`` yields ``("eaa_cli.a", None)``.
    """
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.split(".")[0] == "eaa_cli":
                    yield alias.name, None
        elif isinstance(node, ast.ImportFrom) and node.module:
            module = node.module
            if node.level:  # relative (the compiled HFO core's modules bind to each other so)
                package = _module_name(path).split(".")
                if path.name != "__init__.py":
                    package = package[:-1]
                module = ".".join([*package[: len(package) - node.level + 1], module])
            if module.split(".")[0] != "eaa_cli":
                continue
            for alias in node.names:
                full = f"{module}.{alias.name}"
                yield (full, None) if full in NAMES else (module, alias.name)


def _graph() -> dict[str, set[str]]:
    graph = {}
    for name, path in NAMES.items():
        graph[name] = {target for target, _ in _imported(path) if target in NAMES} - {name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """One cycle (a path that returns to its start) per strongly connected component."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    components = []

    def visit(v: str) -> None:  # Tarjan's algorithm
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:  # v is the root of a component: pop it
            component = {stack.pop()}
            while v not in component:
                component.add(stack.pop())
            if len(component) > 1:
                components.append(component)

    for v in sorted(graph):
        if v not in index:
            visit(v)
    cycles = []
    for component in components:
        start = min(component)
        path, seen = [start], {start}
        while True:  # walk inside the component until a module repeats
            step = min(w for w in graph[path[-1]] if w in component)
            if step in seen:
                cycles.append(path[path.index(step) :] + [step])
                break
            path.append(step)
            seen.add(step)
    return cycles


def test_no_import_cycle() -> None:
    """Imports of eaa_cli modules (at the top or inside functions) form no cycle."""
    cycles = _cycles(_graph())
    new = [c for c in cycles if frozenset(c) not in KNOWN_CYCLES]
    assert not new, "import cycles: " + "; ".join(" -> ".join(c) for c in new)
    stale = KNOWN_CYCLES - {frozenset(c) for c in cycles}
    assert not stale, f"no longer cycles; remove them from KNOWN_CYCLES: {stale}"


def test_cycle_finder_reports_the_cycle() -> None:
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a", "d"}, "d": set()}
    assert _cycles(graph) == [["a", "b", "c", "a"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_figures_read_the_pipeline_model_not_the_scheduler() -> None:
    """``stages/figures.py`` (and what it imports) reaches ``eaa_cli.pipelines``, never
    ``eaa_cli.sweep``: drawing a figure must not depend on how cells are built."""
    graph = _graph()
    seen, todo = set(), ["eaa_cli.stages.figures"]
    while todo:
        name = todo.pop()
        if name not in seen:
            seen.add(name)
            todo += graph[name]
    assert "eaa_cli.pipelines" in seen and "eaa_cli.sweep" not in seen


def test_no_private_name_is_imported_across_modules() -> None:
    """``from eaa_cli.x import _name`` (or ``import eaa_cli.x._y``) reaches into another module's
    privates: make the name public, with a docstring, or keep its user in its module."""
    found = set()
    for name, path in NAMES.items():
        for target, attr in _imported(path):
            parts = target.split(".") + ([attr] if attr else [])
            if any(p.startswith("_") and not p.startswith("__") for p in parts):
                found.add((name, ".".join(parts)))
    new = found - KNOWN_PRIVATE_IMPORTS
    assert not new, "private names imported across modules: " + ", ".join(
        f"{m} imports {t}" for m, t in sorted(new)
    )
    stale = KNOWN_PRIVATE_IMPORTS - found
    assert not stale, f"no longer imported; remove them from KNOWN_PRIVATE_IMPORTS: {stale}"


def test_no_module_is_over_the_line_limit() -> None:
    lengths = {str(p.relative_to(PKG)): len(p.read_text().splitlines()) for p in MODULES}
    long = {m for m, n in lengths.items() if n > MAX_LINES}
    new = sorted(long - KNOWN_LONG)
    assert not new, f"modules over {MAX_LINES} lines; split them: " + ", ".join(
        f"{m} ({lengths[m]})" for m in new
    )
    stale = KNOWN_LONG - long
    assert not stale, f"no longer over {MAX_LINES} lines; remove them from KNOWN_LONG: {stale}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_only_cli_imports_typer_and_rich(path: Path) -> None:
    if _layer(path) == "cli":
        return
    for name in _imports(path):
        assert name.split(".")[0] not in {"typer", "rich", "click"}, f"{path.name} imports {name}"


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_no_global_rng(path: Path) -> None:
    if path.name == "seeding.py":
        return
    for lineno, line in enumerate(path.read_text().splitlines(), 1):
        code = line.split("#", 1)[0]
        assert not BANNED_RNG.search(code), (
            f"{path.name}:{lineno} uses a global RNG: {line.strip()}"
        )


@pytest.mark.parametrize("path", MODULES, ids=lambda p: str(p.relative_to(PKG)))
def test_modules_state_their_api(path: Path) -> None:
    tree = ast.parse(path.read_text())
    assert ast.get_docstring(tree), f"{path} has no module docstring"
    if path.name != "__main__.py":
        assert any(
            isinstance(n, ast.Assign)
            and any(getattr(t, "id", "") == "__all__" for t in n.targets)
            or isinstance(n, ast.AnnAssign)
            and getattr(n.target, "id", "") == "__all__"
            for n in tree.body
        ), f"{path} has no __all__"


def test_package_root_exports_resolve() -> None:
    import eaa_cli

    for name in eaa_cli.__all__:
        assert getattr(eaa_cli, name) is not None, name
    with pytest.raises(AttributeError, match="has no attribute 'nope'"):
        eaa_cli.nope  # noqa: B018


def test_importing_the_package_is_cheap() -> None:
    """`import eaa_cli` loads none of the stages it exports (nor torch) until one is used."""
    code = (
        "import sys\n"
        "import eaa_cli\n"
        "assert 'advise' in eaa_cli.__all__ and 'run_plan' in eaa_cli.__all__\n"
        "print('torch' in sys.modules, any(m.startswith('eaa_cli.stages') for m in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False False", out.stderr


def test_package_root_exports_the_stage_entry_points() -> None:
    import eaa_cli
    from eaa_cli.pipelines import load_pipeline, plan
    from eaa_cli.stages.advise import AdviseConfig, advise
    from eaa_cli.stages.figures import plot_figure
    from eaa_cli.stages.train_ltt import LttConfig, train_ltt
    from eaa_cli.stages.transfer import TransferConfig, transfer
    from eaa_cli.sweep import run_plan

    for obj in (AdviseConfig, advise, TransferConfig, transfer, LttConfig, train_ltt):
        assert getattr(eaa_cli, obj.__name__) is obj
    for obj in (plot_figure, load_pipeline, plan, run_plan):
        assert getattr(eaa_cli, obj.__name__) is obj


def test_the_cli_and_a_numpy_rollout_never_import_torch() -> None:
    """`eaa --help` and an env rollout are pure numpy: importing torch (≈ 1 s) is left to the
    stages that train or load networks."""
    code = (
        "import sys\n"
        "from typer.testing import CliRunner\n"
        "from eaa_cli.cli import app\n"
        "from eaa_cli.envs import make\n"
        "assert CliRunner().invoke(app, ['--help']).exit_code == 0\n"
        "env = make('usar-4room')\n"
        "obs, masks = env.reset_arrays(0)\n"
        "import numpy as np\n"
        "env.step_arrays(np.array([masks[0].argmax(), masks[1].argmax()]))\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr


# import name -> distribution, for the third-party packages eaa_cli imports; optional ones by extra
_DISTRIBUTIONS = {"sklearn": "scikit-learn", "mypyc": "mypy"}
_OPTIONAL = {"ray", "submitit", "mypyc", "setuptools", "pyarrow", "tensorboard"}
"""imported only by optional features: [ray], [slurm], [native], [export]"""


def test_every_third_party_import_is_declared() -> None:
    """Each package eaa_cli imports is a declared dependency (optional ones in an extra)."""
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]

    project = tomllib.loads((PKG.parent / "pyproject.toml").read_text())["project"]

    def names(specs: list[str]) -> set[str]:
        return {re.split(r"[<>=!~;\[ ]", s, maxsplit=1)[0].strip().lower() for s in specs}

    required = names(project["dependencies"])
    extras = set().union(*(names(v) for v in project["optional-dependencies"].values()))
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    for path in MODULES:
        for name in _imports(path):
            top = name.split(".")[0]
            if top in stdlib or top == "eaa_cli" or name.startswith("."):
                continue
            dist = _DISTRIBUTIONS.get(top, top).lower()
            where = required | (extras if top in _OPTIONAL else set())  # tomli: Python < 3.11
            assert dist in where, f"{path.relative_to(PKG)} imports {top}, which is not declared"


def test_every_dependency_has_a_floor_that_ci_installs() -> None:
    """Every requirement names a minimum version (`.ci/min_constraints.py` pins it and `make
    test-min` runs the suite on it), and torch's floor is the build the Makefile installs."""
    try:
        import tomllib
    except ImportError:  # Python 3.10
        import tomli as tomllib  # type: ignore[no-redef]

    project = tomllib.loads((PKG.parent / "pyproject.toml").read_text())["project"]
    specs = list(project["dependencies"])
    for extra in project["optional-dependencies"].values():
        specs += extra
    for spec in specs:
        requirement = spec.split(";", 1)[0]
        assert re.search(r"(>=|==)\s*\d", requirement), f"{spec!r} has no minimum version"
    makefile = (PKG.parent / "Makefile").read_text()
    torch_spec = re.search(r"^TORCH_SPEC \?= torch==([\d.]+)$", makefile, re.M)
    assert torch_spec is not None, "the Makefile pins torch in TORCH_SPEC"
    floor = next(s for s in project["dependencies"] if s.startswith("torch"))
    assert floor == f"torch>={torch_spec.group(1).removesuffix('.0')}", (floor, torch_spec[1])


def test_no_link_in_the_tree_leaves_the_repository() -> None:
    """A symlink to an absolute path or outside the checkout dangles in every other clone."""
    root = PKG.parent
    top = ("eaa_cli", "pipelines", "artifacts", "tests", "docs", "results", "benchmarks", ".ci")
    for name in top:
        for path in (root / name).rglob("*") if (root / name).exists() else ():
            if path.is_symlink():
                target = path.readlink()
                resolved = (path.parent / target).resolve()
                assert not target.is_absolute() and resolved.is_relative_to(root), (
                    f"{path.relative_to(root)} links to {target}"
                )
