from glob import glob

from setuptools import find_packages, setup

package_name = "yolo_detector"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*")),
        ("share/" + package_name + "/models", glob("models/*")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="UAV SAR maintainers",
    maintainer_email="maintainers@uav-sar.org",
    description="Tiled YOLO person detection on UAV images with DEM georeferencing.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "yolo_detector = yolo_detector.detector_node:main",
            "detect_photos = yolo_detector.offline:main",
            "evaluate_detector = yolo_detector.evaluate:main",
            "make_dataset = yolo_detector.dataset:main",
            "train_detector = yolo_detector.train:main",
            "quantize_detector = yolo_detector.quantize:main",
        ],
    },
)
