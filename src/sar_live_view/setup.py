from glob import glob

from setuptools import find_packages, setup

package_name = "sar_live_view"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="UAV SAR maintainers",
    maintainer_email="maintainers@uav-sar.org",
    description="Live view of a search: a Foxglove WebSocket server for every topic, standard visualisation topics (OccupancyGrid, MarkerArray, NavSatFix), and replay of recorded runs.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "live_view = sar_live_view.live_view_node:main",
            "viz_node = sar_live_view.viz_node:main",
            "replay = sar_live_view.replay_node:main",
        ],
    },
)
