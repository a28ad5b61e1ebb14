"""The package's layers import downward only, and the node starts without the heavy evaluation imports."""
import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parent.parent / "dptracker_core"

# Bottom first. A part may import the parts of lower layers only; parts of one layer are siblings that
# do not import each other. Evaluation films its held-out sets with the training data's scene generator
# (eval.bundled), under sources and seeds that training never draws.
LAYERS = [
    {"environment", "geometry", "box_files", "images", "crop", "assets"},
    {"synthetic", "baselines"},
    {"model"},
    {"export"},      # graphs of the model; the tracker's ONNX/OpenVINO backends run them
    {"tracker"},
    {"data"},
    {"eval"},
    {"train"},
    {"benchmark"},
]
LAYER_OF = {part: index for index, parts in enumerate(LAYERS) for part in parts}


def part_of(module: str) -> str:
    """``dptracker_core.tracker.crop`` -> ``tracker``."""
    return module.split(".")[1]


def imported_modules(path: Path):
    """Absolute names of the dptracker_core modules that ``path`` imports (at any depth of the file)."""
    package = ".".join(path.relative_to(CORE.parent).with_suffix("").parts)
    if path.name != "__init__.py":
        package = package.rsplit(".", 1)[0]
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.rsplit(".", node.level - 1)[0] if node.level > 1 else package
                module = f"{base}.{node.module}" if node.module else base
            else:
                module = node.module
            yield module
            # `from package import module` imports that module too (a plain name is no module: no file)
            yield from (f"{module}.{alias.name}" for alias in node.names)


def test_every_part_has_a_layer():
    parts = {p.stem if p.is_file() else p.name for p in CORE.iterdir()
             if (p.suffix == ".py" and p.stem != "__init__") or (p / "__init__.py").is_file()}
    assert parts == set(LAYER_OF), f"parts without a layer: {parts - set(LAYER_OF)}; gone: {set(LAYER_OF) - parts}"


@pytest.mark.parametrize("path", sorted(CORE.rglob("*.py")), ids=lambda p: str(p.relative_to(CORE)))
def test_imports_point_down(path):
    if path.parent == CORE and path.stem == "__init__":
        return
    own = part_of(".".join(path.relative_to(CORE.parent).with_suffix("").parts))
    for module in imported_modules(path):
        if not module.startswith("dptracker_core.") or part_of(module) == own:
            continue
        assert LAYER_OF[part_of(module)] < LAYER_OF[own], f"{path.relative_to(CORE)} ({own}) imports {module}"


def module_file(module: str) -> Path | None:
    """The file of a dptracker_core or dptracker_ros module or package (its ``__init__``), or None for a
    name inside one."""
    base = CORE.parent.joinpath(*module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


@pytest.mark.parametrize("package", ["dptracker_core", "dptracker_ros"])
def test_no_import_circles_inside_the_package(package):
    """No chain of imports, at any depth of a file (lazy ones too), leads a module back to itself."""
    root = CORE.parent / package
    graph = {path: {target for module in imported_modules(path) if module.startswith(f"{package}.")
                    and (target := module_file(module)) is not None and target != path}
             for path in root.rglob("*.py")}
    # A package's __init__ re-exports its modules, so an edge into it reaches every module it imports;
    # a circle must be closed by a module that is not only re-exported.
    visiting, done, circles = [], set(), []

    def visit(path):
        if path in done:
            return
        if path in visiting:
            circle = visiting[visiting.index(path):] + [path]
            if not all(p.name == "__init__.py" for p in circle[:-1]):
                circles.append(" -> ".join(str(p.relative_to(root)) for p in circle))
            return
        visiting.append(path)
        for target in sorted(graph[path]):
            visit(target)
        visiting.pop()
        done.add(path)

    for path in sorted(graph):
        visit(path)
    assert not circles, "import circles:\n" + "\n".join(circles)


def test_core_has_no_ros_imports():
    for path in CORE.rglob("*.py"):
        roots = {module.split(".")[0] for module in imported_modules(path)}
        assert not roots & {"rclpy", "dptracker_interfaces", "dptracker_ros"}, path


def modules_after_import(statement: str) -> set[str]:
    code = f"import sys; {statement}; print('\\n'.join(sys.modules))"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True)
    return set(result.stdout.split())


def test_the_node_imports_neither_plotting_nor_training_data():
    modules = modules_after_import("import dptracker_ros.node")
    assert "matplotlib" not in modules
    assert not {m for m in modules if m.startswith(("dptracker_core.data", "dptracker_core.train",
                                                      "dptracker_core.eval", "dptracker_core.synthetic"))}


def test_the_console_loads_no_tracker():
    """The web console only relays messages: it starts in about a second and without torch's memory."""
    modules = modules_after_import("import dptracker_ros.console.main")
    assert not {m for m in modules if m == "torch" or m.startswith("dptracker_core.tracker")}


def test_the_demo_does_not_import_the_training_data_package():
    modules = modules_after_import("import dptracker_ros.demo.main")
    assert "dptracker_core.synthetic" in modules
    assert not {m for m in modules if m.startswith(("dptracker_core.data", "dptracker_core.train"))}


def test_readme_concept_table_names_files_that_exist(repo_root):
    """The README's "paper concept -> file" table matches the tree."""
    text = (repo_root / "README.md").read_text()
    table = text.split("| paper concept | file |", 1)[1].split("\n\n", 1)[0]
    paths = [p for row in table.splitlines()[2:] for p in re.findall(r"`([^`]+/[^`]*)`", row.split("|")[2])]
    assert len(paths) > 20
    missing = [p for p in paths if not (repo_root / p).exists()]
    assert not missing, f"README names files that do not exist: {missing}"
