from glob import glob

from setuptools import find_packages, setup

package_name = "sar_mission"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="UAV SAR maintainers",
    maintainer_email="maintainers@uav-sar.org",
    description="Scripted mission harness: starts every node in its own process from a parameters YAML, runs a scenario to its end condition, records it and writes the report.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "run_mission = sar_mission.harness:main",
            "mission_report = sar_mission.report:main",
            "component_container = sar_mission.component_container:main",
        ],
    },
)
