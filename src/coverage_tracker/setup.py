from glob import glob

from setuptools import find_packages, setup

package_name = "coverage_tracker"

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
    description="Probabilistic search model (camera footprint, terrain occlusion, GSD-dependent detection) and the coverage and eta bookkeeping node.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "coverage_node = coverage_tracker.coverage_node:main",
        ],
    },
)
