"""Layout files: the packaged ones load; malformed ones fail with a message naming the field."""

from __future__ import annotations

from pathlib import Path

import pytest

from fl_swarm_sim.layouts import LayoutError, available_layouts, load_layout, parse_layout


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
