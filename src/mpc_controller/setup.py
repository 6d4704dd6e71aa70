from glob import glob

from setuptools import find_packages, setup

package_name = "mpc_controller"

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
    description="Terrain-aware MPC (casadi) choosing speed and climb along the planner's route, a fixed-height simple controller, and the setpoint safety guard.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "mpc_controller = mpc_controller.mpc_controller_node:main",
            "simple_controller = mpc_controller.simple_controller_node:main",
        ],
    },
)
