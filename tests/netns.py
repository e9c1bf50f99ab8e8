"""A real constrained link between two Linux network namespaces, for tests and benchmarks.

:func:`point_to_point` creates two namespaces (``flsw_<pid>_<token>_rob`` and ``..._agg``)
joined by one veth pair created directly inside them (it never exists in the host namespace),
with addresses from a random ``10.213.<x>.0/24`` that exists only on those two veths, then
removes both namespaces on exit, also when the body raises. Each namespace gets:

- ``tc qdisc ... root tbf rate R`` on its veth (the link's rate, both directions);
- an nftables ``netdev`` table on its veth's ingress dropping ``numgen random mod 100 < N``
  frames, i.e. per-frame loss *after* the link carried them (the bytes still count), as a radio
  loses frames. Per frame matters: Fast DDS sends up to ~64 KB UDP datagrams, which the kernel
  splits into ~44 IP fragments; one lost fragment loses the datagram. (``netem`` is not
  available on this kernel, hence tbf + nft.)

ROS processes inside a namespace need :meth:`Link.ros_env`: ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``
(otherwise both sides, being on one host, talk over shared memory and bypass the link) and
``ROS_STATIC_PEERS=<peer's veth address>``, keeping ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``.
Found by trying on Jazzy's rmw_fastrtps_cpp (nft counters on the robot's output hook):
``LOCALHOST`` + static peer discovers over unicast only, to the peer's veth address (and to
127.0.0.1 inside the namespace itself); ``SUBNET`` + static peer and ``SUBNET`` alone work too,
but also multicast SPDP to 239.255.0.1 over the veth, an address outside our /24, so we do not
use them. No address outside the namespaces' private /24 (and their own loopback) is a target,
and the namespaces have no route anywhere else, so nothing can leave the machine.

Needs root (CAP_NET_ADMIN) and ``ip``; loss needs ``nft`` (``apt-get install -y nftables``).
:func:`unavailable_reason` says why not, for ``pytest.skip``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import os
import random
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field

from fl_swarm_bringup.supervisor import ProcessSpec

PREFIX = "flsw_"
SUBNET_FIRST_OCTETS = "10.213"
_NAME = re.compile(r"^flsw_(\d+)_[0-9a-f]+_(rob|agg|hub|world|r\d+)$")


def _run(argv: Sequence[str], *, check: bool = True, input_text: str | None = None) -> str:
    result = subprocess.run(
        list(argv), capture_output=True, text=True, input=input_text, timeout=30, check=False
    )
    if check and result.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)} failed ({result.returncode}): {result.stderr}")
    return result.stdout


def unavailable_reason(*, need_loss: bool = True) -> str | None:
    """Why namespaces (and loss rules) cannot be made here, or None when they can."""
    if os.geteuid() != 0:
        return "network namespaces need root (CAP_NET_ADMIN); running as uid " + str(os.geteuid())
    for tool in ("ip", "tc") + (("nft",) if need_loss else ()):
        if shutil.which(tool) is None:
            return f"'{tool}' is not installed" + (
                " (apt-get install -y nftables)" if tool == "nft" else ""
            )
    probe = f"{PREFIX}{os.getpid()}_{random.getrandbits(24):06x}_rob"
    result = subprocess.run(["ip", "netns", "add", probe], capture_output=True, text=True)
    if result.returncode != 0:
        return f"cannot create a network namespace: {result.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return None


def remove_stale_namespaces() -> list[str]:
    """Delete ``flsw_<pid>_*`` namespaces whose creating process is gone; return their names."""
    removed = []
    for line in _run(["ip", "netns", "list"]).splitlines():
        name = line.split()[0] if line.strip() else ""
        match = _NAME.match(name)
        if match is None:
            continue
        pid = int(match.group(1))
        if pid != os.getpid() and not os.path.exists(f"/proc/{pid}"):
            _run(["ip", "netns", "del", name], check=False)
            removed.append(name)
    return removed


# ---------------------------------------------------------------------------------------------
# Shaping one end of a veth, inside its namespace.


def shape_rate(namespace: str, dev: str, rate_mbit: float | None) -> None:
    """tbf at ``rate_mbit`` on ``dev``'s egress (None removes the limit).

    burst: a few full frames; latency: the queue holds 300 ms of traffic.
    """
    exec_ns = ["ip", "netns", "exec", namespace]
    _run([*exec_ns, "tc", "qdisc", "del", "dev", dev, "root"], check=False)
    if rate_mbit is not None:
        tbf = ["tbf", "rate", f"{int(rate_mbit * 1000)}kbit", "burst", "15kb", "latency", "300ms"]
        _run([*exec_ns, "tc", "qdisc", "add", "dev", dev, "root", *tbf])


def _loss_table(dev: str) -> str:
    return f"flsw_{dev}"


def shape_loss(namespace: str, dev: str, loss_percent: int) -> None:
    """Drop ``loss_percent`` % of the frames arriving on ``dev``, at random (100: link down)."""
    if not 0 <= loss_percent <= 100:
        raise ValueError(f"loss must be 0-100 %, got {loss_percent}")
    exec_ns = ["ip", "netns", "exec", namespace]
    _run([*exec_ns, "nft", "delete", "table", "netdev", _loss_table(dev)], check=False)
    if loss_percent:
        # numgen's values are 0-99: "< 100" is refused, so a dead link drops unconditionally.
        match = "" if loss_percent == 100 else f"numgen random mod 100 < {loss_percent} "
        rules = (
            f"table netdev {_loss_table(dev)} {{\n"
            f'  chain loss {{ type filter hook ingress device "{dev}" priority 0;\n'
            f"    {match}counter drop\n"
            "  }\n}\n"
        )
        _run([*exec_ns, "nft", "-f", "-"], input_text=rules)


def interface_counter(namespace: str, dev: str, name: str) -> int:
    """A statistic of ``dev`` (e.g. ``tx_bytes``), read inside ``namespace``."""
    path = f"/sys/class/net/{dev}/statistics/{name}"
    return int(_run(["ip", "netns", "exec", namespace, "cat", path]).strip())


def frames_dropped_by_loss(namespace: str, dev: str) -> int:
    text = _run(
        ["ip", "netns", "exec", namespace, "nft", "list", "table", "netdev", _loss_table(dev)],
        check=False,
    )
    match = re.search(r"counter packets (\d+)", text)
    return int(match.group(1)) if match else 0


def frames_dropped_by_queue(namespace: str, dev: str) -> int:
    text = _run(["ip", "netns", "exec", namespace, "tc", "-s", "qdisc", "show", "dev", dev])
    match = re.search(r"dropped (\d+)", text)
    return int(match.group(1)) if match else 0


@dataclass
class Link:
    """Two namespaces joined by a veth pair: ``robot`` (``.2``) and ``aggregator`` (``.1``)."""

    robot: str
    aggregator: str
    interfaces: Mapping[str, str]
    """namespace -> its veth's name."""
    addresses: Mapping[str, str]
    """namespace -> its veth's IPv4 address (no prefix length)."""
    rate_mbit: float | None = None
    loss_percent: int = 0
    _processes: list[subprocess.Popen[bytes]] = field(default_factory=list)

    @property
    def namespaces(self) -> tuple[str, str]:
        return (self.robot, self.aggregator)

    def peer(self, namespace: str) -> str:
        return self.aggregator if namespace == self.robot else self.robot

    # ------------------------------------------------------------------ shaping
    def set_rate(self, rate_mbit: float | None) -> None:
        """tbf at ``rate_mbit`` on both veths' egress (None removes the limit)."""
        for ns in self.namespaces:
            shape_rate(ns, self.interfaces[ns], rate_mbit)
        self.rate_mbit = rate_mbit

    def set_loss(self, loss_percent: int) -> None:
        """Drop ``loss_percent`` % of the frames arriving on each veth, at random."""
        for ns in self.namespaces:
            shape_loss(ns, self.interfaces[ns], loss_percent)
        self.loss_percent = loss_percent

    # ------------------------------------------------------------------ counters
    def counter(self, namespace: str, name: str) -> int:
        """A statistic of ``namespace``'s veth, e.g. ``tx_bytes``, read inside the namespace."""
        return interface_counter(namespace, self.interfaces[namespace], name)

    def tx_bytes(self) -> dict[str, int]:
        """namespace -> bytes its veth has sent (Ethernet frames, as the link carries them)."""
        return {ns: self.counter(ns, "tx_bytes") for ns in self.namespaces}

    def dropped_by_loss(self) -> dict[str, int]:
        """namespace -> frames the loss rule dropped on arrival there."""
        return {ns: frames_dropped_by_loss(ns, self.interfaces[ns]) for ns in self.namespaces}

    def dropped_by_rate_limit(self) -> dict[str, int]:
        """namespace -> frames its tbf queue dropped (the link's queue overflowed)."""
        return {ns: frames_dropped_by_queue(ns, self.interfaces[ns]) for ns in self.namespaces}

    # ------------------------------------------------------------------ processes
    def ros_env(self, namespace: str, base: Mapping[str, str] | None = None) -> dict[str, str]:
        """``base`` (default os.environ) plus what ROS needs to use this link (module doc)."""
        env = dict(os.environ if base is None else base)
        env.update(
            FASTDDS_BUILTIN_TRANSPORTS="UDPv4",
            ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
            ROS_STATIC_PEERS=self.addresses[self.peer(namespace)],
        )
        return env

    def popen(
        self,
        namespace: str,
        argv: Sequence[str],
        *,
        env: Mapping[str, str] | None = None,
        **kw: object,
    ) -> subprocess.Popen[bytes]:
        """Start ``argv`` inside ``namespace``; it is killed when the link is torn down."""
        process: subprocess.Popen[bytes] = subprocess.Popen(  # type: ignore[call-overload]
            ["ip", "netns", "exec", namespace, *argv],
            env=dict(env) if env is not None else None,
            start_new_session=True,
            **kw,
        )
        self._processes.append(process)
        return process

    def run(self, namespace: str, argv: Sequence[str]) -> str:
        """Run a short command inside ``namespace`` and return its stdout."""
        return _run(["ip", "netns", "exec", namespace, *argv])

    def stop_processes(self, grace_s: float = 3.0) -> None:
        for process in self._processes:
            if process.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(process.pid, signal.SIGINT)
        deadline = time.monotonic() + grace_s
        for process in self._processes:
            try:
                process.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.killpg(process.pid, signal.SIGKILL)
                process.wait()
        self._processes.clear()


@contextlib.contextmanager
def point_to_point(
    *, rate_mbit: float | None = None, loss_percent: int = 0, mtu: int = 1500
) -> Iterator[Link]:
    """Two fresh namespaces on one veth link (see the module doc), removed afterwards."""
    remove_stale_namespaces()
    token = f"{random.getrandbits(24):06x}"
    octet = random.randrange(1, 255)
    subnet = f"{SUBNET_FIRST_OCTETS}.{octet}"
    robot = f"{PREFIX}{os.getpid()}_{token}_rob"
    aggregator = f"{PREFIX}{os.getpid()}_{token}_agg"
    interfaces = {robot: f"fl{token}r", aggregator: f"fl{token}a"}
    addresses = {robot: f"{subnet}.2", aggregator: f"{subnet}.1"}
    created: list[str] = []
    link = Link(robot=robot, aggregator=aggregator, interfaces=interfaces, addresses=addresses)
    try:
        for ns in (robot, aggregator):
            _run(["ip", "netns", "add", ns])
            created.append(ns)
        _run(
            [
                "ip",
                "link",
                "add",
                interfaces[robot],
                "netns",
                robot,
                "mtu",
                str(mtu),
                "type",
                "veth",
                "peer",
                "name",
                interfaces[aggregator],
                "netns",
                aggregator,
                "mtu",
                str(mtu),
            ]
        )
        for ns in (robot, aggregator):
            dev = interfaces[ns]
            link.run(ns, ["ip", "link", "set", "lo", "up"])
            link.run(ns, ["ip", "addr", "add", f"{addresses[ns]}/24", "dev", dev])
            link.run(ns, ["ip", "link", "set", dev, "up"])
        link.set_rate(rate_mbit)
        link.set_loss(loss_percent)
        yield link
    finally:
        link.stop_processes()
        for ns in created:
            _run(["ip", "netns", "del", ns], check=False)


# ---------------------------------------------------------------------------------------------
# A whole swarm: every robot on its own radio link to the server, sensors on a local bus.


@dataclass(frozen=True)
class VethEnd:
    namespace: str
    dev: str
    address: str


@dataclass(frozen=True)
class Veth:
    """One veth pair: ``near`` (the robot's end) and ``far`` (the server's or the world's)."""

    near: VethEnd
    far: VethEnd

    @property
    def ends(self) -> tuple[VethEnd, VethEnd]:
        return (self.near, self.far)


@dataclass
class SwarmNet:
    """``hub`` (aggregator), ``world`` (sim node) and one namespace per robot (its agent).

    Robot ``i`` reaches the hub over ``radios[i]`` (shaped: the link the issue is about) and the
    world over ``buses[i]`` (not shaped: on a real robot the lidar and the base are on board,
    so sensor traffic never crosses the radio). The hub's ends of the radios are ports of one
    bridge holding the hub's one address, likewise the world's ends of the buses; the hub and
    the world share no link. The two private /24s exist only inside these namespaces, and
    ``ROS_STATIC_PEERS`` (:meth:`ros_env`) names exactly the peers a process has a link to.
    """

    hub: str
    world: str
    robots: list[str]
    radios: list[Veth]
    buses: list[Veth]
    _processes: list[subprocess.Popen[bytes]] = field(default_factory=list)

    @property
    def namespaces(self) -> list[str]:
        return [self.hub, self.world, *self.robots]

    def peers(self, namespace: str) -> list[str]:
        """The addresses ``namespace`` has a link to."""
        out: list[str] = []
        for veth in (*self.radios, *self.buses):
            if veth.near.namespace == namespace:
                out.append(veth.far.address)
            elif veth.far.namespace == namespace:
                out.append(veth.near.address)
        return list(dict.fromkeys(out))

    def ros_vars(self, namespace: str) -> dict[str, str]:
        """What a ROS process in ``namespace`` needs: UDP only, unicast discovery of its peers."""
        return {
            "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4",
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
            "ROS_STATIC_PEERS": ";".join(self.peers(namespace)),
        }

    def ros_env(self, namespace: str, base: Mapping[str, str] | None = None) -> dict[str, str]:
        """``base`` (default os.environ) plus :meth:`ros_vars`."""
        return {**(os.environ if base is None else base), **self.ros_vars(namespace)}

    def wrap(self, namespace: str, argv: Sequence[str]) -> list[str]:
        """``argv`` run inside ``namespace``."""
        return ["ip", "netns", "exec", namespace, *argv]

    def place(self, spec: ProcessSpec) -> ProcessSpec:
        """``spec`` (a node of ``training.graph_specs``) run in its namespace with the ROS
        settings of its links: ``train_graph(..., place=net.place)``."""
        ns = self.namespace_of(spec.name)
        restart = spec.restart_argv
        return dataclasses.replace(
            spec,
            argv=self.wrap(ns, spec.argv),
            env={**spec.env, **self.ros_vars(ns)},
            restart_argv=None if restart is None else self.wrap(ns, restart),
        )

    def namespace_of(self, node_name: str) -> str:
        """Where a swarm node of ``fl_swarm_bringup.training.graph_specs`` runs: the sim node in the
        world, the aggregator in the hub, ``agent_node_<i>`` in robot ``i``'s namespace."""
        if node_name == "sim_node":
            return self.world
        if node_name == "aggregator_node":
            return self.hub
        prefix = "agent_node_"
        if node_name.startswith(prefix) and node_name[len(prefix) :].isdigit():
            return self.robots[int(node_name[len(prefix) :])]
        raise ValueError(f"no namespace for a node named {node_name!r}")

    def shape_radio(self, robot: int, *, rate_mbit: float | None, loss_percent: int) -> None:
        """Rate and random loss of robot ``robot``'s radio, both directions."""
        for end in self.radios[robot].ends:
            shape_rate(end.namespace, end.dev, rate_mbit)
            shape_loss(end.namespace, end.dev, loss_percent)

    def radio_loss(self, robot: int, loss_percent: int) -> None:
        """Change only the loss of robot ``robot``'s radio (100: out of range)."""
        for end in self.radios[robot].ends:
            shape_loss(end.namespace, end.dev, loss_percent)

    def radio_bytes(self, robot: int) -> dict[str, int]:
        """Bytes robot ``robot``'s radio carried so far: ``up`` (robot -> hub) and ``down``."""
        veth = self.radios[robot]
        return {
            "up": interface_counter(veth.near.namespace, veth.near.dev, "tx_bytes"),
            "down": interface_counter(veth.far.namespace, veth.far.dev, "tx_bytes"),
        }

    def radio_drops(self, robot: int) -> dict[str, int]:
        """Frames robot ``robot``'s radio lost: to the loss rule and to a full tbf queue."""
        veth = self.radios[robot]
        return {
            "loss": sum(frames_dropped_by_loss(e.namespace, e.dev) for e in veth.ends),
            "queue": sum(frames_dropped_by_queue(e.namespace, e.dev) for e in veth.ends),
        }


@contextlib.contextmanager
def swarm_star(num_robots: int, *, mtu: int = 1500) -> Iterator[SwarmNet]:
    """Fresh namespaces for a swarm (see :class:`SwarmNet`), all removed afterwards."""
    if not 1 <= num_robots <= 32:
        raise ValueError(f"1-32 robots, got {num_robots}")
    remove_stale_namespaces()
    token = f"{random.getrandbits(24):06x}"
    stem = f"{PREFIX}{os.getpid()}_{token}"
    hub, world = f"{stem}_hub", f"{stem}_world"
    robots = [f"{stem}_r{i}" for i in range(num_robots)]
    radio_net, bus_net = (f"{SUBNET_FIRST_OCTETS}.{o}" for o in random.sample(range(1, 255), 2))
    created: list[str] = []
    radios: list[Veth] = []
    buses: list[Veth] = []
    net = SwarmNet(hub, world, robots, radios, buses)
    try:
        for ns in net.namespaces:
            _run(["ip", "netns", "add", ns])
            created.append(ns)
            _run(["ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up"])
        # One bridge, with the namespace's one address, in the hub and in the world: a peer
        # with several addresses on several subnets is reached only some of the time by Fast
        # DDS (measured here: a robot whose subnet was not the world's first address got no
        # data in 2 of 6 tries), so the servers of the star each have exactly one.
        bridges = {hub: (f"fl{token}ab", f"{radio_net}.1"), world: (f"fl{token}wb", f"{bus_net}.1")}
        for ns, (bridge, address) in bridges.items():
            exec_ns = ["ip", "netns", "exec", ns]
            _run([*exec_ns, "ip", "link", "add", bridge, "type", "bridge"])
            _run([*exec_ns, "ip", "addr", "add", f"{address}/24", "dev", bridge])
            _run([*exec_ns, "ip", "link", "set", bridge, "up"])
        for i, robot in enumerate(robots):
            for kind, far_ns, subnet, out in (
                ("a", hub, radio_net, radios),
                ("w", world, bus_net, buses),
            ):
                bridge, bridge_address = bridges[far_ns]
                near = VethEnd(robot, f"fl{token}{i}{kind}r", f"{subnet}.{10 + i}")
                far = VethEnd(far_ns, f"fl{token}{i}{kind}f", bridge_address)
                veth = ["type", "veth", "peer", "name", far.dev, "netns", far_ns, "mtu", str(mtu)]
                _run(["ip", "link", "add", near.dev, "netns", robot, "mtu", str(mtu), *veth])
                robot_ns = ["ip", "netns", "exec", robot]
                _run([*robot_ns, "ip", "addr", "add", f"{near.address}/24", "dev", near.dev])
                _run([*robot_ns, "ip", "link", "set", near.dev, "up"])
                far_exec = ["ip", "netns", "exec", far_ns]
                _run([*far_exec, "ip", "link", "set", far.dev, "master", bridge])
                _run([*far_exec, "ip", "link", "set", far.dev, "up"])
                out.append(Veth(near, far))
        yield net
    finally:
        for ns in created:
            _run(["ip", "netns", "del", ns], check=False)


# ---------------------------------------------------------------------------------------------
# Measuring uploads across a link with tests/link_peer.py.

PEER_SCRIPT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "link_peer.py")


def _percentile(values: Sequence[float], q: float) -> float | None:
    if not values:
        return None
    ordered = sorted(values)
    rank = min(len(ordered) - 1, max(0, round(q / 100 * (len(ordered) - 1))))
    return ordered[rank]


def measure_uploads(
    link: Link,
    *,
    scheme: str,
    count: int,
    encoding: str = "float32",
    deadline_s: float = 60.0,
    timeout_s: float = 120.0,
    python: str | None = None,
) -> dict[str, object]:
    """Send ``count`` ModelUploads robot -> aggregator with ``scheme``; figures of the run.

    Latency is from the sender's ``sent`` event to the receiver's intact ``recv`` of that round
    (both on the shared monotonic clock). Wire bytes are the veths' tx_bytes deltas (both
    directions: data, repairs, acks, heartbeats, discovery during the run).
    """
    import json
    import select
    import sys

    python = python or sys.executable
    events: dict[str, list[dict[str, object]]] = {"send": [], "recv": []}
    before = link.tx_bytes()
    drops_before = link.dropped_by_loss()
    queue_before = link.dropped_by_rate_limit()
    recv = link.popen(
        link.aggregator,
        [python, PEER_SCRIPT, "recv", "--scheme", scheme],
        env=link.ros_env(link.aggregator),
        stdout=subprocess.PIPE,
    )
    send = link.popen(
        link.robot,
        [
            python,
            PEER_SCRIPT,
            "send",
            "--scheme",
            scheme,
            "--count",
            str(count),
            "--encoding",
            encoding,
            "--deadline",
            str(deadline_s),
        ],
        env=link.ros_env(link.robot),
        stdout=subprocess.PIPE,
    )
    streams = {recv.stdout: "recv", send.stdout: "send"}
    start = time.monotonic()
    sender_done_at: float | None = None

    def finished() -> bool:
        intact = {e.get("round") for e in events["recv"] if e.get("ok")}
        results = [e for e in events["send"] if e["event"] == "result"]
        if scheme == "chunked":
            # Every upload reported, and each one reported delivered was also decoded.
            delivered = {e["round"] for e in results if e.get("outcome") == "delivered"}
            return len(results) >= count and delivered <= intact
        # dds: nothing says "failed"; wait for every round or the timeout.
        return len(intact) >= count

    while time.monotonic() - start < timeout_s and not finished():
        ready, _, _ = select.select(list(streams), [], [], 0.5)
        for stream in ready:
            line = stream.readline()
            if not line:
                streams.pop(stream)
                continue
            events[streams[stream]].append(json.loads(line))
        if not streams:
            break
        if sender_done_at is None and any(e["event"] == "done" for e in events["send"]):
            sender_done_at = time.monotonic()
    # Let a final ack or repair land before reading counters.
    time.sleep(0.5)
    after = link.tx_bytes()
    drops_after = link.dropped_by_loss()
    queue_after = link.dropped_by_rate_limit()
    link.stop_processes()
    sent = {e["round"]: e for e in events["send"] if e["event"] == "sent"}
    results = {e["round"]: e for e in events["send"] if e["event"] == "result"}
    intact: dict[object, dict[str, object]] = {}
    for e in events["recv"]:
        if e.get("ok") and e.get("round") not in intact:
            intact[e.get("round")] = e
    latencies = [
        float(intact[r]["t"]) - float(sent[r]["t"])  # type: ignore[arg-type]
        for r in intact
        if r in sent
    ]
    payload_bytes = [int(e["bytes"]) for e in sent.values()]  # type: ignore[call-overload]
    wire = {
        ns_role: after[ns] - before[ns]
        for ns_role, ns in (("robot", link.robot), ("aggregator", link.aggregator))
    }
    return {
        "scheme": scheme,
        "rate_mbit": link.rate_mbit,
        "loss_percent": link.loss_percent,
        "encoding": encoding,
        "uploads": count,
        "payload_bytes": payload_bytes[0] if payload_bytes else None,
        "payload_bytes_total": sum(payload_bytes),
        "wire_bytes": wire,
        "wire_over_payload": round(sum(wire.values()) / max(1, sum(payload_bytes)), 3),
        "frames_dropped_by_loss": {
            role: drops_after[ns] - drops_before[ns]
            for role, ns in (("robot", link.robot), ("aggregator", link.aggregator))
        },
        "frames_dropped_by_rate_limit": {
            role: queue_after[ns] - queue_before[ns]
            for role, ns in (("robot", link.robot), ("aggregator", link.aggregator))
        },
        "delivered": len(intact),
        "corrupt_received": sum(
            1 for e in events["recv"] if e["event"] == "recv" and not e.get("ok")
        ),
        "lost": count - len(intact),
        "sender_outcomes": [results[r].get("outcome") for r in sorted(results)],  # type: ignore[type-var]
        "reported_failed": sum(1 for e in results.values() if e.get("outcome") == "failed"),
        "unreported_losses": sum(
            1
            for r in range(count)
            if r not in intact and results.get(r, {}).get("outcome") != "failed"
        ),
        "latency_s": sorted(round(x, 3) for x in latencies),
        "latency_p50_s": _percentile(latencies, 50),
        "latency_p95_s": _percentile(latencies, 95),
        "elapsed_s": round(time.monotonic() - start, 2),
        "timed_out": not finished(),
        "sender_stats": [
            {k: v for k, v in results[r].items() if k not in ("event", "t", "round", "outcome")}
            for r in sorted(results)  # type: ignore[type-var]
        ],
    }
