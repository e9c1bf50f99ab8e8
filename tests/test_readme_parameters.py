"""README's parameter tables name every parameter the agent and aggregator nodes declare."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from fl_swarm_agent.agent_params import parameter_defaults as agent_parameters
from fl_swarm_aggregator.aggregator_config import parameter_defaults as aggregator_parameters

README = Path(__file__).resolve().parents[1] / "README.md"


def table_names(heading: str) -> set[str]:
    """Backticked names in the first column of the tables under ``heading``."""
    text = README.read_text()
    start = text.index(heading)
    end = text.find("\n#", start + len(heading))
    names: set[str] = set()
    for line in text[start : end if end > 0 else None].splitlines():
        if line.startswith("| `"):
            names.update(re.findall(r"`([a-z_]+)`", line.split("|")[1]))
    return names


@pytest.mark.parametrize(
    ("heading", "declared"),
    [
        ("### `agent_node` (`fl_swarm_agent`)", agent_parameters()),
        ("### `aggregator_node` (`fl_swarm_aggregator`)", aggregator_parameters()),
    ],
    ids=["agent_node", "aggregator_node"],
)
def test_every_declared_parameter_is_in_its_readme_table(heading, declared):
    missing = sorted(set(declared) - table_names(heading))
    assert not missing, f"README's {heading} table lacks {missing}"
