"""package.xml names one rosdep key per third-party import of the installed code, and no other."""
import ast
import sys

from catkin_pkg.package import parse_package

# Import name -> rosdep key (ROS packages by name; rosdistro's python.yaml for the rest).
ROSDEP_KEYS = {
    "rclpy": "rclpy", "rcl_interfaces": "rcl_interfaces", "lifecycle_msgs": "lifecycle_msgs",
    "sensor_msgs": "sensor_msgs", "std_msgs": "std_msgs", "std_srvs": "std_srvs",
    "diagnostic_msgs": "diagnostic_msgs", "dptracker_interfaces": "dptracker_interfaces",
    "ament_index_python": "ament_index_python", "launch": "launch", "launch_ros": "launch_ros",
    "numpy": "python3-numpy", "cv2": "python3-opencv", "PIL": "python3-pil", "torch": "python3-torch",
    "yaml": "python3-yaml", "matplotlib": "python3-matplotlib", "tqdm": "python3-tqdm",
    "rosbags": "python3-rosbags-pip", "onnxruntime": "python3-onnxruntime-pip", "aiohttp": "python3-aiohttp",
    "builtin_interfaces": "builtin_interfaces", "geometry_msgs": "geometry_msgs",
    "visualization_msgs": "visualization_msgs",
}
# Optional inference backends: imported only inside the functions that use them.
OPTIONAL = {"onnxruntime", "openvino", "nncf", "onnx", "onnx_ir", "onnxscript"}
NO_ROSDEP_KEY = {"openvino", "nncf", "onnx", "onnx_ir", "onnxscript"}   # pip install openvino nncf onnxscript (README)
OWN = {"dptracker_core", "dptracker_ros"}


def third_party_imports(repo_root):
    """{top-level module: {(file, at module level)}} over every installed Python file."""
    files = [*repo_root.glob("dptracker_core/**/*.py"), *repo_root.glob("dptracker_ros/**/*.py"),
             *repo_root.glob("launch/*.py")]
    found = {}
    for path in files:
        tree = ast.parse(path.read_text())
        top_level = {id(node) for node in tree.body}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0:
                names = [node.module]
            else:
                continue
            for name in names:
                module = name.split(".")[0]
                if module not in sys.stdlib_module_names and module not in OWN:
                    found.setdefault(module, set()).add((path.relative_to(repo_root).as_posix(),
                                                         id(node) in top_level))
    return found


def exec_depends(repo_root):
    package = parse_package(repo_root / "package.xml")
    package.evaluate_conditions({})   # no DPTRACKER_BACKENDS: the required set
    required = {d.name for d in package.exec_depends if d.evaluated_condition}
    package.evaluate_conditions({"DPTRACKER_BACKENDS": "all"})
    return required, {d.name for d in package.exec_depends if d.evaluated_condition}


def test_every_import_has_a_key_and_every_key_an_import(repo_root):
    imports = third_party_imports(repo_root)
    unknown = sorted(set(imports) - set(ROSDEP_KEYS) - NO_ROSDEP_KEY)
    assert not unknown, f"imports without a rosdep key (add one to package.xml and ROSDEP_KEYS): " \
                        f"{ {m: sorted(f for f, _ in imports[m]) for m in unknown} }"
    required, with_backends = exec_depends(repo_root)
    needed = {ROSDEP_KEYS[m] for m in imports if m not in OPTIONAL | NO_ROSDEP_KEY}
    optional = {ROSDEP_KEYS[m] for m in imports if m in OPTIONAL and m not in NO_ROSDEP_KEY}
    assert required == needed, (f"missing: {sorted(needed - required)}; "
                                f"no import needs: {sorted(required - needed)}")
    assert with_backends - required == optional


def test_optional_backends_are_imported_only_where_used(repo_root):
    for module, places in third_party_imports(repo_root).items():
        if module in OPTIONAL:
            assert not [f for f, top in places if top], f"{module} imported at module level in {places}"
