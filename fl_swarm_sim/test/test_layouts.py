"""Layout files: the packaged ones load; malformed ones fail with a message naming the field."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from fl_swarm_sim.layouts import (
    Box,
    LayoutError,
    available_layouts,
    load_layout,
    parse_layout,
)


def test_packaged_layouts_load_and_describe_the_paper_setup() -> None:
    # Execute
    names = available_layouts()
    train = load_layout("train_4x4")
    evaluation = load_layout("eval_real_4x3")

    # Assert
    assert {"train_4x4", "eval_real_4x3", "empty_4x4"} <= set(names)
    assert len(train.arenas) == 4
    assert all(a.size == (4.0, 4.0) for a in train.arenas)
    obstacle_sets = {tuple(a.obstacles) for a in train.arenas}
    assert len(obstacle_sets) == 4, "every training room must differ"
    assert [train.arena_of_robot(i) for i in range(4)] == [0, 1, 2, 3]
    assert len(evaluation.arenas) == 1 and evaluation.arenas[0].size == (4.0, 3.0)
    assert evaluation.arenas[0].obstacles
    assert [evaluation.arena_of_robot(i) for i in range(4)] == [0, 0, 0, 0]


def test_layout_loads_from_a_path(tmp_path: Path) -> None:
    # Prepare
    path = tmp_path / "mine.yaml"
    path.write_text("name: mine\narenas:\n  - {name: a, size: [2.0, 3.0]}\n")

    # Execute
    layout = load_layout(path)

    # Assert
    assert layout.name == "mine"
    walls = layout.arenas[0].walls
    assert len(walls) == 4 and all(w.label == "wall" for w in walls)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ([1, 2], "top level must be a mapping"),
        ({"name": "x"}, "'arenas' must be a non-empty list"),
        ({"name": "x", "arenas": [{"name": "a"}]}, "arenas[0].size: must be a list of two"),
        (
            {"name": "x", "arenas": [{"name": "a", "size": [4, -1]}]},
            "arenas[0].size[1]: must be > 0",
        ),
        (
            {"name": "x", "arenas": [{"name": "a", "size": [4, 4], "colour": 1}]},
            "unknown key(s) ['colour']",
        ),
        (
            {
                "name": "x",
                "arenas": [
                    {"name": "a", "size": [4, 4], "obstacles": [{"center": [9, 9], "size": [1, 1]}]}
                ],
            },
            "obstacles[0]: box at (9.0, 9.0) lies entirely outside",
        ),
        (
            {
                "name": "x",
                "arenas": [
                    {
                        "name": "a",
                        "size": [4, 4],
                        "obstacles": [{"center": [1, 1], "size": [1, 1], "yaw_deg": "x"}],
                    }
                ],
            },
            "obstacles[0].yaw_deg: must be a finite number",
        ),
        (
            {"name": "x", "arenas": [{"name": "a", "size": [4, 4]}, {"name": "a", "size": [4, 4]}]},
            "unique",
        ),
        ({"arenas": [{"name": "a", "size": [4, 4]}]}, "'name' must be a non-empty string"),
    ],
)
def test_bad_layouts_are_rejected_with_the_field_named(data: object, message: str) -> None:
    # Execute / Assert
    with pytest.raises(LayoutError) as excinfo:
        parse_layout(data, "bad.yaml")
    assert message in str(excinfo.value)
    assert str(excinfo.value).startswith("bad.yaml")


def test_unknown_name_and_broken_yaml_are_reported(tmp_path: Path) -> None:
    # Prepare
    broken = tmp_path / "broken.yaml"
    broken.write_text("name: [unclosed\n")

    # Execute / Assert
    with pytest.raises(LayoutError, match="no packaged layout named 'nope'"):
        load_layout("nope")
    with pytest.raises(LayoutError, match="not valid YAML"):
        load_layout(broken)
    with pytest.raises(LayoutError, match="does not exist"):
        load_layout(tmp_path / "missing.yaml")


@pytest.mark.parametrize(
    ("a", "b", "crosses"),
    [
        ((-1.0, 0.0), (1.0, 0.0), True),  # straight through
        ((-1.0, 0.6), (1.0, 0.6), False),  # passes above (half height 0.5)
        ((0.0, 0.0), (0.1, 0.1), True),  # wholly inside
        ((-2.0, -1.0), (-1.5, 1.0), False),  # wholly left of the box
        ((1.5, -1.0), (1.5, 1.0), False),  # parallel to y beside it
        ((0.9, -2.0), (0.9, 2.0), True),  # parallel to y through its edge strip
    ],
)
def test_a_segment_crosses_a_box_only_where_it_touches_it(
    a: tuple[float, float], b: tuple[float, float], crosses: bool
) -> None:
    box = Box(center=(0.0, 0.0), size=(2.0, 1.0))
    assert box.crosses(a, b) is crosses
    assert box.crosses(b, a) is crosses  # direction does not matter


def test_a_rotated_box_is_crossed_in_its_own_frame() -> None:
    # A thin 2 m bar turned 90°: it now spans y, so a horizontal line at y = 0.9 hits it and a
    # vertical one beside it at x = 0.3 does not (unrotated it would be the other way round).
    bar = Box(center=(0.0, 0.0), size=(2.0, 0.2), yaw=math.pi / 2)
    assert bar.crosses((-1.0, 0.9), (1.0, 0.9))
    assert not bar.crosses((0.3, -2.0), (0.3, 2.0))


def test_the_divider_rooms_wall_separates_its_two_halves() -> None:
    divider = next(a for a in load_layout("train_4x4").arenas if a.name == "room_divider")
    # The wall runs along y = 2 from x = 0 to 2.6: across it on the left is blocked; the gap on
    # the right (x > 2.6) and routes on one side are clear.
    assert divider.wall_between((0.5, 1.0), (0.5, 3.0))
    assert not divider.wall_between((3.4, 1.0), (3.4, 3.0))
    assert not divider.wall_between((0.5, 1.0), (2.5, 1.5))
