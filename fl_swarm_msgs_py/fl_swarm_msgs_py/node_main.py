# mypy: disable-error-code="no-untyped-call,attr-defined"
"""The one ``main()`` of every fl-swarm node: init, build, spin, stop cleanly.

- A node that cannot be built from its parameters (the given error types) logs the reason as
  FATAL and the process exits with code 2, never with a traceback.
- Ctrl-C (SIGINT) and SIGTERM both end the spin as ``KeyboardInterrupt``; rclpy's own signal
  handler is not installed, because it shuts the context down *before* ``destroy_node()`` runs,
  and an agent must still publish its final zero Twist there. Spinning in short slices lets the
  interrupt through even when no message arrives.
- ``events_executor=True`` spins with rclpy's EventsExecutor (C++, experimental in Jazzy), for
  nodes on the lockstep hot path: the SingleThreadedExecutor rebuilds its wait set in Python on
  every wake-up, which cost the sim node and its responders about as much CPU per step as the
  physics (benchmarks/bench_sim.py). There a signal only ends the loop after the current
  callback: raised inside a callback, the C++ executor would log it as a fatal callback error.
"""

from __future__ import annotations

import signal
from collections.abc import Callable
from types import FrameType

import rclpy
import rclpy.logging
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

_SPIN_SLICE_S = 0.1


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def run_node(
    make_node: Callable[[], Node],
    *,
    name: str,
    startup_errors: tuple[type[BaseException], ...] = (ValueError,),
    args: list[str] | None = None,
    events_executor: bool = False,
) -> int:
    """Run the node ``make_node()`` builds until interrupted; the process's exit code."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []

    def _request_stop(signum: int, frame: FrameType | None) -> None:
        stop.append(signum)

    handler = _request_stop if events_executor else _interrupt
    signal.signal(signal.SIGTERM, handler)
    signal.signal(signal.SIGINT, handler)
    try:
        node = make_node()
    except startup_errors as error:
        rclpy.logging.get_logger(name).fatal(f"cannot start: {error}")
        rclpy.try_shutdown()
        return 2
    except BaseException:
        rclpy.try_shutdown()
        raise
    executor: Executor = EventsExecutor() if events_executor else SingleThreadedExecutor()
    executor.add_node(node)
    try:
        while rclpy.ok() and not stop:
            executor.spin_once(timeout_sec=_SPIN_SLICE_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        executor.remove_node(node)
        node.destroy_node()
        executor.shutdown(timeout_sec=0)
        rclpy.try_shutdown()
    return 0
