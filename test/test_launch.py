"""launch/dptracker.launch.py: parses, and names only what exists (launch_ros has no wheel here)."""
import ast
import re

import yaml

from dptracker_ros.parameters import PARAMETER_DEFAULTS


def launch_tree(repo_root):
    return ast.parse((repo_root / "launch" / "dptracker.launch.py").read_text())


def node_call(tree, name="dptracker"):
    calls = [{k.arg: k.value for k in n.keywords} for n in ast.walk(tree)
             if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "Node"]
    named = [keywords for keywords in calls if ast.literal_eval(keywords["name"]) == name]
    assert len(named) == 1
    return named[0]


def test_launch_sets_only_declared_parameters(repo_root):
    keywords = node_call(launch_tree(repo_root))
    overrides = [d for d in keywords["parameters"].elts if isinstance(d, ast.Dict)]
    names = {ast.literal_eval(k) for d in overrides for k in d.keys}
    assert names and names <= set(PARAMETER_DEFAULTS)
    config = yaml.safe_load((repo_root / "config" / "dptracker.yaml").read_text())
    assert names <= set(config["dptracker"]["ros__parameters"])


def test_launch_names_the_node_and_an_installed_executable(repo_root):
    keywords = node_call(launch_tree(repo_root))
    assert ast.literal_eval(keywords["name"]) == "dptracker"
    assert ast.literal_eval(keywords["package"]) == "dptracker_ros"
    scripts = re.findall(r"'([\w-]+) = ([\w.]+):main'", (repo_root / "setup.py").read_text())
    assert (ast.literal_eval(keywords["executable"]), "dptracker_ros.node") in scripts
    remapped = {ast.literal_eval(pair.elts[0]) for pair in keywords["remappings"].elts}
    assert remapped == {"image", "camera_info"}   # image/compressed follows the image inside the node


def test_launch_arguments_cover_namespace_and_autostart(repo_root):
    tree = launch_tree(repo_root)
    declared = {ast.literal_eval(n.args[0]) for n in ast.walk(tree)
                if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "DeclareLaunchArgument"}
    used = {ast.literal_eval(n.args[0]) for n in ast.walk(tree)
            if isinstance(n, ast.Call) and getattr(n.func, "id", None) == "LaunchConfiguration"}
    assert used == declared and {"namespace", "autostart", "image"} <= declared
    keywords = node_call(tree)
    assert ast.literal_eval(keywords["namespace"].args[0]) == "namespace"


def test_launch_starts_the_console_only_on_request(repo_root):
    tree = launch_tree(repo_root)
    keywords = node_call(tree, "dptracker_console")
    scripts = re.findall(r"'([\w-]+) = ([\w.]+):main'", (repo_root / "setup.py").read_text())
    assert (ast.literal_eval(keywords["executable"]), "dptracker_ros.console.main") in scripts
    condition = keywords["condition"]
    assert condition.func.id == "IfCondition" and ast.literal_eval(condition.args[0].args[0]) == "console"
    declared = [n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, "id", None) == "DeclareLaunchArgument" and ast.literal_eval(n.args[0]) == "console"]
    assert [ast.literal_eval(k.value) for k in declared[0].keywords if k.arg == "default_value"] == ["false"]


def test_launch_defines_generate_launch_description(repo_root):
    functions = {n.name for n in launch_tree(repo_root).body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in functions


def test_config_yaml_holds_every_parameter_with_its_default(repo_root):
    config = yaml.safe_load((repo_root / "config" / "dptracker.yaml").read_text())
    assert config["dptracker"]["ros__parameters"] == PARAMETER_DEFAULTS
