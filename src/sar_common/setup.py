from setuptools import find_packages, setup

package_name = "sar_common"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["presets.yaml", "fastdds_profile.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="UAV SAR maintainers",
    maintainer_email="maintainers@uav-sar.org",
    description="Shared names, grids, presets, geodesy and node helpers of the UAV SAR stack.",
    license="Apache-2.0",
)
