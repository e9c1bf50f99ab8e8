"""The results tables in README.md and docs/*.md are what benchmarks/tables.py makes of the
results files under benchmarks/results/: a hand-edited figure or a changed results file without
`make tables` fails here."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import tables


def marked() -> list[tuple[Path, str]]:
    return [(path, name) for path in tables.DOCUMENTS for name in tables.markers(path.read_text())]


def test_every_marked_table_is_what_its_results_files_give() -> None:
    # Execute
    diffs = tables.stale()

    # Assert
    assert not diffs, "stale tables; run `make tables`:\n" + "\n".join(diffs.values())


def test_the_documents_have_marked_tables_each_with_a_generator_and_its_files() -> None:
    # Prepare
    found = marked()

    # Assert
    assert found, "no <!-- table: ... --> markers in README.md or docs/*.md"
    for path, name in found:
        assert name in tables.TABLES, f"{path.name}: no generator for table {name!r}"
        for source in tables.TABLES[name].sources:
            assert (tables.RESULTS / source).exists(), f"{name}: missing results/{source}"


def test_each_table_is_marked_once() -> None:
    names = [name for _, name in marked()]

    assert sorted(names) == sorted(set(names)), "a table marked twice"
    assert set(names) == set(tables.TABLES), "a generator whose table no document shows"


@pytest.fixture
def results_dir(tmp_path: Path) -> Iterator[Path]:
    """tables.py reading ``tmp_path`` as benchmarks/results/."""
    results, tables.RESULTS = tables.RESULTS, tmp_path
    tables.read_json.cache_clear()
    tables.old_protocol_listing.cache_clear()
    yield tmp_path
    tables.RESULTS = results
    tables.read_json.cache_clear()
    tables.old_protocol_listing.cache_clear()


def experiment_results(runs: list[dict[str, object]]) -> str:
    return json.dumps({"configurations": {"flddpg": {"runs": runs}}})


def test_a_learning_result_without_a_protocol_marker_is_refused(results_dir: Path) -> None:
    # Prepare: a results folder whose runs say nothing about their evaluation protocol
    folder = results_dir / "experiment-unmarked"
    folder.mkdir()
    (folder / "results.json").write_text(experiment_results([{"run": "flddpg-s0"}]))

    # Execute / Assert
    with pytest.raises(tables.TableError, match="no protocol marker"):
        tables.protocol("experiment-unmarked")
    (folder / "PROTOCOL.md").write_text("protocol: hand-marked\n\nwhat it means\n")
    assert tables.protocol("experiment-unmarked") == "hand-marked protocol"


def test_the_protocol_recorded_in_each_run_labels_a_new_folder(results_dir: Path) -> None:
    # Prepare
    folder = results_dir / "experiment-new"
    folder.mkdir()
    runs = [{"run": f"flddpg-s{seed}", "protocol": 2, "episode_set": "test"} for seed in (0, 1)]
    (folder / "results.json").write_text(experiment_results(runs))

    # Execute / Assert
    assert tables.protocol("experiment-new") == "protocol 2, test episodes"
    runs[1]["protocol"] = 1
    (folder / "results.json").write_text(experiment_results(runs))
    tables.read_json.cache_clear()
    assert tables.protocol("experiment-new") == "old protocol and protocol 2, test episodes"


def test_every_old_protocol_folder_carries_its_marker() -> None:
    listed = tables.old_protocol_listing()
    folders = [
        p for p in tables.RESULTS.iterdir() if p.is_dir() and p.name.startswith("experiment")
    ]

    assert folders
    for folder in folders:
        assert folder.name in listed, f"{folder.name} missing from {tables.OLD_PROTOCOL}"
        assert tables.protocol(folder.name) == "old protocol"
