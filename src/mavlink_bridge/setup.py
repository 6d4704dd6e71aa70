from glob import glob

from setuptools import find_packages, setup

package_name = "mavlink_bridge"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml", "README.md"]),
        ("share/" + package_name + "/config", glob("config/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="UAV SAR maintainers",
    maintainer_email="maintainers@uav-sar.org",
    description="MAVLink bridge to PX4 / ArduPilot autopilots.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "mavlink_bridge = mavlink_bridge.bridge_node:main",
        ],
    },
)
