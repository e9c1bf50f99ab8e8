"""ament_python build of whycode_localiser: colcon and pip both build this file."""

from glob import glob

from setuptools import find_packages, setup

package_name = "whycode_localiser"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    # Data the code reads at run time travels inside the Python package.
    package_data={package_name: ["*.yaml", "*.xml", "config/*.yaml", "layouts/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        # The Fast DDS camera-frame profile is package data too (frame_transport finds it).
        (
            "share/" + package_name + "/config",
            [*glob("config/*.yaml"), *glob(package_name + "/*.xml")],
        ),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="fl-swarm developers",
    maintainer_email="fl-swarm@example.org",
    description=(
        "WhyCode-compatible circular marker generator, detector and localiser node that "
        "publishes robot poses in the arena frame from an overhead camera."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            # One executable per node, named after its module.
            "localiser_node = whycode_localiser.localiser_node:main",
            "generate_markers = whycode_localiser.generate_markers:main",
        ],
    },
)
