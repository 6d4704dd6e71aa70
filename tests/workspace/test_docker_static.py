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
    "threadpoolctl": {"python3-threadpoolctl-pip"},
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
    """Every node the graph can start (mission_config.process_specs: what the launch files and
    the harness start), for each autopilot, planner, controller and option, is an existing
    console script of its package."""
    import dataclasses

    from sar_mission import mission_config

    workspace = packages()
    base = mission_config.load_mission(mission_config.default_mission_path())
    variants = [
        dataclasses.replace(base, autopilot=autopilot, planner=planner, controller=controller, live_view=True,
                            camera=dataclasses.replace(base.camera, images=True, detector=True))
        for autopilot in ("sim", "mavlink") for planner in ("hedac", "lawnmower") for controller in ("mpc", "simple")
    ]
    started = set()
    for config in variants:
        for spec in mission_config.process_specs(config):
            assert spec.executable in console_scripts(workspace[spec.package]), f"starts {spec.package}/{spec.executable}"
            started.add((spec.package, spec.executable))
    assert {("mission_recorder", "mcap_recorder"), ("terrain_server", "terrain_server"), ("sim_uav", "sim_uav"),
            ("mavlink_bridge", "mavlink_bridge"), ("yolo_detector", "yolo_detector")} <= started
    # and the launch files take their graph from there, not from a list of their own
    for name in ("search_mission.launch.py", "ground.launch.py", "onboard.launch.py"):
        text = (SRC / "sar_mission" / "launch" / name).read_text()
        assert "role_actions" in text or "role_launch_description" in text, name
