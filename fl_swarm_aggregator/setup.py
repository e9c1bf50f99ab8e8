"""ament_python build of fl_swarm_aggregator: colcon and pip both build this file."""

from glob import glob

from setuptools import find_packages, setup

package_name = "fl_swarm_aggregator"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    # Data the code reads at run time travels inside the Python package.
    package_data={package_name: ["*.yaml", "config/*.yaml", "layouts/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="fl-swarm developers",
    maintainer_email="fl-swarm@example.org",
    description=(
        "Server side of fl-swarm: weight averaging (FedAvg and soft update), shared "
        "memory and shared network, communication budget, and the aggregator node."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            # One executable per node, named after its module.
            "aggregator_node = fl_swarm_aggregator.aggregator_node:main",
        ],
    },
)
