"""The real arena's parameters file (config/arena_4x3.yaml), read by the localiser node itself."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from whycode_localiser import marker_format as mf

PROFILE = Path(__file__).resolve().parents[1] / "config" / "arena_4x3.yaml"

pytestmark = pytest.mark.ros


def test_the_localiser_node_reads_the_arena_file_as_the_eval_real_4x3_arena(
    rclpy_context: Any,
) -> None:
    # Prepare
    from fl_swarm_sim.layouts import load_layout
    from whycode_localiser.localiser_node import LocaliserNode

    (arena,) = load_layout("eval_real_4x3").arenas

    # Execute: the node's own parsing and validation, from --params-file as on the camera PC.
    node = LocaliserNode(
        context=rclpy_context, cli_args=["--ros-args", "--params-file", str(PROFILE)]
    )
    try:
        arena_config = node.config.arena_config()
        tracker_config = node.config.tracker_config()
        detector_config = node.config.detector_config()
        published = sorted(node._pose_pubs)
    finally:
        node.destroy_node()

    # Assert: the layout's size, four robots besides the corners, and every marker ID printable
    # and unmistakable: none of them is what a mirrored print of another reads as.
    assert arena_config.size == arena.size
    assert published == [0, 1, 2, 3]
    assert tracker_config.expected_markers == 4 + 4
    table = mf.CodeTable(detector_config.bits, detector_config.hamming)
    ids = [*arena_config.corner_ids, *arena_config.robots]
    mirror_reads = {
        i: int(table.exact_ids[mf.mirror_code(table.code_for_id(i), table.bits)]) for i in ids
    }  # code_for_id raises for an ID outside the table
    confusable = {i: m for i, m in mirror_reads.items() if m not in (0, i) and m in ids}
    assert confusable == {}
