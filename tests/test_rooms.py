"""The simulation's rooms (``DESIGN.md``): the robot's side sees only the tracker's files and
what it is given, never the world. Checked on the source files with :mod:`ast`, not by
importing them (an import made only inside a function counts as well)."""

from __future__ import annotations

import ast
import builtins
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[1] / "src" / "demo2robot"

#: the modules outside ``sim/`` that compose the simulator with the pipeline, and why each may
COMPOSITION = {
    "__main__.py": "runs the command line",
    "cli.py": "the commands `simulate`, `demonstrate`, `experiment` and `demo` run the simulator",
    "experiments.py": "the paper's experiments: simulate, learn (on the robot's side), execute",
    "example.py": "the bundled example: simulates more demonstrations of the true door",
    "evaluation.py": "scores results against the simulated ground truth (the true door's arc)",
}
#: the one module of ``sim/`` the pipeline may import: the MuJoCo conventions (quaternion
#: order, MJCF poses) that the arm's model shares with the scenes
SHARED = ("demo2robot.sim.mujoco_adapter",)
#: the rooms whose output the robot's side sees
SEEN_BY_THE_ROBOT = ("tracker.py", "knowledge.py")
#: the one function of experiments.py that learns for the robot, and all it may be handed:
#: the demonstrations' folders, the given mesh, the perceived poses, its gripper, the method
ROBOT_SIDE = "learn_and_plan"
ROBOT_INPUTS = {
    "folders",
    "mesh",
    "perceived",
    "spec",
    "corrected",
    "adapted",
    "hand_at",
    "grasp",
    "robot",
}


def _module_name(path: Path, root: Path) -> str:
    parts = list(path.relative_to(root.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _is_module(name: str, root: Path) -> bool:
    """Whether ``name`` (``demo2robot.x.y``) is a module or package of the tree at ``root``."""
    rel = Path(*name.split(".")[1:]) if "." in name else Path()
    return (root / rel).with_suffix(".py").is_file() or (root / rel / "__init__.py").is_file()


def imports(path: Path, root: Path = SRC) -> set[str]:
    """The modules a source file imports, anywhere in it: ``import a.b``, ``from a import b``
    (``a.b`` where b is a module, else ``a``), relative imports resolved, and
    ``importlib.import_module`` / ``__import__`` of a literal name."""
    tree = ast.parse(path.read_text(), filename=str(path))
    here = _module_name(path, root)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join([*up, base] if base else up)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if _is_module(sub, root) else base)
        elif isinstance(node, ast.Call):
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", "")
            if name in ("import_module", "__import__") and node.args:
                arg = node.args[0]
                if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                    found.add(arg.value)
    return found


def _reaches(name: str, target: str) -> bool:
    return name == target or name.startswith(target + ".")


def pipeline_violations(root: Path = SRC) -> dict[str, list[str]]:
    """For each pipeline module (outside ``sim/`` and :data:`COMPOSITION`), the simulator's
    modules (or the composing modules) it imports."""
    composing = [f"demo2robot.{name.removesuffix('.py')}" for name in COMPOSITION]
    out = {}
    for path in sorted(root.rglob("*.py")):
        rel = path.relative_to(root)
        if rel.parts[0] == "sim" or rel.as_posix() in COMPOSITION:
            continue
        bad = sorted(
            name
            for name in imports(path, root)
            if (_reaches(name, "demo2robot.sim") and not any(_reaches(name, s) for s in SHARED))
            or any(_reaches(name, c) for c in composing)
        )
        if bad:
            out[rel.as_posix()] = bad
    return out


def closure(path: Path, root: Path = SRC) -> set[str]:
    """Every module of the package that ``path`` imports, directly or through others."""
    seen: set[str] = set()
    todo = [path]
    while todo:
        for name in imports(todo.pop(), root):
            if not name.startswith("demo2robot") or name in seen or not _is_module(name, root):
                continue
            seen.add(name)
            rel = Path(*name.split(".")[1:])
            file = (root / rel).with_suffix(".py")
            todo.append(file if file.is_file() else root / rel / "__init__.py")
    return seen


def test_the_composing_modules_exist():
    for name in COMPOSITION:
        assert (SRC / name).is_file(), f"{name} is listed as composing the simulator but is gone"
    for room in ("tasks", "human", "tracker", "knowledge", "physics", "demonstrator"):
        assert (SRC / "sim" / f"{room}.py").is_file()


def test_the_pipeline_never_imports_the_simulator():
    assert pipeline_violations() == {}, (
        "the pipeline's modules may not import demo2robot.sim (but "
        f"{', '.join(SHARED)}) nor the modules that compose it ({', '.join(COMPOSITION)})"
    )


@pytest.mark.parametrize("room", SEEN_BY_THE_ROBOT)
def test_what_the_robot_sees_never_reaches_the_physics(room):
    reached = closure(SRC / "sim" / room)
    assert "demo2robot.sim.physics" not in reached, f"sim/{room} reaches sim.physics"


def test_the_tracker_knows_nothing_of_the_world_and_the_world_nothing_of_the_rest():
    # the tracker is handed true poses as functions of time, not the world's geometry
    tracker = closure(SRC / "sim" / "tracker.py")
    assert not tracker & {"demo2robot.sim.tasks", "demo2robot.sim.human", "demo2robot.sim.meshes"}
    # the world is the lowest room
    world = {n for n in closure(SRC / "sim" / "tasks.py") if _reaches(n, "demo2robot.sim")}
    assert world == set()


def _experiments() -> tuple[ast.Module, dict[ast.AST, ast.AST]]:
    tree = ast.parse((SRC / "experiments.py").read_text())
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    return tree, parents


def _enclosing_function(node: ast.AST, parents: dict[ast.AST, ast.AST]) -> str | None:
    while node in parents:
        node = parents[node]
        if isinstance(node, ast.FunctionDef):
            return node.name
    return None


def _sim_names(tree: ast.Module) -> set[str]:
    """Names that experiments.py binds from the simulator's modules."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and _reaches(node.module or "", "demo2robot.sim"):
            names.update(a.asname or a.name for a in node.names)
        elif isinstance(node, ast.Import):
            names.update(
                (a.asname or a.name).split(".")[0]
                for a in node.names
                if _reaches(a.name, "demo2robot.sim")
            )
    return names


def robot_side_violations(tree: ast.Module, parents: dict[ast.AST, ast.AST]) -> list[str]:
    """How experiments.py lets the robot's learning see more than its folders, the given
    mesh and the perceived poses."""
    problems = []
    (robot,) = [
        n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == ROBOT_SIDE
    ] or [None]
    if robot is None:
        return [f"no function {ROBOT_SIDE}"]
    args = robot.args
    params = {a.arg for a in args.posonlyargs + args.args + args.kwonlyargs}
    if args.vararg or args.kwarg or params - ROBOT_INPUTS:
        problems.append(f"{ROBOT_SIDE} takes {sorted(params)}, only {sorted(ROBOT_INPUTS)} allowed")
    # inside it: its parameters, its own locals, builtins, and what experiments.py imports
    # from outside the simulator; nothing defined in experiments.py, nothing of demo2robot.sim
    outside = set()
    for node in tree.body:
        if isinstance(node, ast.ImportFrom) and not _reaches(node.module or "", "demo2robot.sim"):
            outside.update(a.asname or a.name for a in node.names)
        elif isinstance(node, ast.Import):
            outside.update(
                (a.asname or a.name).split(".")[0]
                for a in node.names
                if not _reaches(a.name, "demo2robot.sim")
            )
    local = {
        n.id for n in ast.walk(robot) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Store)
    }
    allowed = params | local | outside | set(dir(builtins))
    used = {
        n.id for n in ast.walk(robot) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)
    }
    if used - allowed:
        problems.append(f"{ROBOT_SIDE} uses {sorted(used - allowed)}")
    # only it learns and plans
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        f = node.func
        learns = (isinstance(f, ast.Name) and f.id == "learn") or (
            isinstance(f, ast.Attribute) and f.attr in ("learn", "generate")
        )
        if learns and _enclosing_function(node, parents) != ROBOT_SIDE:
            problems.append(f"line {node.lineno} learns or plans outside {ROBOT_SIDE}")
        # what its callers hand it: nothing of the world
        if isinstance(f, ast.Name) and f.id == ROBOT_SIDE:
            sim = _sim_names(tree)
            for arg in [*node.args, *(k.value for k in node.keywords)]:
                names = {n.id for n in ast.walk(arg) if isinstance(n, ast.Name)}
                attrs = {n.attr for n in ast.walk(arg) if isinstance(n, ast.Attribute)}
                if names & sim or attrs & {"geometry", "where"}:
                    problems.append(f"line {node.lineno} hands {ROBOT_SIDE} the world")
    return problems


def test_the_robot_learns_from_its_folders_the_given_mesh_and_the_perceived_pose():
    tree, parents = _experiments()
    assert robot_side_violations(tree, parents) == []


# -- the checks catch what they should --------------------------------------------------------


def _tree(tmp_path: Path, files: dict[str, str]) -> Path:
    root = tmp_path / "demo2robot"
    for name, text in {"__init__.py": "", "sim/__init__.py": "", **files}.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    for name in ("physics", "tasks", "tracker", "mujoco_adapter"):
        (root / "sim" / f"{name}.py").touch()
    for name in COMPOSITION:
        (root / name).touch()
    return root


@pytest.mark.parametrize(
    "text",
    [
        "from demo2robot.sim import simulate\n",
        "import demo2robot.sim.tasks\n",
        "from demo2robot.sim.tasks import DoorGeometry\n",
        "from .sim import tasks\n",
        "def f():\n    from demo2robot.sim.physics import execute\n",
        "import importlib\nm = importlib.import_module('demo2robot.sim.tasks')\n",
        "from demo2robot import experiments\n",
    ],
)
def test_a_forbidden_import_is_caught(tmp_path, text):
    root = _tree(tmp_path, {"segment.py": text})
    assert list(pipeline_violations(root)) == ["segment.py"]


def test_the_shared_adapter_and_the_composing_modules_are_allowed(tmp_path):
    root = _tree(
        tmp_path,
        {
            "arm/model.py": "from demo2robot.sim.mujoco_adapter import COMPILER\n",
            "arm/other.py": "from demo2robot.sim import mujoco_adapter as mj\n",
            "experiments.py": "from demo2robot.sim.physics import execute\n",
        },
    )
    assert pipeline_violations(root) == {}


def test_a_room_that_reaches_the_physics_through_another_is_caught(tmp_path):
    root = _tree(
        tmp_path,
        {
            "sim/knowledge.py": "from demo2robot.sim.tasks import Geometry\n",
            "sim/tasks.py": "from demo2robot.sim import physics\n",
        },
    )
    assert "demo2robot.sim.physics" in closure(root / "sim" / "knowledge.py", root)


@pytest.mark.parametrize(
    "change",
    [
        ("mesh: ObjectModel,", "mesh: ObjectModel,\n    geometry: Geometry,"),
        ("    learned = learn(", "    moved\n    learned = learn("),
        ("task.model,", "task.geometry,"),
        (
            "            scene = build_scene(",
            "            learn([], None)\n            scene = build_scene(",
        ),
        (
            "            scene = build_scene(",
            "            learned.model.generate(SE3.identity())\n            scene = build_scene(",
        ),
    ],
)
def test_the_robot_side_check_catches_a_leak(change):
    text = (SRC / "experiments.py").read_text()
    old, new = change
    assert old in text, f"update this test: {old!r} is no longer in experiments.py"
    tree = ast.parse(text.replace(old, new, 1))
    parents = {child: node for node in ast.walk(tree) for child in ast.iter_child_nodes(node)}
    assert robot_side_violations(tree, parents) != []
