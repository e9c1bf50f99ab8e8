"""The repository is a real ament_python package set: manifests, setup files, the colcon install.

The install checks run in a fresh ``bash`` that sources ``install/setup.bash``, as a ROS user
would, and resolve every node executable through the ament index the way ``ros2 run`` does.
"""

from __future__ import annotations

import ast
import configparser
import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest
from packaging.utils import canonicalize_name

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = [
    "fl_swarm_msgs_py",
    "fl_swarm_agent",
    "fl_swarm_aggregator",
    "fl_swarm_sim",
    "whycode_localiser",
    "fl_swarm_bringup",
]
# Import name -> the package.xml key that provides it (ROS package or rosdep key).
IMPORT_TO_DEPENDENCY = {
    "rclpy": "rclpy",
    "std_msgs": "std_msgs",
    "std_srvs": "std_srvs",
    "sensor_msgs": "sensor_msgs",
    "geometry_msgs": "geometry_msgs",
    "rosgraph_msgs": "rosgraph_msgs",
    "builtin_interfaces": "builtin_interfaces",
    "diagnostic_msgs": "diagnostic_msgs",
    "rcl_interfaces": "rcl_interfaces",
    "ament_index_python": "ament_index_python",
    "numpy": "python3-numpy",
    "torch": "python3-torch",
    "yaml": "python3-yaml",
    "cv2": "python3-opencv",
    "pybullet": "python3-pybullet-pip",
    "pybullet_data": "python3-pybullet-pip",
    "safetensors": "python3-safetensors",
    "matplotlib": "python3-matplotlib",
    "imageio": "python3-imageio",
    "PIL": "python3-pil",
    "tensorboard": "python3-tensorboard",
    "tqdm": "python3-tqdm",
    "gymnasium": "python3-gymnasium",
    "pettingzoo": "python3-pettingzoo",
    "mcap": "python3-mcap",
    "mcap_ros2": "python3-mcap-ros2-support",
    "rosbags": "python3-rosbags",
    "ray": "python3-ray",
    "launch": "launch",
    "launch_ros": "launch_ros",
    "setuptools": "python3-setuptools",
    **{name: name for name in PACKAGES},
}
# rosdep keys of ros/rosdistro's rosdep/python.yaml that resolve on Ubuntu 24.04 (noble), checked
# there by hand: apt packages, and pybullet through pip.
ROSDISTRO_KEYS = {
    "python3-numpy",
    "python3-yaml",
    "python3-opencv",
    "python3-matplotlib",
    "python3-imageio",
    "python3-pil",
    "python3-setuptools",
    "python3-pytest",
    "python3-hypothesis",
    "python3-pybullet-pip",
    "python3-tqdm",
}
# Keys with no rule that resolves on noble: the README's rosdep command skips them and pip
# installs the pinned distributions instead. (python3-pytorch-pip is end-of-life in rosdistro
# and installs torchvision too; there is no safetensors or tensorboard key.)
NO_ROSDEP_RULE = {
    "python3-torch": "torch",
    "python3-safetensors": "safetensors",
    "python3-tensorboard": "tensorboard",
    "python3-gymnasium": "gymnasium",
    "python3-pettingzoo": "pettingzoo",
    "python3-mcap": "mcap",
    "python3-mcap-ros2-support": "mcap-ros2-support",
    "python3-rosbags": "rosbags",
    "python3-ray": "ray",
}


OPTIONALLY_LOADED = {
    "torch": {"tqdm"},
    "fsspec": {"lz4", "backports-zstd", "zstandard"},
    "ray": {"psutil", "backports-zstd"},
}
"""Distributions a library imports when they happen to be installed and does without otherwise
(torch.hub shows downloads with tqdm if it is there; fsspec, which torch requires, registers the
compression codecs it finds, lz4 and zstd since mcap brought them; Ray uses psutil and zstd when
they are there): not a requirement of whoever imports it."""


def manifest(package: str) -> ET.Element:
    return ET.parse(ROOT / package / "package.xml").getroot()


def console_scripts(package: str) -> dict[str, str]:
    """``name -> module:function`` from the package's setup.py, read without running it."""
    tree = ast.parse((ROOT / package / "setup.py").read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.keyword) and node.arg == "entry_points":
            entry_points = ast.literal_eval(node.value)
            specs = entry_points.get("console_scripts", [])
            return dict((part.strip() for part in spec.split("=", 1)) for spec in specs)
    return {}


def imported_modules(package: str) -> set[str]:
    """Dotted names of the modules the package's code imports (``from a import b``: a, a.b)."""
    names: set[str] = set()
    for source in (ROOT / package / package).rglob("*.py"):
        for node in ast.walk(ast.parse(source.read_text())):
            if isinstance(node, ast.Import):
                names.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module)
                names.update(f"{node.module}.{alias.name}" for alias in node.names)
    return {name for name in names if name.split(".")[0] not in sys.stdlib_module_names}


def imported_top_level_names(package: str) -> set[str]:
    return {name.split(".")[0] for name in imported_modules(package)} - {"__future__"}


def declared_keys(package: str) -> set[str]:
    root = manifest(package)
    return {e.text or "" for tag in ("exec_depend", "test_depend") for e in root.iter(tag)}


# Imports each module in turn (``a.b`` only if it is a module, not a name in ``a``) and reports
# the distributions each one newly loaded, with every distribution's requirement closure.
PROBE = r"""
import importlib, importlib.metadata as md, importlib.util, json, sys
from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.utils import canonicalize_name
owners = {
    top: [canonicalize_name(d) for d in dists] for top, dists in md.packages_distributions().items()
}
def loaded():
    return {d for top in {n.split(".")[0] for n in list(sys.modules)} for d in owners.get(top, ())}
def closure(dist, seen):
    if dist in seen:
        return seen
    seen.add(dist)
    try:
        requires = md.requires(dist) or []
    except md.PackageNotFoundError:
        return seen
    for text in requires:
        req = Requirement(text)
        if req.marker is None or req.marker.evaluate({**default_environment(), "extra": ""}):
            closure(canonicalize_name(req.name), seen)
    return seen
report = {}
for module in json.loads(sys.argv[1]):
    parent, _, _ = module.rpartition(".")
    if parent:
        importlib.import_module(parent)
        if not hasattr(sys.modules[parent], "__path__") or importlib.util.find_spec(module) is None:
            continue  # a name defined in the parent, not a module
    before = loaded()
    importlib.import_module(module)
    new = sorted(loaded() - before)
    report[module] = {
        "owner": owners[module.split(".")[0]],
        "new": {d: sorted(closure(d, set())) for d in new},
    }
owned = {o for r in report.values() for o in r["owner"]}
report["_closures"] = {d: sorted(closure(d, set())) for d in owned}
print(json.dumps(report))
"""


@pytest.mark.parametrize("package", PACKAGES)
def test_manifest_is_format3_ament_python(package):
    root = manifest(package)
    assert root.get("format") == "3"
    assert root.findtext("name") == package
    assert root.findtext("export/build_type") == "ament_python"
    assert (ROOT / package / "resource" / package).is_file()
    assert (ROOT / package / package / "__init__.py").is_file()


@pytest.mark.parametrize("package", PACKAGES)
def test_manifest_exec_depends_on_everything_the_code_imports(package):
    declared = {element.text for element in manifest(package).iter("exec_depend")}
    imported = imported_top_level_names(package) - {package}
    unknown = sorted(name for name in imported if name not in IMPORT_TO_DEPENDENCY)
    assert not unknown, f"{package} imports {unknown}: map them in IMPORT_TO_DEPENDENCY"
    missing = sorted({IMPORT_TO_DEPENDENCY[name] for name in imported} - declared)
    assert not missing, f"{package}/package.xml lacks <exec_depend> for {missing}"


SIMULATOR_MAY_IMPORT = {
    # The arena and its sensors: numerics, physics, images, layouts.
    "numpy", "pybullet", "pybullet_data", "cv2", "yaml",
    # The wire's topic names and QoS, and the marker images the overhead camera renders.
    "fl_swarm_msgs_py", "whycode_localiser",
    # The sim node and the responder node.
    "rclpy", "builtin_interfaces", "geometry_msgs", "rcl_interfaces", "rosgraph_msgs",
    "sensor_msgs", "std_srvs", "std_msgs",
}  # fmt: skip
LEARNING = {"torch", "fl_swarm_agent", "fl_swarm_aggregator", "fl_swarm_bringup"}


def test_the_simulator_knows_nothing_of_learning():
    # The simulator is the arena and nothing else (gym-pybullet-drones' shape): no learning
    # library, no training server, no bring-up code, and a manifest that says exactly that.
    imported = imported_top_level_names("fl_swarm_sim") - {"fl_swarm_sim"}
    assert imported <= SIMULATOR_MAY_IMPORT, sorted(imported - SIMULATOR_MAY_IMPORT)
    declared = declared_keys("fl_swarm_sim")
    assert not declared & {IMPORT_TO_DEPENDENCY[name] for name in LEARNING}, sorted(declared)


@pytest.mark.parametrize("package", PACKAGES)
def test_submodules_that_need_another_distribution_are_declared(package):
    # torch.utils.tensorboard needs the tensorboard distribution, which torch does not require:
    # importing each module shows every distribution it pulls in beyond its owner's requirements.
    ros = {name for name, key in IMPORT_TO_DEPENDENCY.items() if not key.startswith("python3-")}
    modules = sorted(m for m in imported_modules(package) if m.split(".")[0] not in ros)
    result = subprocess.run(
        [sys.executable, "-c", PROBE, json.dumps(modules)],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    closures = report.pop("_closures")
    distributions = importlib.metadata.packages_distributions()  # a scan of every install
    key_of_dist = {
        canonicalize_name(dist): key
        for name, key in IMPORT_TO_DEPENDENCY.items()
        for dist in distributions.get(name, ())
    }
    declared = declared_keys(package)
    undeclared = {}
    for module, found in report.items():
        allowed = {d for owner in found["owner"] for d in closures[owner]}
        loaded = allowed | set(found["new"])
        allowed |= {d for dist in loaded for d in OPTIONALLY_LOADED.get(dist, ())}
        extra = {d for d in found["new"] if d not in allowed}
        # Only the roots need a key: what they require comes with them.
        roots = {d for d in extra if not any(e != d and d in found["new"][e] for e in extra)}
        needs = {key_of_dist.get(d, f"<no key for {d}>") for d in roots}
        if needs - declared:
            undeclared[module] = sorted(needs - declared)
    assert not undeclared, f"{package} imports modules needing undeclared keys: {undeclared}"


def test_every_rosdep_key_resolves_on_noble_or_is_skipped_as_the_readme_says():
    keys = set().union(*(declared_keys(package) for package in PACKAGES))
    system_keys = {key for key in keys if key.startswith("python3-")}
    assert system_keys <= ROSDISTRO_KEYS | NO_ROSDEP_RULE.keys(), system_keys - ROSDISTRO_KEYS
    readme = (ROOT / "README.md").read_text()
    skipped = {
        key
        for match in re.finditer(r'--skip-keys "([^"]*)"', readme)
        for key in match.group(1).split()
    }
    assert skipped == system_keys & NO_ROSDEP_RULE.keys()
    pins = dict(
        line.split("#")[0].strip().split("==")
        for line in (ROOT / "requirements.txt").read_text().splitlines()
        if "==" in line.split("#")[0]
    )
    for key in skipped:
        pinned = f"{NO_ROSDEP_RULE[key]}=={pins[NO_ROSDEP_RULE[key]]}"
        assert pinned in readme, f"README does not pip install {pinned}"


@pytest.mark.parametrize("package", PACKAGES)
def test_scripts_install_where_ros2_run_looks(package):
    config = configparser.ConfigParser()
    config.read(ROOT / package / "setup.cfg")
    assert config["develop"]["script_dir"] == f"$base/lib/{package}"
    assert config["install"]["install_scripts"] == f"$base/lib/{package}"


@pytest.mark.parametrize("package", PACKAGES)
def test_every_node_module_has_one_console_script_named_after_it(package):
    scripts = console_scripts(package)
    targets = {target.partition(":")[0]: name for name, target in scripts.items()}
    for module_file in sorted((ROOT / package / package).glob("*_node.py")):
        module = f"{package}.{module_file.stem}"
        assert module in targets, f"{module} has no console script in {package}/setup.py"
        assert targets[module] == module_file.stem, (
            f"{targets[module]} should be {module_file.stem}"
        )
    for target in scripts.values():
        module, _, function = target.partition(":")
        assert module.startswith(f"{package}."), target
        assert function == "main", target


def run_in_sourced_install(code: str) -> subprocess.CompletedProcess[str]:
    setup = ROOT / "install" / "setup.bash"
    assert setup.is_file(), "install/ is missing: run `make build` first"
    env = {k: v for k, v in os.environ.items() if k not in ("AMENT_PREFIX_PATH", "PYTHONPATH")}
    return subprocess.run(
        ["bash", "-c", f'source "{setup}" && exec "{sys.executable}" -c "$0"', code],
        capture_output=True,
        text=True,
        env=env,
        cwd="/",  # nothing from the source tree on sys.path: only the install is visible
        timeout=120,
    )


def test_every_executable_is_found_through_the_ament_index():
    expected = {package: console_scripts(package) for package in PACKAGES}
    code = f"""
import importlib, json, os
from ament_index_python.packages import get_packages_with_prefixes
from fl_swarm_msgs_py.executables import find_node_executable
expected = {json.dumps(expected)}
report = {{"packages": sorted(get_packages_with_prefixes()), "executables": {{}}, "files": {{}}}}
for package, scripts in expected.items():
    for name, target in scripts.items():
        path = find_node_executable(package, name)
        module, function = target.split(":")
        assert callable(getattr(importlib.import_module(module), function)), target
        report["executables"][f"{{package}}/{{name}}"] = str(path)
        report["files"][package] = sorted(os.listdir(path.parent))
print(json.dumps(report))
"""
    result = run_in_sourced_install(code)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert set(PACKAGES) <= set(report["packages"])
    for package, scripts in expected.items():
        for name in scripts:
            path = Path(report["executables"][f"{package}/{name}"])
            assert path == ROOT / "install" / package / "lib" / package / name
            assert path.read_text().startswith("#!"), f"{path} has no interpreter line"


def test_installed_share_holds_manifest_and_index_marker():
    for package in PACKAGES:
        prefix = ROOT / "install" / package
        assert (prefix / "share" / package / "package.xml").is_file()
        marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / package
        assert marker.is_file()


def test_a_missing_executable_is_reported_clearly():
    result = run_in_sourced_install(
        "from fl_swarm_msgs_py.executables import find_node_executable\n"
        "find_node_executable('fl_swarm_sim', 'no_such_node')"
    )
    assert result.returncode != 0
    assert "no executable 'no_such_node'" in result.stderr


@pytest.mark.slow
def test_the_same_tree_pip_installs(tmp_path):
    for package in PACKAGES:
        # Build from a copy: an in-tree build would leave build/ and *.egg-info in the sources.
        source = shutil.copytree(ROOT / package, tmp_path / "src" / package)
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "pip",
                "install",
                "--quiet",
                "--no-deps",
                "--no-build-isolation",
                "--target",
                str(tmp_path / package),
                str(source),
            ],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert result.returncode == 0, result.stderr
        assert (tmp_path / package / package / "__init__.py").is_file()
