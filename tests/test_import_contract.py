"""The import contract: which layer of the project may import what.

Every ``.py`` file of the project packages in the repository root is parsed with :mod:`ast`
(nothing is imported, so the test runs without numpy, pybullet or ROS). All imports count:
module-level ones, imports inside functions (lazy), inside classes, ``try``/``except`` blocks,
and ``importlib.import_module("literal")`` / ``__import__("literal")`` calls. Relative imports
are resolved against the importing module's package.

``if TYPE_CHECKING:`` imports are checked like every other import. One that breaks a rule is
accepted only if the pair ``(module, imported)`` is listed in :data:`TYPE_CHECKING_EXCEPTIONS`
(today: none); a listed pair that no longer occurs is itself a failure. They are not counted as
executed at import time (see the import-time rules below), because they are not.

Rules, all data-driven from the tables below:

(a) :data:`LAYERS`: a module imports only modules of its own layer or of layers below it, plus
    the standard library and the third-party packages allowed for its layer.
(b) :data:`NEVER`: imports forbidden even though the layer table would allow them (bullet_sim
    never imports decision; recording never pybullet nor bullet_sim; ros1_bridge never
    pybullet; pybullet nowhere outside bullet_sim; ROS 1 nowhere outside ros1_bridge), checked
    on direct imports (lazy ones included) and on what importing a module actually loads
    (module-level imports followed transitively, parent packages included). ROS 1 (rospy, the
    message packages, rosgraph, roslib, rosbag, genpy...) may be imported at module level only
    by the designated module ``ros1_bridge.live_msgs``; every other ros1_bridge module imports
    it lazily, and every project module except those in :data:`ROS_AT_IMPORT` imports without
    ROS installed.
(c) every project module belongs to a layer: a new top-level package (a directory of the
    repository root with an ``__init__.py``, or a package listed in setup.cfg) must be added to
    :data:`LAYERS`; every import of a project package, and every setup.cfg entry point, names a
    module that exists.
(d) a self-test on a fake tree in ``tmp_path`` shows the checker reports violations.
"""

from __future__ import annotations

import ast
import configparser
import sys
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: marker in a layer's third-party set: the ROS 1 packages (see :func:`is_ros`)
ROS = "<ROS 1 packages>"


@dataclass(frozen=True)
class Layer:
    rank: int
    name: str
    #: a prefix ``p`` covers ``p`` and ``p.*``; the longest matching prefix wins
    prefixes: tuple[str, ...]
    third_party: frozenset[str]


LAYERS: tuple[Layer, ...] = (
    # the one error root every layer's errors derive from (the standard library only)
    Layer(-1, "error root", ("habitbench_errors",), frozenset()),
    Layer(0, "decision", ("decision",), frozenset({"numpy", "scipy"})),
    Layer(1, "tasks", ("tasks",), frozenset({"numpy"})),
    Layer(
        2,
        "physics",
        ("bullet_sim", "urdf"),
        frozenset({"numpy", "pybullet", "pybullet_utils", "filterpy"}),
    ),
    # lz4: the chunk compressor rosbags itself uses, called with frames roslz4 reads;
    # orjson: the decision records' JSON, one per decision
    Layer(3, "recording", ("recording",), frozenset({"numpy", "rosbags", "lz4", "orjson"})),
    Layer(
        4,
        "orchestration",
        ("habitbench",),
        frozenset(
            {
                "numpy",
                "scipy",
                "statsmodels",  # verdict power, Holm, the two-step study's regression
                "matplotlib",
                "tqdm",
                "gymnasium",
                "ray",
                "rosbags",
                "PIL",
                "imageio",
            }
        ),
    ),
    Layer(5, "live ROS nodes", ("ros1_bridge",), frozenset({"numpy", ROS})),
    # the command line, a package of its own above every other: the standard library
    # (argparse, shlex, importlib...) and the layers below
    Layer(6, "command line", ("habitbench_cli",), frozenset()),
)

#: top-level packages of ROS 1 besides the ``*_msgs`` / ``*_srvs`` message packages
ROS_PACKAGES = frozenset(
    {
        "rospy",
        "rosgraph",
        "roslib",
        "rosbag",
        "genpy",
        "genmsg",
        "rospkg",
        "roscpp",
        "rosmaster",
        "rosnode",
        "rostopic",
        "rosservice",
        "rosparam",
        "roslaunch",
        "rosout",
        "message_filters",
        "actionlib",
        "tf",
        "tf2_ros",
        "dynamic_reconfigure",
    }
)

#: the one module allowed to import ROS 1 at module level
ROS_DESIGNATED = frozenset({"ros1_bridge.live_msgs"})
#: modules that may need ROS 1 when imported: the designated module and the modules that import
#: it at module level (only ever imported lazily themselves)
ROS_AT_IMPORT = ROS_DESIGNATED | {"ros1_bridge.live_record"}

#: ``(module, imported)`` pairs accepted although they break a rule, because the import sits
#: under ``if TYPE_CHECKING:``; only such imports can be listed here
TYPE_CHECKING_EXCEPTIONS: frozenset[tuple[str, str]] = frozenset()

#: directories of the repository root that hold no project package
NOT_PROJECT = frozenset({"tests", "benchmarks", "docs"})


def is_ros(name: str) -> bool:
    top = name.split(".")[0]
    return top in ROS_PACKAGES or top.endswith(("_msgs", "_srvs"))


def under(*prefixes: str) -> Callable[[str], bool]:
    return lambda name: any(name == p or name.startswith(p + ".") for p in prefixes)


def outside(*prefixes: str) -> Callable[[str], bool]:
    inside = under(*prefixes)
    return lambda name: not inside(name)


@dataclass(frozen=True)
class Never:
    why: str
    importer: Callable[[str], bool]
    imported: Callable[[str], bool]


PYBULLET = under("pybullet", "pybullet_utils", "pybullet_data", "pybullet_envs")

NEVER: tuple[Never, ...] = (
    Never("bullet_sim never imports decision", under("bullet_sim"), under("decision")),
    Never("recording never imports pybullet", under("recording"), PYBULLET),
    Never("recording never imports bullet_sim", under("recording"), under("bullet_sim")),
    Never("ros1_bridge never imports pybullet", under("ros1_bridge"), PYBULLET),
    Never("pybullet only inside bullet_sim", outside("bullet_sim"), PYBULLET),
    Never("ROS 1 only inside ros1_bridge", outside("ros1_bridge"), is_ros),
)


@dataclass(frozen=True)
class Import:
    target: str  # absolute dotted name, resolved against the project's modules
    line: int
    lazy: bool  # inside a function body
    type_checking: bool  # under ``if TYPE_CHECKING:``

    def where(self, path: str) -> str:
        kind = ", TYPE_CHECKING" if self.type_checking else ", lazy" if self.lazy else ""
        return f"[{path}:{self.line}{kind}]"


@dataclass
class Module:
    name: str
    path: str  # relative to the root
    imports: list[Import] = field(default_factory=list)


@dataclass
class Tree:
    root: Path
    packages: tuple[str, ...]
    modules: dict[str, Module]

    def is_project(self, name: str) -> bool:
        return name.split(".")[0] in self.packages


# -- scanning ---------------------------------------------------------------------------------


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


class _Collector(ast.NodeVisitor):
    def __init__(self, package: str, known: set[str]) -> None:
        self.package = package  # the package relative imports resolve against
        self.known = known
        self.found: list[tuple[str, int, bool, bool]] = []
        self.lazy = 0
        self.type_checking = 0

    def _add(self, target: str, node: ast.AST) -> None:
        self.found.append((target, node.lineno, self.lazy > 0, self.type_checking > 0))

    def _function(self, node: ast.AST) -> None:
        self.lazy += 1
        self.generic_visit(node)
        self.lazy -= 1

    visit_FunctionDef = visit_AsyncFunctionDef = visit_Lambda = _function

    def visit_If(self, node: ast.If) -> None:
        if not _is_type_checking(node.test):
            self.generic_visit(node)
            return
        self.visit(node.test)
        self.type_checking += 1
        for stmt in node.body:
            self.visit(stmt)
        self.type_checking -= 1
        for stmt in node.orelse:  # the ``else`` of TYPE_CHECKING runs
            self.visit(stmt)

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, node)

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.level:
            parts = self.package.split(".")
            base_parts = parts[: len(parts) - node.level + 1]
            base = ".".join(base_parts + ([node.module] if node.module else []))
        else:
            base = node.module or ""
        for alias in node.names:
            sub = f"{base}.{alias.name}"
            self._add(sub if sub in self.known else base, node)

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        name = func.attr if isinstance(func, ast.Attribute) else getattr(func, "id", None)
        if (
            name in ("import_module", "__import__")
            and node.args
            and isinstance(node.args[0], ast.Constant)
            and isinstance(node.args[0].value, str)
            and not node.args[0].value.startswith(".")
        ):
            self._add(node.args[0].value, node)
        self.generic_visit(node)


def module_name(root: Path, path: Path) -> tuple[str, bool]:
    parts = list(path.relative_to(root).with_suffix("").parts)
    is_package = parts[-1] == "__init__"
    if is_package:
        parts.pop()
    return ".".join(parts), is_package


def scan(root: Path, packages: Iterable[str]) -> Tree:
    """Every module of ``packages`` (directories of ``root``) and its imports."""
    packages = tuple(packages)
    files = {}
    for package in packages:
        for path in sorted((root / package).rglob("*.py")):
            files[path] = module_name(root, path)
    known = {name for name, _ in files.values()}
    modules = {}
    for path, (name, is_package) in files.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        collector = _Collector(name if is_package else name.rpartition(".")[0], known)
        collector.visit(tree)
        module = Module(name, path.relative_to(root).as_posix())
        module.imports = [Import(*found) for found in collector.found]
        modules[name] = module
    return Tree(root, packages, modules)


def discover_packages(root: Path) -> list[str]:
    """Top-level packages of the repository root (directories with an ``__init__.py``)."""
    return sorted(
        p.parent.name for p in root.glob("*/__init__.py") if p.parent.name not in NOT_PROJECT
    )


def layer_of(name: str, layers: Iterable[Layer] = LAYERS) -> Layer | None:
    best, best_len = None, -1
    for layer in layers:
        for prefix in layer.prefixes:
            if under(prefix)(name) and len(prefix) > best_len:
                best, best_len = layer, len(prefix)
    return best


def _third_party_allowed(layer: Layer, name: str) -> bool:
    top = name.split(".")[0]
    return top in layer.third_party or (ROS in layer.third_party and is_ros(top))


def _excused(module: str, imp: Import, exceptions: frozenset[tuple[str, str]]) -> bool:
    return imp.type_checking and (module, imp.target) in exceptions


# -- the checks -------------------------------------------------------------------------------


def layer_violations(
    tree: Tree,
    layers: Iterable[Layer] = LAYERS,
    exceptions: frozenset[tuple[str, str]] = TYPE_CHECKING_EXCEPTIONS,
) -> list[str]:
    """(a) imports running up the layers, and third-party packages a layer may not use."""
    layers = tuple(layers)
    out = []
    for name, module in sorted(tree.modules.items()):
        mine = layer_of(name, layers)
        if mine is None:
            continue  # reported by unassigned_modules
        for imp in module.imports:
            if _excused(name, imp, exceptions):
                continue
            top = imp.target.split(".")[0]
            if tree.is_project(imp.target):
                theirs = layer_of(imp.target, layers)
                if theirs is not None and theirs.rank > mine.rank:
                    out.append(
                        f"{name} -> {imp.target} (layer {mine.rank} {mine.name} -> "
                        f"layer {theirs.rank} {theirs.name}) {imp.where(module.path)}"
                    )
            elif top not in sys.stdlib_module_names and not _third_party_allowed(mine, top):
                out.append(
                    f"{name} -> {imp.target} (layer {mine.rank} {mine.name} -> "
                    f"third-party {top}, not allowed in this layer) "
                    f"{imp.where(module.path)}"
                )
    return out


def _parents(name: str) -> list[str]:
    parts = name.split(".")
    return [".".join(parts[:i]) for i in range(1, len(parts) + 1)]


def loaded_on_import(tree: Tree, name: str) -> dict[str, list[str]]:
    """What importing ``name`` executes: each module or package reached, with the chain to it.

    Follows module-level imports (not lazy, not TYPE_CHECKING) transitively; importing
    ``a.b.c`` also runs ``a`` and ``a.b``. Outside packages are reached but not followed.
    """
    chains: dict[str, list[str]] = {name: [name]}
    for parent in _parents(name)[:-1]:
        chains[parent] = [name, parent]
    todo = deque(chains)
    while todo:
        current = todo.popleft()
        module = tree.modules.get(current)
        if module is None:
            continue
        for imp in module.imports:
            if imp.lazy or imp.type_checking:
                continue
            targets = _parents(imp.target) if tree.is_project(imp.target) else [imp.target]
            for target in targets:
                if target not in chains:
                    chains[target] = chains[current] + [target]
                    todo.append(target)
    return chains


def _first(chains: dict[str, list[str]], match: Callable[[str], bool]) -> list[str] | None:
    """The shortest chain to a matching module (the most specific name on a tie)."""
    hits = [chain for target, chain in chains.items() if match(target)]
    return min(hits, key=lambda c: (len(c), -len(c[-1]), c[-1])) if hits else None


def never_violations(
    tree: Tree,
    rules: Iterable[Never] = NEVER,
    exceptions: frozenset[tuple[str, str]] = TYPE_CHECKING_EXCEPTIONS,
    designated: frozenset[str] = ROS_DESIGNATED,
    ros_at_import: frozenset[str] = ROS_AT_IMPORT,
) -> list[str]:
    """(b) the never-imports rules, the ROS 1 module-level rule, and import-time ROS."""
    rules = tuple(rules)
    out = []
    for name, module in sorted(tree.modules.items()):
        for imp in module.imports:
            if _excused(name, imp, exceptions):
                continue
            for rule in rules:
                if rule.importer(name) and rule.imported(imp.target):
                    out.append(f"{name} -> {imp.target} ({rule.why}) {imp.where(module.path)}")
            if (
                is_ros(imp.target)
                and not imp.lazy
                and not imp.type_checking
                and under("ros1_bridge")(name)
                and name not in designated
            ):
                out.append(
                    f"{name} -> {imp.target} (ROS 1 at module level only in "
                    f"{', '.join(sorted(designated))}) {imp.where(module.path)}"
                )
        # what importing the module loads, beyond its own imports (reported above)
        direct = {p for imp in module.imports for p in _parents(imp.target)}
        chains = {t: c for t, c in loaded_on_import(tree, name).items() if t not in direct}
        for rule in rules:
            if rule.importer(name):
                hit = _first(chains, rule.imported)
                if hit:
                    out.append(
                        f"{name} -> {hit[-1]} ({rule.why}, on import via {' -> '.join(hit)})"
                    )
        hit = _first(chains, is_ros)
        if hit and name not in ros_at_import:
            out.append(f"{name} -> {hit[-1]} (needs ROS 1 on import, via {' -> '.join(hit)})")
    return out


def unassigned_modules(tree: Tree, layers: Iterable[Layer] = LAYERS) -> list[str]:
    """(c) modules no layer covers, and imports of project modules that do not exist."""
    layers = tuple(layers)
    out = [
        f"{name} ({module.path}) is in no layer of LAYERS"
        for name, module in sorted(tree.modules.items())
        if layer_of(name, layers) is None
    ]
    for name, module in sorted(tree.modules.items()):
        for imp in module.imports:
            if tree.is_project(imp.target) and imp.target not in tree.modules:
                out.append(
                    f"{name} -> {imp.target} (no such project module) {imp.where(module.path)}"
                )
    return out


def table_packages(layers: Iterable[Layer] = LAYERS) -> set[str]:
    return {prefix.split(".")[0] for layer in layers for prefix in layer.prefixes}


@lru_cache(maxsize=1)
def project() -> Tree:
    return scan(ROOT, sorted(table_packages() | set(discover_packages(ROOT))))


def _report(title: str, violations: list[str]) -> str:
    return f"{len(violations)} {title}:\n  " + "\n  ".join(violations)


# -- tests ------------------------------------------------------------------------------------


def test_no_import_runs_up_the_layers():
    violations = layer_violations(project())
    assert not violations, _report("imports up the layers or of disallowed packages", violations)


def test_never_imports():
    violations = never_violations(project())
    assert not violations, _report("forbidden imports", violations)


def test_every_module_is_in_a_layer():
    problems = [
        f"top-level package {p} is not in LAYERS"
        for p in discover_packages(ROOT)
        if p not in table_packages()
    ]
    problems += [
        f"LAYERS names {p}, which is not a package of the repository root"
        for p in sorted(table_packages())
        if not (ROOT / p / "__init__.py").is_file()
    ]
    setup = configparser.ConfigParser()
    setup.read(ROOT / "setup.cfg")
    listed = setup.get("options.packages.find", "include", fallback="").split()
    problems += [
        f"setup.cfg packages {p}, which is not in LAYERS"
        for p in sorted({p.split(".")[0] for p in listed} - table_packages())
    ]
    for group, lines in setup.items("options.entry_points"):  # imported by name at run time
        for line in lines.split("\n"):
            target = line.partition("=")[2].strip().partition(":")[0]
            if target and target not in project().modules:
                problems.append(f"setup.cfg entry point {group}: {line.strip()} names no module")
    problems += unassigned_modules(project())
    assert not problems, _report("modules outside the layer table", problems)


def test_type_checking_exceptions_are_current():
    tree = project()
    present = {
        (name, imp.target)
        for name, module in tree.modules.items()
        for imp in module.imports
        if imp.type_checking
    }
    stale = sorted(TYPE_CHECKING_EXCEPTIONS - present)
    assert not stale, f"TYPE_CHECKING_EXCEPTIONS lists imports that are gone: {stale}"


def test_the_scan_sees_the_project():
    tree = project()
    assert len(tree.modules) > 50
    runner = {imp.target for imp in tree.modules["habitbench.loop.runner"].imports}
    assert {"decision.faults", "recording.run_log", "tqdm"} <= runner
    assert any(
        imp.lazy and imp.target == "rospy" for imp in tree.modules["ros1_bridge.ros_env"].imports
    )


# -- (d) the checker catches violations -------------------------------------------------------


def _write(root: Path, files: dict[str, str]) -> None:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")


def test_checker_reports_a_violation(tmp_path):
    _write(
        tmp_path,
        {
            "decision/__init__.py": "",
            "decision/core.py": (
                "import numpy\n\n\ndef later():\n    from habitbench import runner\n"
            ),
            "decision/sub/__init__.py": "from ..core import later\n",
            "decision/typed.py": (
                "from typing import TYPE_CHECKING\n"
                "if TYPE_CHECKING:\n    from habitbench.runner import Run\n"
                "    from habitbench.plots import Plot\n"
            ),
            "decision/ok.py": "import math\nfrom . import core\n",
            "habitbench/__init__.py": "",
            "habitbench/runner.py": "from decision.core import later\nimport pybullet\n",
            "habitbench/plots.py": "",
            "habitbench_cli/__init__.py": "",
            "habitbench_cli/commands/__init__.py": "",
            "habitbench_cli/commands/run.py": "import rospy\nimport habitbench.runner\n",
            "bullet_sim/__init__.py": "from bullet_sim import world\n",
            "bullet_sim/world.py": "from habitbench.gone import x\nimport habitbench.runner\n",
            "ros1_bridge/__init__.py": "",
            "ros1_bridge/node.py": "import importlib\nimportlib.import_module('std_msgs.msg')\n",
            "ros1_bridge/msgs.py": "import rospy\n",
            "ros1_bridge/eager.py": "from ros1_bridge import msgs\n",
            "newpkg/__init__.py": "",
        },
    )
    layers = tuple(
        Layer(2, "physics", ("bullet_sim",), frozenset()) if layer.name == "physics" else layer
        for layer in LAYERS
    )
    tree = scan(
        tmp_path,
        ["decision", "habitbench", "habitbench_cli", "bullet_sim", "ros1_bridge", "newpkg"],
    )
    assert tree.modules["decision.sub"].imports[0].target == "decision.core"
    assert tree.modules["decision.ok"].imports[1].target == "decision.core"
    exceptions = frozenset({("decision.typed", "habitbench.plots")})

    up = layer_violations(tree, layers, exceptions)
    assert (
        "decision.core -> habitbench.runner (layer 0 decision -> layer 4 orchestration) "
        "[decision/core.py:5, lazy]"
    ) in up
    assert (
        "decision.typed -> habitbench.runner (layer 0 decision -> layer 4 orchestration) "
        "[decision/typed.py:3, TYPE_CHECKING]"
    ) in up
    assert not any("habitbench.plots" in v for v in up)  # the explicit exception
    assert any(v.startswith("habitbench.runner -> pybullet (layer 4") for v in up)
    assert any(v.startswith("habitbench_cli.commands.run -> rospy (layer 6") for v in up)
    assert any(v.startswith("bullet_sim.world -> habitbench.runner (layer 2") for v in up)
    assert not any(v.startswith(("decision.ok", "decision.sub")) for v in up)

    never = never_violations(tree, NEVER, exceptions, frozenset(), frozenset())
    assert any(v.startswith("habitbench.runner -> pybullet (pybullet only inside") for v in never)
    assert any(
        v.startswith("habitbench_cli.commands.run -> rospy (ROS 1 only inside") for v in never
    )
    assert any(
        v.startswith("ros1_bridge.node -> std_msgs.msg (ROS 1 at module level") for v in never
    )
    # bullet_sim reaches decision only through habitbench.runner, at import time
    assert (
        "bullet_sim.world -> decision.core (bullet_sim never imports decision, on import via "
        "bullet_sim.world -> habitbench.runner -> decision.core)"
    ) in never
    assert (
        "bullet_sim -> decision.core (bullet_sim never imports decision, on import via "
        "bullet_sim -> bullet_sim.world -> habitbench.runner -> decision.core)"
    ) in never
    assert (
        "ros1_bridge.msgs -> rospy (ROS 1 at module level only in ) [ros1_bridge/msgs.py:1]"
    ) in never
    assert (
        "ros1_bridge.eager -> rospy (needs ROS 1 on import, via "
        "ros1_bridge.eager -> ros1_bridge.msgs -> rospy)"
    ) in never
    designated = frozenset({"ros1_bridge.msgs"})
    relaxed = never_violations(tree, NEVER, exceptions, designated, designated)
    assert not any(v.startswith("ros1_bridge.msgs") for v in relaxed)
    assert any(v.startswith("ros1_bridge.eager -> rospy (needs ROS 1") for v in relaxed)

    unassigned = unassigned_modules(tree, layers)
    assert "newpkg (newpkg/__init__.py) is in no layer of LAYERS" in unassigned
    assert any(v.startswith("bullet_sim.world -> habitbench.gone (no such") for v in unassigned)
    assert "newpkg" in discover_packages(tmp_path)
