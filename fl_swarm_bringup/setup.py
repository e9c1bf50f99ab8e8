"""ament_python build of fl_swarm_bringup: colcon and pip both build this file."""

from glob import glob

from setuptools import find_packages, setup

package_name = "fl_swarm_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    # The experiment's recipes, the paper's reference numbers and the shipped policy are data
    # the code reads.
    package_data={package_name: ["experiment/*.yaml", "policies/*/*"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/launch", glob("launch/*.launch.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="fl-swarm developers",
    maintainer_email="fl-swarm@example.org",
    description=(
        "How fl-swarm is started: the fl-swarm CLI, the paper's experiment, launch files and "
        "bring-up profiles."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            # The swarm's command line (not a node): train, evaluate, compare, experiment.
            "fl-swarm = fl_swarm_bringup.cli:main",
            # Records a graph run's ROS traffic as MCAP (fl-swarm train --record).
            "recorder_node = fl_swarm_bringup.recorder_node:main",
        ],
    },
)
