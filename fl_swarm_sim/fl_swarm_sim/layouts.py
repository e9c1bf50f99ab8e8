"""Arena layouts: YAML data files under ``fl_swarm_sim/layouts/``, loaded and validated here.

A layout is a list of rectangular arenas (rooms). Each arena has its own floor frame ``arena``:
origin at the inner lower-left corner, x along ``size[0]``, y along ``size[1]``, so a pose in
any arena lies in ``[0, width] x [0, depth]``. Perimeter walls are generated from the size; the
obstacles (boxes, interior walls) are listed explicitly. Robot ``i`` lives in arena
``i % len(arenas)``: with as many arenas as robots every robot has a room of its own (the
paper's training layout); with one arena all robots share it and can see and hit each other
(the evaluation layout).

The schema (all lengths in metres, angles in degrees)::

    name: train_4x4                      # shown in logs and pictures
    description: free text
    wall_thickness: 0.05                 # optional, perimeter walls
    obstacle_height: 0.3                 # optional, height of walls and boxes
    arenas:
      - name: room_a
        size: [4.0, 4.0]                 # inner width (x), depth (y)
        obstacles:
          - {center: [1.0, 2.5], size: [0.4, 0.4], yaw_deg: 0.0, label: box}

Every violation raises :class:`LayoutError` naming the file and the offending field.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import yaml

LAYOUT_DIR = "layouts"
"""Directory of the YAML layouts inside the ``fl_swarm_sim`` package (package data)."""
UNSEEN_LAYOUT = "eval_real_4x3"
"""The evaluation arena no robot trains in (the paper's 4 × 3 m real-robot arena)."""
DEFAULT_WALL_THICKNESS = 0.05
DEFAULT_OBSTACLE_HEIGHT = 0.3
_ARENA_KEYS = {"name", "size", "obstacles"}
_OBSTACLE_KEYS = {"center", "size", "yaw_deg", "label"}
_LAYOUT_KEYS = {"name", "description", "wall_thickness", "obstacle_height", "arenas"}


class LayoutError(ValueError):
    """A layout file is missing, malformed, or describes impossible geometry."""


@dataclass(frozen=True)
class Box:
    """A box obstacle in its arena's frame: centre [m], full size [m], yaw [rad]."""

    center: tuple[float, float]
    size: tuple[float, float]
    yaw: float = 0.0
    label: str = "box"

    def corners(self) -> npt.NDArray[np.float64]:
        """(4, 2) corners [m] in the arena frame, counter-clockwise."""
        hx, hy = self.size[0] / 2.0, self.size[1] / 2.0
        local = np.array([[-hx, -hy], [hx, -hy], [hx, hy], [-hx, hy]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s], [s, c]])
        corners: npt.NDArray[np.float64] = local @ rot.T + np.asarray(self.center)
        return corners

    def crosses(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """Whether the segment from ``a`` to ``b`` (arena frame [m]) touches the box: clipped
        against its two slabs in the box's own frame (Liang–Barsky)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)

        def local(p: tuple[float, float]) -> tuple[float, float]:
            dx, dy = p[0] - self.center[0], p[1] - self.center[1]
            return c * dx + s * dy, -s * dx + c * dy

        start, end = local(a), local(b)
        enter, leave = 0.0, 1.0
        for axis in (0, 1):
            half, origin = self.size[axis] / 2.0, start[axis]
            step = end[axis] - origin
            if abs(step) < 1e-12:  # parallel to this slab: inside it or never
                if abs(origin) > half:
                    return False
                continue
            t_a, t_b = (-half - origin) / step, (half - origin) / step
            enter, leave = max(enter, min(t_a, t_b)), min(leave, max(t_a, t_b))
            if enter > leave:
                return False
        return True


@dataclass(frozen=True)
class ArenaSpec:
    """One rectangular room: inner size [m], its obstacles, and its perimeter walls."""

    name: str
    size: tuple[float, float]
    obstacles: tuple[Box, ...]
    wall_thickness: float
    obstacle_height: float

    @property
    def walls(self) -> tuple[Box, ...]:
        """The four perimeter walls, outside the inner rectangle, overlapping at the corners."""
        w, d, t = self.size[0], self.size[1], self.wall_thickness
        return (
            Box((w / 2.0, -t / 2.0), (w + 2 * t, t), 0.0, "wall"),
            Box((w / 2.0, d + t / 2.0), (w + 2 * t, t), 0.0, "wall"),
            Box((-t / 2.0, d / 2.0), (t, d + 2 * t), 0.0, "wall"),
            Box((w + t / 2.0, d / 2.0), (t, d + 2 * t), 0.0, "wall"),
        )

    @property
    def inner_walls(self) -> tuple[Box, ...]:
        """The walls inside the room: its obstacles labelled ``wall``."""
        return tuple(o for o in self.obstacles if o.label == "wall")

    def wall_between(self, a: tuple[float, float], b: tuple[float, float]) -> bool:
        """Whether a wall inside the room crosses the straight line from ``a`` to ``b``: a
        route that needs a detour around it."""
        return any(wall.crosses(a, b) for wall in self.inner_walls)

    @property
    def solids(self) -> tuple[Box, ...]:
        """Walls and obstacles together: everything a robot can hit or the lidar can see."""
        return self.walls + self.obstacles


@dataclass(frozen=True)
class Layout:
    """A named set of arenas; robot ``i`` is placed in ``arenas[i % len(arenas)]``."""

    name: str
    description: str
    arenas: tuple[ArenaSpec, ...]

    def arena_of_robot(self, robot_id: int) -> int:
        """The index of the arena robot ``robot_id`` lives in."""
        return robot_id % len(self.arenas)


def available_layouts() -> list[str]:
    """Names of the layouts shipped with the package (file stems under ``layouts/``)."""
    root = resources.files("fl_swarm_sim") / LAYOUT_DIR
    return sorted(p.name[: -len(".yaml")] for p in root.iterdir() if p.name.endswith(".yaml"))


def load_layout(name_or_path: str | Path) -> Layout:
    """Load a packaged layout by name (``"train_4x4"``) or any YAML file by path."""
    text, source = _read_layout_text(name_or_path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise LayoutError(f"{source}: not valid YAML: {exc}") from exc
    return parse_layout(data, source)


def _read_layout_text(name_or_path: str | Path) -> tuple[str, str]:
    as_path = Path(name_or_path)
    if as_path.suffix in {".yaml", ".yml"} or as_path.is_absolute() or len(as_path.parts) > 1:
        if not as_path.is_file():
            raise LayoutError(f"layout file {as_path} does not exist")
        return as_path.read_text(encoding="utf-8"), str(as_path)
    resource = resources.files("fl_swarm_sim") / LAYOUT_DIR / f"{name_or_path}.yaml"
    if not resource.is_file():
        raise LayoutError(
            f"no packaged layout named {name_or_path!r}; available: {available_layouts()}"
        )
    return resource.read_text(encoding="utf-8"), f"layouts/{name_or_path}.yaml"


def parse_layout(data: Any, source: str = "<layout>") -> Layout:
    """Validate the parsed YAML ``data`` and build a :class:`Layout`."""
    if not isinstance(data, dict):
        raise LayoutError(f"{source}: the top level must be a mapping, got {type(data).__name__}")
    _reject_unknown(data, _LAYOUT_KEYS, source)
    name = _require_str(data, "name", source)
    description = str(data.get("description", ""))
    wall_t = _positive(
        data.get("wall_thickness", DEFAULT_WALL_THICKNESS), f"{source}: wall_thickness"
    )
    height = _positive(
        data.get("obstacle_height", DEFAULT_OBSTACLE_HEIGHT), f"{source}: obstacle_height"
    )
    raw_arenas = data.get("arenas")
    if not isinstance(raw_arenas, list) or not raw_arenas:
        raise LayoutError(f"{source}: 'arenas' must be a non-empty list")
    arenas = tuple(
        _parse_arena(a, f"{source}: arenas[{i}]", wall_t, height) for i, a in enumerate(raw_arenas)
    )
    names = [a.name for a in arenas]
    if len(set(names)) != len(names):
        raise LayoutError(f"{source}: arena names must be unique, got {names}")
    return Layout(name=name, description=description, arenas=arenas)


def _parse_arena(raw: Any, where: str, wall_t: float, height: float) -> ArenaSpec:
    if not isinstance(raw, dict):
        raise LayoutError(f"{where}: must be a mapping")
    _reject_unknown(raw, _ARENA_KEYS, where)
    name = _require_str(raw, "name", where)
    size = _pair(raw.get("size"), f"{where}.size", positive=True)
    raw_obstacles = raw.get("obstacles", [])
    if not isinstance(raw_obstacles, list):
        raise LayoutError(f"{where}.obstacles: must be a list")
    obstacles = []
    for j, ob in enumerate(raw_obstacles):
        box = _parse_box(ob, f"{where}.obstacles[{j}]")
        corners = box.corners()
        if (
            corners[:, 0].max() < 0.0
            or corners[:, 0].min() > size[0]
            or corners[:, 1].max() < 0.0
            or corners[:, 1].min() > size[1]
        ):
            raise LayoutError(
                f"{where}.obstacles[{j}]: box at {box.center} lies entirely outside the "
                f"{size[0]} x {size[1]} m arena"
            )
        obstacles.append(box)
    return ArenaSpec(name, size, tuple(obstacles), wall_t, height)


def _parse_box(raw: Any, where: str) -> Box:
    if not isinstance(raw, dict):
        raise LayoutError(f"{where}: must be a mapping with center and size")
    _reject_unknown(raw, _OBSTACLE_KEYS, where)
    center = _pair(raw.get("center"), f"{where}.center", positive=False)
    size = _pair(raw.get("size"), f"{where}.size", positive=True)
    yaw_deg = _number(raw.get("yaw_deg", 0.0), f"{where}.yaw_deg")
    label = str(raw.get("label", "box"))
    return Box(center, size, math.radians(yaw_deg), label)


def _reject_unknown(raw: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = set(raw) - allowed
    if unknown:
        raise LayoutError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {sorted(allowed)}")


def _require_str(raw: dict[str, Any], key: str, where: str) -> str:
    value = raw.get(key)
    if not isinstance(value, str) or not value:
        raise LayoutError(f"{where}: '{key}' must be a non-empty string")
    return value


def _number(value: Any, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise LayoutError(f"{where}: must be a finite number, got {value!r}")
    return float(value)


def _positive(value: Any, where: str) -> float:
    number = _number(value, where)
    if number <= 0.0:
        raise LayoutError(f"{where}: must be > 0, got {number}")
    return number


def _pair(value: Any, where: str, *, positive: bool) -> tuple[float, float]:
    if not isinstance(value, list | tuple) or len(value) != 2:
        raise LayoutError(f"{where}: must be a list of two numbers, got {value!r}")
    check = _positive if positive else _number
    return check(value[0], f"{where}[0]"), check(value[1], f"{where}[1]")
