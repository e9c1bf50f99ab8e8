"""ament_python build of fl_swarm_sim: colcon and pip both build this file."""

from setuptools import find_packages, setup

package_name = "fl_swarm_sim"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    # Data the code reads at run time travels inside the Python package.
    package_data={package_name: ["layouts/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="fl-swarm developers",
    maintainer_email="fl-swarm@example.org",
    description=(
        "pybullet stand-in for the fl-swarm arena: differential-drive robots, vectorised "
        "lidar, YAML layouts, the overhead camera, and the lockstep sim node; it knows "
        "nothing of learning."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            # One executable per node, named after its module.
            "sim_node = fl_swarm_sim.sim_node:main",
            "responder_node = fl_swarm_sim.responder_node:main",
        ],
    },
)
