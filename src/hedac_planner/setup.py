from glob import glob

from setuptools import find_packages, setup

package_name = "hedac_planner"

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
    description="HEDAC potential field planner (alpha laplace u = beta u - m, Neumann boundary) and a boustrophedon lawnmower baseline.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "hedac_planner = hedac_planner.hedac_planner_node:main",
            "lawnmower_planner = hedac_planner.lawnmower_planner_node:main",
        ],
    },
)
