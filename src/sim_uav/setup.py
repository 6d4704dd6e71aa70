from glob import glob

from setuptools import find_packages, setup

package_name = "sim_uav"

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
    description="Simulated multirotors (Table 2 kinematics) in lockstep simulated time, with camera capture events, odometry and TF.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim_uav = sim_uav.sim_uav_node:main",
            "mavlink_vehicle_sim = sim_uav.px4_sim:main",
        ],
    },
)
