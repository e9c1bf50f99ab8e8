"""Runs recorded as MCAP in the ROS 2 message encoding: what Foxglove opens, and what
``ros2 bag play`` replays on an apt-installed ROS (the rosbag2 MCAP storage plugin).

A recording of an in-process run (``fl-swarm evaluate RUN --record``) holds, on simulated time:

==========================  =================================  ============================
topic                       type                               when
==========================  =================================  ============================
``/robot_<i>/scan``         sensor_msgs/LaserScan              every step
``/robot_<i>/pose``         geometry_msgs/PoseStamped          every step
``/robot_<i>/cmd_vel``      geometry_msgs/Twist                every command
``/robot_<i>/goal``         geometry_msgs/PoseStamped          whenever the goal changes
``/tf``                     tf2_msgs/TFMessage                 every step: arena → robot
``/tf_static``              tf2_msgs/TFMessage                 once: world → arenas, lidars
``/arena/markers``          visualization_msgs/MarkerArray     walls and boxes once, goals
                                                               whenever they change
``/fl_swarm/episodes``      std_msgs/String (JSON)             an episode starts or ends
``/clock``                  rosgraph_msgs/Clock                every step
==========================  =================================  ============================

Frames: ``world`` holds the layout's arenas side by side (as the trajectory pictures draw them);
an arena's frame is ``arena`` when the layout has one, else ``arena_<k>``; robot ``i`` drives
``robot_<i>/base_link`` with its lidar at ``robot_<i>/base_scan``. A pose message keeps the
frame the robot sees (its own arena's). The file's ``fl_swarm`` metadata record says what was
recorded (layout, robots, radii, episode set, mode), so :func:`read_recording` can draw it again.

Messages are built and serialised with rosbags' Jazzy type store (the very CDR rclpy writes:
the tests deserialise them with rclpy) into an ``mcap`` container: nothing here needs rclpy.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
from mcap_ros2.decoder import DecoderFactory
from numpy.typing import NDArray
from rosbags.typesys import Stores, get_typestore

from fl_swarm_agent.run_log import EpisodeRecord
from fl_swarm_bringup.render import EpisodeRecorder
from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.planar import quaternion_to_yaw, yaw_to_quaternion
from fl_swarm_sim.arena import Arena, ArenaConfig, Observation
from fl_swarm_sim.layouts import Layout, load_layout

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
METADATA_NAME = "fl_swarm"
MCAP_MAGIC = b"\x89MCAP0\r\n"
ARENA_MARKERS = "/arena/markers"
EPISODE_EVENTS = "/fl_swarm/episodes"
TF_STATIC = "/tf_static"
WORLD_FRAME = "world"
ARENA_GAP = 1.0
"""Metres between arenas laid side by side in ``world`` (for viewing only)."""

_STORE = get_typestore(Stores.ROS2_JAZZY)
_T = _STORE.types


class RecordingError(RuntimeError):
    """A recording that cannot be read as a whole (truncated, not MCAP, not ours)."""


def arena_frame(layout: Layout, arena: int) -> str:
    return topics.ARENA_FRAME if len(layout.arenas) == 1 else f"{topics.ARENA_FRAME}_{arena}"


def base_frame(robot: int) -> str:
    return f"{topics.robot_namespace(robot).lstrip('/')}/base_link"


def scan_frame(robot: int) -> str:
    return f"{topics.robot_namespace(robot).lstrip('/')}/base_scan"


def arena_offsets(layout: Layout) -> list[tuple[float, float]]:
    """Where each arena's origin lies in ``world``: two per row, rows downwards (the
    trajectory pictures' panels)."""
    width = max(a.size[0] for a in layout.arenas) + 2 * ARENA_GAP
    depth = max(a.size[1] for a in layout.arenas) + 2 * ARENA_GAP
    return [(float((k % 2) * width), float(-(k // 2) * depth)) for k in range(len(layout.arenas))]


# -- messages ----------------------------------------------------------------------------------


def _time(ns: int) -> Any:
    return _T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def _header(ns: int, frame: str) -> Any:
    return _T["std_msgs/msg/Header"](stamp=_time(ns), frame_id=frame)


def _quaternion(yaw: float) -> Any:
    x, y, z, w = yaw_to_quaternion(yaw)
    return _T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)


def _pose(x: float, y: float, z: float, yaw: float) -> Any:
    point = _T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z))
    return _T["geometry_msgs/msg/Pose"](position=point, orientation=_quaternion(float(yaw)))


def _vector(x: float, y: float, z: float) -> Any:
    return _T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _transform(ns: int, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
    transform = _T["geometry_msgs/msg/Transform"](
        translation=_vector(x, y, 0.0), rotation=_quaternion(yaw)
    )
    return _T["geometry_msgs/msg/TransformStamped"](
        header=_header(ns, parent), child_frame_id=child, transform=transform
    )


def _tf(transforms: list[Any]) -> Any:
    return _T["tf2_msgs/msg/TFMessage"](transforms=transforms)


_COLOURS = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16))
GREY = (0.55, 0.55, 0.55, 1.0)
CUBE, CYLINDER = 1, 3  # visualization_msgs/Marker types


def _marker(
    ns: int,
    frame: str,
    space: str,
    ident: int,
    kind: int,
    pose: Any,
    scale: Any,
    colour: tuple[float, float, float, float],
) -> Any:
    empty = np.zeros(0, dtype=np.uint8)
    return _T["visualization_msgs/msg/Marker"](
        header=_header(ns, frame),
        ns=space,
        id=ident,
        type=kind,
        action=0,  # ADD (re-adding an id replaces the marker)
        pose=pose,
        scale=scale,
        color=_T["std_msgs/msg/ColorRGBA"](*colour),
        lifetime=_T["builtin_interfaces/msg/Duration"](sec=0, nanosec=0),  # forever
        frame_locked=False,
        points=[],
        colors=[],
        texture_resource="",
        texture=_T["sensor_msgs/msg/CompressedImage"](
            header=_header(ns, frame), format="", data=empty
        ),
        uv_coordinates=[],
        text="",
        mesh_resource="",
        mesh_file=_T["visualization_msgs/msg/MeshFile"](filename="", data=empty),
        mesh_use_embedded_materials=False,
    )


# -- writing -----------------------------------------------------------------------------------


class _McapFile:
    """An MCAP file of ROS 2 messages: one schema per type, one channel per topic."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._stream: IO[bytes] = path.open("wb")
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD)
        self._writer.start(profile=PROFILE, library="fl-swarm")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._sequence = 0

    def write(self, topic: str, message: Any, ns: int) -> None:
        typename = message.__msgtype__
        self.write_raw(topic, typename, bytes(_STORE.serialize_cdr(message, typename)), ns)

    def write_raw(self, topic: str, typename: str, data: bytes, ns: int) -> None:
        """A message already serialised (CDR with its encapsulation header, as rclpy's raw
        subscriptions give it) of type ``typename`` (``sensor_msgs/msg/LaserScan``)."""
        channel = self._channels.get(topic)
        if channel is None:
            schema = self._schemas.get(typename)
            if schema is None:
                text, _ = _STORE.generate_msgdef(typename, ros_version=2)
                schema = self._schemas[typename] = self._writer.register_schema(
                    name=typename, encoding=SCHEMA_ENCODING, data=text.encode()
                )
            channel = self._channels[topic] = self._writer.register_channel(
                topic=topic, message_encoding=MESSAGE_ENCODING, schema_id=schema
            )
        self._sequence += 1
        self._writer.add_message(
            channel, log_time=ns, data=data, publish_time=ns, sequence=self._sequence
        )

    def metadata(self, name: str, data: Mapping[str, str]) -> None:
        self._writer.add_metadata(name, dict(data))

    def close(self) -> None:
        self._writer.finish()  # type: ignore[no-untyped-call]
        self._stream.close()


def arena_metadata(layout: Layout, config: ArenaConfig) -> dict[str, str]:
    """What a reader needs to draw a recording again (:func:`first_frame`): the layout and the
    robots' and goals' sizes, from the simulator's configuration."""
    return {
        "layout": layout.name,
        "robot_radius": repr(config.robot_radius),
        "goal_radius": repr(config.goal_radius),
        "lidar_offset": json.dumps([config.lidar.offset[0], config.lidar.offset[1]]),
        "control_period": repr(config.control_period),
    }


def _write_arenas(file: _McapFile, layout: Layout, ns: int) -> None:
    """The layout's arenas in ``world`` and their walls and boxes, once."""
    frames = [
        _transform(ns, WORLD_FRAME, arena_frame(layout, k), x, y, 0.0)
        for k, (x, y) in enumerate(arena_offsets(layout))
    ]
    file.write(TF_STATIC, _tf(frames), ns)
    markers = []
    for k, spec in enumerate(layout.arenas):
        height = spec.obstacle_height
        for n, box in enumerate(spec.solids):
            pose = _pose(box.center[0], box.center[1], height / 2.0, box.yaw)
            scale = _vector(box.size[0], box.size[1], height)
            frame = arena_frame(layout, k)
            markers.append(_marker(ns, frame, f"arena_{k}", n, CUBE, pose, scale, GREY))
    file.write(ARENA_MARKERS, _T["visualization_msgs/msg/MarkerArray"](markers=markers), ns)


@dataclass
class _World:
    """One world of the recording: its robots' ids, their arenas, where its clock starts, and
    the goals and episodes last recorded."""

    robots: tuple[int, ...]
    arenas: tuple[int, ...]
    offset_ns: int
    goals: NDArray[np.float64] | None = None
    episodes: NDArray[np.int64] | None = None


class EvaluationRecorder:
    """Records in-process worlds into one MCAP file, one world after another (``solo``
    evaluates each robot alone). Call :meth:`begin` per world, feed it the world's
    observations, commands and finished episodes, then :meth:`close`."""

    def __init__(
        self,
        path: Path,
        layout: Layout,
        metadata: Mapping[str, Any] | None = None,
        *,
        max_episodes: int | None = None,
    ) -> None:
        """``max_episodes``: record each robot's first so many episodes only (None: all)."""
        if max_episodes is not None and max_episodes < 1:
            raise ValueError(f"max_episodes must be >= 1, got {max_episodes}")
        self.path = path
        self.layout = layout
        self.max_episodes = max_episodes
        self.metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self._file: _McapFile | None = None
        self._world: _World | None = None
        self._robots_seen: set[int] = set()
        self._last_ns = -1

    def begin(self, arena: Arena, robots: Sequence[int]) -> None:
        """A new world whose local robot ``j`` is robot ``robots[j]``; its clock follows the
        previous world's."""
        if len(robots) != arena.num_robots:
            raise ValueError(f"{len(robots)} robot ids for a world of {arena.num_robots}")
        cfg = arena.config
        period_ns = round(cfg.control_period * 1e9)
        offset = 0 if self._last_ns < 0 else self._last_ns + period_ns
        self._config = cfg
        self._world = _World(
            tuple(int(r) for r in robots), tuple(int(k) for k in arena.arena_index), offset
        )
        if self._file is None:
            self._file = _McapFile(self.path)
            self._file.metadata(
                METADATA_NAME, {**arena_metadata(self.layout, cfg), **self.metadata}
            )
            _write_arenas(self._file, self.layout, offset)
        new = [r for r in self._world.robots if r not in self._robots_seen]
        self._robots_seen.update(new)
        if new:  # each robot's lidar on its base, once
            ox, oy = cfg.lidar.offset[0], cfg.lidar.offset[1]
            lidars = [_transform(offset, base_frame(r), scan_frame(r), ox, oy, 0.0) for r in new]
            self._file.write(TF_STATIC, _tf(lidars), offset)

    def observation(self, obs: Observation) -> None:
        """Every robot's scan, pose and transform at the observation's time; goals, goal markers
        and episode starts where they changed."""
        file, world = self._open()
        shown = self._shown(obs)
        if not shown.any():
            return
        ns = world.offset_ns + round(obs.time * 1e9)
        self._last_ns = max(self._last_ns, ns)
        file.write(topics.CLOCK, _T["rosgraph_msgs/msg/Clock"](clock=_time(ns)), ns)
        transforms = []
        for local, robot in enumerate(world.robots):
            if not shown[local]:
                continue
            frame = arena_frame(self.layout, world.arenas[local])
            x, y, yaw = (float(v) for v in obs.poses[local])
            file.write(
                topics.robot_topic(robot, topics.SCAN), self._scan(obs, local, robot, ns), ns
            )
            pose = _T["geometry_msgs/msg/PoseStamped"](
                header=_header(ns, frame), pose=_pose(x, y, 0.0, yaw)
            )
            file.write(topics.robot_topic(robot, topics.POSE), pose, ns)
            transforms.append(_transform(ns, frame, base_frame(robot), x, y, yaw))
        file.write(topics.TF, _tf(transforms), ns)
        goals = np.array(obs.goals, dtype=np.float64)
        episodes = np.array(obs.episode_ids, dtype=np.int64)
        if world.goals is None or world.episodes is None:
            changed = np.flatnonzero(shown).tolist()
        else:
            moved = np.any(goals != world.goals, axis=1) | (episodes != world.episodes)
            changed = np.flatnonzero(moved & shown).tolist()
        if changed:
            self._write_goals(ns, world, goals, episodes, changed)
        world.goals, world.episodes = goals, episodes

    def commands(self, commands: NDArray[np.floating], obs: Observation) -> None:
        """The commands the world's robots sent in answer to ``obs``."""
        file, world = self._open()
        shown = self._shown(obs)
        ns = world.offset_ns + round(obs.time * 1e9)
        for local, robot in enumerate(world.robots):
            if not shown[local]:
                continue
            v, w = (float(c) for c in commands[local])
            twist = _T["geometry_msgs/msg/Twist"](
                linear=_vector(v, 0.0, 0.0), angular=_vector(0.0, 0.0, w)
            )
            file.write(topics.robot_topic(robot, topics.CMD_VEL), twist, ns)

    def episode(self, record: EpisodeRecord) -> None:
        """A finished episode of the world's local robot ``record.robot_id``."""
        file, world = self._open()
        if self.max_episodes is not None and record.episode >= self.max_episodes:
            return
        event = {**dataclasses.asdict(record), "robot_id": world.robots[record.robot_id]}
        text = json.dumps({"event": "end", **event})
        file.write(EPISODE_EVENTS, _T["std_msgs/msg/String"](data=text), max(self._last_ns, 0))

    def close(self) -> Path:
        if self._file is not None:
            self._file.close()
        return self.path

    def __enter__(self) -> EvaluationRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- helpers ----------------------------------------------------------------------------

    def _write_goals(
        self,
        ns: int,
        world: _World,
        goals: NDArray[np.float64],
        episodes: NDArray[np.int64],
        changed: list[int],
    ) -> None:
        file = self._file
        assert file is not None
        diameter = 2.0 * self._config.goal_radius
        markers = []
        for local in changed:
            robot = world.robots[local]
            frame = arena_frame(self.layout, world.arenas[local])
            gx, gy = float(goals[local, 0]), float(goals[local, 1])
            goal = _T["geometry_msgs/msg/PoseStamped"](
                header=_header(ns, frame), pose=_pose(gx, gy, 0.0, 0.0)
            )
            file.write(topics.robot_topic(robot, topics.GOAL), goal, ns)
            colour = (*_COLOURS[robot % len(_COLOURS)], 0.6)
            scale = _vector(diameter, diameter, 0.02)
            pose = _pose(gx, gy, 0.01, 0.0)
            markers.append(_marker(ns, frame, "goals", robot, CYLINDER, pose, scale, colour))
            event = {"event": "start", "robot_id": robot, "episode": int(episodes[local])}
            file.write(EPISODE_EVENTS, _T["std_msgs/msg/String"](data=json.dumps(event)), ns)
        file.write(ARENA_MARKERS, _T["visualization_msgs/msg/MarkerArray"](markers=markers), ns)

    def _scan(self, obs: Observation, local: int, robot: int, ns: int) -> Any:
        lidar = self._config.lidar
        return _T["sensor_msgs/msg/LaserScan"](
            header=_header(ns, scan_frame(robot)),
            angle_min=lidar.angle_min,
            angle_max=lidar.angle_max,
            angle_increment=lidar.angle_increment,
            time_increment=0.0,
            scan_time=self._config.control_period,
            range_min=lidar.range_min,
            range_max=lidar.range_max,
            ranges=np.ascontiguousarray(obs.ranges[local], dtype=np.float32),
            intensities=np.zeros(0, dtype=np.float32),
        )

    def _shown(self, obs: Observation) -> NDArray[np.bool_]:
        """(N,) the robots whose current episode is recorded."""
        ids = np.asarray(obs.episode_ids)
        return (
            np.ones(ids.shape, dtype=bool) if self.max_episodes is None else ids < self.max_episodes
        )

    def _open(self) -> tuple[_McapFile, _World]:
        if self._file is None or self._world is None:
            raise RuntimeError("begin() a world before recording it")
        return self._file, self._world


def header_stamp_ns(data: bytes) -> int:
    """The ``header.stamp`` [ns] of a serialised stamped message (CDR: a 4-byte encapsulation
    header, then ``std_msgs/Header``, whose stamp comes first)."""
    little = data[1] & 1  # the encapsulation's representation: CDR_LE is 0x0001
    sec, nanosec = struct.unpack_from("<iI" if little else ">iI", data, 4)
    return int(sec) * 1_000_000_000 + int(nanosec)


class TrafficRecorder:
    """Records the ROS traffic of a graph run as it arrives, into one MCAP file: messages as
    serialised by their publishers (rclpy's raw subscriptions), never decoded, up to a size cap.

    The arena (``/tf_static`` and ``/arena/markers``) is written with the first message, at its
    time, so the recording opens on the arena. Once the messages' bytes would pass ``max_bytes``
    nothing more is written: :attr:`capped` tells, and the file's metadata says when (the cap
    counts bytes before compression, so the file stays below it, give or take its index).
    """

    def __init__(
        self,
        path: Path,
        layout: Layout,
        metadata: Mapping[str, Any],
        *,
        max_bytes: int,
    ) -> None:
        if max_bytes < 1:
            raise ValueError(f"max_bytes must be >= 1, got {max_bytes}")
        self.path = path
        self.layout = layout
        self.max_bytes = max_bytes
        self.metadata = {str(k): str(v) for k, v in metadata.items()}
        self.messages = 0
        self.message_bytes = 0
        self.capped_at_ns: int | None = None
        """Time of the first message the cap kept out (None: nothing was kept out)."""
        self.latest_ns: dict[str, int] = {}
        """Topic → the latest time of a message recorded on it."""
        self._file = _McapFile(path)
        self._started = False
        self._closed = False

    @property
    def capped(self) -> bool:
        return self.capped_at_ns is not None

    def write(self, topic: str, typename: str, data: bytes, ns: int) -> bool:
        """Record one message (``typename`` as ``sensor_msgs/msg/LaserScan``) received at
        ``ns``; False when the cap keeps it (and every later one) out."""
        if self._closed:
            raise RuntimeError(f"{self.path} is closed")
        if self.capped:
            return False
        if self.message_bytes + len(data) > self.max_bytes:
            self.capped_at_ns = ns
            return False
        if not self._started:
            self._started = True
            _write_arenas(self._file, self.layout, ns)
        self._file.write_raw(topic, typename, data, ns)
        self.latest_ns[topic] = max(ns, self.latest_ns.get(topic, ns))
        self.messages += 1
        self.message_bytes += len(data)
        return True

    def close(self) -> Path:
        """Finish the file (its metadata says whether the cap was hit); safe to call twice."""
        if not self._closed:
            self._closed = True
            capped = {} if self.capped_at_ns is None else {"capped_at_ns": str(self.capped_at_ns)}
            self._file.metadata(
                METADATA_NAME,
                {**self.metadata, "max_bytes": str(self.max_bytes), **capped},
            )
            self._file.close()
        return self.path


def complete_step_ns(latest_ns: Mapping[str, int], num_robots: int) -> int | None:
    """The step a recording ends on if it holds it whole, else None: every robot's scan and
    pose recorded up to one same stamp (the sim publishes them all for each step, so a
    recording stopped while one step's messages are still on the way ends unequal)."""
    sensors = [
        latest_ns.get(topics.robot_topic(robot, name))
        for robot in range(num_robots)
        for name in (topics.SCAN, topics.POSE)
    ]
    first = sensors[0]
    return first if first is not None and all(ns == first for ns in sensors) else None


# -- reading -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Recording:
    """What a recording holds, read back: its metadata and message count per topic."""

    path: Path
    metadata: dict[str, str]
    counts: dict[str, int]
    start_ns: int
    end_ns: int


def _checked_reader(stream: IO[bytes], path: Path) -> Any:
    stream.seek(0, 2)
    size = stream.tell()
    stream.seek(max(0, size - len(MCAP_MAGIC)))
    if size < 2 * len(MCAP_MAGIC) or stream.read() != MCAP_MAGIC:
        raise RecordingError(
            f"{path} is truncated or not an MCAP file (no closing magic): the recording did not "
            "finish (killed, or the disk filled up)"
        )
    stream.seek(0)
    return make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])


def read_recording(path: str | Path) -> Recording:
    """Read a whole recording, checking every message (a truncated or corrupt file raises
    :class:`RecordingError`, never yields part of it)."""
    path = Path(path)
    counts: dict[str, int] = {}
    first, last = math.inf, -math.inf
    try:
        with path.open("rb") as stream:
            reader = _checked_reader(stream, path)
            header = reader.get_header()
            if header.profile != PROFILE:
                raise RecordingError(f"{path}: profile {header.profile!r}, not {PROFILE!r}")
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            for _, channel, message in reader.iter_messages():
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                first, last = min(first, message.log_time), max(last, message.log_time)
    except (McapError, EOFError, ValueError, KeyError, IndexError, struct.error) as error:
        # What the library raises on a corrupt record (a chunk's bytes, a dangling channel id).
        raise RecordingError(f"{path} is corrupt or truncated: {error}") from error
    if METADATA_NAME not in metadata:
        raise RecordingError(f"{path} has no {METADATA_NAME!r} metadata: not an fl-swarm recording")
    return Recording(
        path,
        metadata[METADATA_NAME],
        counts,
        int(first) if counts else 0,
        int(last) if counts else 0,
    )


def recorded_messages(
    path: str | Path, topic_names: Sequence[str] | None = None
) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time [ns], decoded message) of a recording, in log-time order."""
    path = Path(path)
    with path.open("rb") as stream:
        reader = _checked_reader(stream, path)
        for _, channel, message, decoded in reader.iter_decoded_messages(
            topics=None if topic_names is None else list(topic_names), log_time_order=True
        ):
            yield channel.topic, message.log_time, decoded


def _arena_of_frame(layout: Layout, frame: str, robot: int) -> int:
    if len(layout.arenas) == 1:
        return 0
    if frame == topics.ARENA_FRAME:  # a graph run's pose: the robot's own room (i % arenas)
        return robot % len(layout.arenas)
    return int(frame.rsplit("_", 1)[1])


def first_frame(path: str | Path) -> EpisodeRecorder:
    """The recording's first instant with a scan as an :class:`EpisodeRecorder` holding one
    frame (the robots with a pose then, and their latest goals), to draw with the trajectory
    pictures' renderer. (A graph run's recording may begin with round status before step 1.)"""
    recording = read_recording(path)
    meta = recording.metadata
    layout = load_layout(meta["layout"])
    poses: dict[int, tuple[float, float, float]] = {}
    arenas: dict[int, int] = {}
    scans: dict[int, Any] = {}
    goals: dict[int, tuple[float, float]] = {}
    wanted = {"scan", "pose", "goal"}
    first_scan_ns: int | None = None
    for topic, ns, msg in recorded_messages(path):
        if first_scan_ns is not None and ns > first_scan_ns:
            break
        parts = topic.strip("/").split("/")
        if len(parts) != 2 or parts[1] not in wanted:
            continue
        if parts[1] == "scan" and first_scan_ns is None:
            first_scan_ns = ns
        robot = int(parts[0].removeprefix(topics.ROBOT_NAMESPACE_PREFIX))
        if parts[1] == "pose":
            q = msg.pose.orientation
            poses[robot] = (
                msg.pose.position.x,
                msg.pose.position.y,
                quaternion_to_yaw(q.x, q.y, q.z, q.w),
            )
            arenas[robot] = _arena_of_frame(layout, msg.header.frame_id, robot)
        elif parts[1] == "scan":
            scans[robot] = msg
        else:
            goals[robot] = (msg.pose.position.x, msg.pose.position.y)
    robots = sorted(poses)
    if not robots or set(robots) - set(scans) or set(robots) - set(goals):
        raise RecordingError(f"{path}: its first instant lacks a robot's pose, scan or goal")
    scan = scans[robots[0]]
    angles = scan.angle_min + scan.angle_increment * np.arange(len(scan.ranges))
    recorder = EpisodeRecorder(
        layout=layout,
        arena_index=np.array([arenas[r] for r in robots], dtype=np.int64),
        robot_radius=float(meta["robot_radius"]),
        goal_radius=float(meta["goal_radius"]),
        beam_angles=angles,
        lidar_offset=tuple(json.loads(meta["lidar_offset"])),
    )
    recorder.poses.append(np.array([poses[r] for r in robots]))
    recorder.goals.append(np.array([goals[r] for r in robots]))
    recorder.ranges.append(np.array([scans[r].ranges for r in robots], dtype=np.float32))
    recorder.episode_ids.append(np.zeros(len(robots), dtype=np.int64))
    return recorder
