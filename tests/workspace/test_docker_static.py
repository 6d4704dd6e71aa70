"""What can be checked of docker/Dockerfile and the packages' metadata without a Docker engine.

- every file the Dockerfile copies exists, and the packages it builds are the workspace's;
- every dependency key in every package.xml resolves: a workspace package, a ROS 2 Jazzy
  package, a standard rosdistro key, or a key of docker/rosdep.yaml (pinned like
  requirements.txt);
- every third-party module a package imports is declared in its package.xml;
- every console script (what `ros2 run` and the Dockerfile call) imports and is callable.
"""
from __future__ import annotations

import ast
import importlib
import re
import shlex
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[2]
SRC = ROOT / "src"
DOCKERFILE = ROOT / "docker" / "Dockerfile"
ROSDEP_FILE = ROOT / "docker" / "rosdep.yaml"

# Packages of a ROS 2 Jazzy install (ros-jazzy-*) the stack depends on.
ROS_PACKAGES = {
    "ament_cmake", "ament_index_python", "builtin_interfaces", "diagnostic_msgs", "geometry_msgs",
    "launch", "launch_ros", "nav_msgs", "rclpy", "rosgraph_msgs", "rosidl_default_generators",
    "rosidl_default_runtime", "sensor_msgs", "std_msgs", "std_srvs", "tf2_msgs", "rcl_interfaces", "cv_bridge",
    "visualization_msgs",
}
# Keys of rosdistro's rosdep/python.yaml that the stack relies on.
STANDARD_KEYS = {
    "python3-numpy", "python3-scipy", "python3-yaml", "python3-matplotlib", "python3-pytest",
    "python3-shapely", "python3-pyproj", "python3-opencv", "python3-serial", "python3-pil", "python3-tqdm",
}
# Third-party import name -> the rosdep keys that provide it.
IMPORT_KEYS = {
    "numpy": {"python3-numpy"}, "scipy": {"python3-scipy"}, "yaml": {"python3-yaml"},
    "matplotlib": {"python3-matplotlib"}, "shapely": {"python3-shapely"}, "pyproj": {"python3-pyproj"},
    "cv2": {"python3-opencv", "python3-opencv-headless-pip"}, "casadi": {"python3-casadi-pip"},
    "rasterio": {"python3-rasterio-pip"}, "pymap3d": {"python3-pymap3d-pip"}, "mcap": {"python3-mcap-pip"},
    "foxglove": {"python3-foxglove-sdk-pip"},
    "mcap_ros2": {"python3-mcap-ros2-support-pip"}, "rosbags": {"python3-rosbags-pip"},
    "pymavlink": {"python3-pymavlink-pip"}, "ultralytics": {"python3-ultralytics-pip"},
    "onnxruntime": {"python3-onnxruntime-pip"}, "onnx": {"python3-onnx-pip"}, "zstandard": {"python3-zstandard-pip"},
    "PIL": {"python3-pil"}, "serial": {"python3-serial"}, "torch": {"python3-ultralytics-pip", "python3-torch-pip"},
    "piexif": {"python3-piexif-pip"}, "mavsdk": {"python3-mavsdk-pip"}, "tqdm": {"python3-tqdm"},
    "rclpy": {"rclpy"}, "launch": {"launch"}, "launch_ros": {"launch_ros"},
    "ament_index_python": {"ament_index_python", "rclpy"},
}
STDLIB = set(sys.stdlib_module_names) | {"setuptools"}


def packages() -> dict[str, Path]:
    found = {}
    for xml in sorted(SRC.glob("*/package.xml")):
        found[ET.parse(xml).getroot().findtext("name")] = xml.parent
    return found


def dependency_keys(package_dir: Path) -> set[str]:
    root = ET.parse(package_dir / "package.xml").getroot()
    tags = ("depend", "exec_depend", "build_depend", "buildtool_depend", "test_depend", "build_export_depend")
    return {element.text.strip() for tag in tags for element in root.findall(tag)}


def rosdep_definitions() -> dict:
    with open(ROSDEP_FILE, encoding="utf-8") as handle:
        return yaml.safe_load(handle)


def test_dockerfile_copies_existing_paths_and_builds_the_workspace() -> None:
    text = DOCKERFILE.read_text()
    assert re.search(r"^FROM ros:jazzy\b", text, re.M), "the image must build on the official ros:jazzy"
    for line in re.findall(r"^COPY\s+(.+)$", text, re.M):
        *sources, _ = shlex.split(line)
        for source in sources:
            assert (ROOT / source).exists(), f"Dockerfile copies {source}, which does not exist"
    assert "rosdep install" in text and "colcon build" in text
    assert (ROOT / "ros2_ws" / "src").resolve() == SRC.resolve(), "ros2_ws/src must be the src/ folder"
    assert "--base-paths src" in text, "the image must build the workspace packages only (not ros2_ws/vendor)"
    assert packages(), "no packages found under src/"


def test_dockerfile_entry_point_and_command_exist() -> None:
    text = DOCKERFILE.read_text()
    entrypoint = re.search(r'^ENTRYPOINT \["([^"]+)"\]', text, re.M).group(1)
    copied = {shlex.split(l)[-1]: shlex.split(l)[0] for l in re.findall(r"^COPY\s+(.+)$", text, re.M)}
    assert entrypoint in copied and (ROOT / copied[entrypoint]).exists()
    command = re.search(r"^CMD \[(.+)\]$", text, re.M).group(1)
    words = [w.strip().strip('"') for w in command.split(",")]
    assert words[:2] == ["ros2", "run"], "the default command is a ros2 run"
    package, executable = words[2], words[3]
    assert executable in console_scripts(packages()[package]), f"{package} has no executable {executable}"


def test_every_rosdep_key_resolves() -> None:
    workspace = set(packages())
    custom = rosdep_definitions()
    requirements = (ROOT / "requirements.txt").read_text() + (ROOT / "requirements-nodeps.txt").read_text()
    for key, definition in custom.items():
        pip = definition["ubuntu"]["pip"]["packages"]
        for requirement in pip:
            assert requirement in requirements, f"{key}: {requirement} is not pinned like requirements.txt"
    for name, package_dir in packages().items():
        for key in dependency_keys(package_dir):
            assert key in workspace | ROS_PACKAGES | STANDARD_KEYS | set(custom), (
                f"{name}/package.xml depends on '{key}', which neither the workspace, ROS 2 Jazzy, "
                f"rosdistro's standard keys nor docker/rosdep.yaml define"
            )


def _third_party_imports(package_dir: Path) -> set[str]:
    modules: set[str] = set()
    for path in package_dir.rglob("*.py"):
        if path.name == "setup.py":
            continue
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                modules |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                modules.add(node.module.split(".")[0])
    return modules - STDLIB


def test_every_import_is_declared() -> None:
    workspace = packages()
    message_packages = ROS_PACKAGES | set(workspace)
    for name, package_dir in workspace.items():
        declared = dependency_keys(package_dir)
        for module in sorted(_third_party_imports(package_dir)):
            if module == name or module in ("backports",):
                continue
            if module in message_packages:
                assert module in declared or module in ("ament_index_python", "rcl_interfaces"), (
                    f"{name} imports {module} but its package.xml does not declare it")
                continue
            assert module in IMPORT_KEYS, f"{name} imports {module}: add its rosdep key to this test and package.xml"
            assert IMPORT_KEYS[module] & declared, (
                f"{name} imports {module} but declares none of {sorted(IMPORT_KEYS[module])}")


def console_scripts(package_dir: Path) -> dict[str, str]:
    tree = ast.parse((package_dir / "setup.py").read_text())
    scripts: dict[str, str] = {}
    for node in ast.walk(tree):
        if isinstance(node, ast.Constant) and isinstance(node.value, str) and re.match(r"^\w+ = [\w.]+:\w+$", node.value):
            executable, target = (part.strip() for part in node.value.split("="))
            scripts[executable] = target
    return scripts


@pytest.mark.parametrize("package", sorted(n for n, d in packages().items() if (d / "setup.py").exists()))
def test_console_scripts_import(package: str) -> None:
    package_dir = packages()[package]
    assert (package_dir / "setup.cfg").read_text().count(f"$base/lib/{package}") == 2, (
        "console scripts must install under lib/<package>/ for ros2 run")
    for executable, target in console_scripts(package_dir).items():
        module_name, function = target.split(":")
        module = importlib.import_module(module_name)
        assert callable(getattr(module, function, None)), f"{package}: {executable} -> {target} is not callable"


def test_launch_file_starts_existing_executables() -> None:
    """The ros2 launch file (runnable only in a real ROS install) names existing executables."""
    launch = SRC / "sar_mission" / "launch" / "search_mission.launch.py"
    tree = ast.parse(launch.read_text(), str(launch))
    nodes = []
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, "id", "") == "Node":
            kwargs = {k.arg: k.value for k in call.keywords}
            if isinstance(kwargs.get("package"), ast.Constant) and isinstance(kwargs.get("executable"), ast.Constant):
                nodes.append((kwargs["package"].value, kwargs["executable"].value))
    assert len(nodes) >= 4, "expected the recorder, terrain, coverage and simulator nodes"
    workspace = packages()
    for package, executable in nodes:
        assert executable in console_scripts(workspace[package]), f"launch file starts {package}/{executable}"
    from sar_mission import mission_config

    for function in ("planner_executable", "controller_executable"):
        config = mission_config.load_mission(mission_config.default_mission_path())
        package, executable = getattr(mission_config, function)(config)
        assert executable in console_scripts(workspace[package])
