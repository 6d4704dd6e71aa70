from glob import glob

from setuptools import find_packages, setup

package_name = "mission_recorder"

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
    description="Records every topic of a run to a ROS 2 MCAP file (raw CDR, ros2msg schemas, zstd chunks, periodic flush) and recovers files left by a crashed recording.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "mcap_recorder = mission_recorder.recorder_node:main",
            "mcap_recover = mission_recorder.recover:main",
        ],
    },
)
