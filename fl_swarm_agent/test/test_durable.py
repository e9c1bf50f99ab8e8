from __future__ import annotations

import json
import re
from collections.abc import Callable
from pathlib import Path

import pytest

from fl_swarm_agent.durable import LATEST_FILE, CommittedDirectories, write_atomic


class StoreError(ValueError):
    pass


def _store(root: Path) -> CommittedDirectories:
    return CommittedDirectories(
        root,
        format_name="test.store",
        version=3,
        key="entry",
        pattern=re.compile(r"entry_\d{3}"),
        error=StoreError,
    )


def _fill(text: str) -> Callable[[Path], None]:
    def write(directory: Path) -> None:
        (directory / "data.txt").write_text(text)

    return write


def test_a_commit_names_the_whole_directory_in_the_pointer(tmp_path: Path) -> None:
    # Prepare
    store = _store(tmp_path / "store")

    # Execute
    empty = store.latest()
    final = store.commit("entry_001", _fill("one"))

    # Assert
    assert empty is None and store.latest() == "entry_001"
    assert final == tmp_path / "store" / "entry_001"
    assert (final / "data.txt").read_text() == "one"
    pointer = json.loads((tmp_path / "store" / LATEST_FILE).read_text())
    assert pointer == {"format": "test.store", "version": 3, "entry": "entry_001"}
    assert sorted(p.name for p in (tmp_path / "store").iterdir()) == ["entry_001", LATEST_FILE]


def test_crash_leftovers_are_replaced_and_pruned(tmp_path: Path) -> None:
    # Prepare: two committed entries, then what crashes left: a torn entry_003 (renamed but
    # never committed) and a half-written entry_009.partial.
    root = tmp_path / "store"
    store = _store(root)
    store.commit("entry_001", _fill("one"))
    store.commit("entry_002", _fill("two"))
    (root / "entry_003").mkdir()
    (root / "entry_003" / "torn").write_text("")
    (root / "entry_009.partial").mkdir()

    # Execute
    store.commit("entry_003", _fill("three"))
    store.prune(keep=2)

    # Assert: the torn attempt is gone, the committed entry and the newest other stay.
    assert store.latest() == "entry_003"
    assert sorted(p.name for p in (root / "entry_003").iterdir()) == ["data.txt"]
    assert sorted(p.name for p in root.iterdir()) == ["entry_002", "entry_003", LATEST_FILE]
    store.prune(keep=1)
    assert sorted(p.name for p in root.iterdir()) == ["entry_003", LATEST_FILE]


def test_a_foreign_or_broken_pointer_and_a_bad_name_are_refused(tmp_path: Path) -> None:
    root = tmp_path / "store"
    root.mkdir()
    store = _store(root)
    write_atomic(root / LATEST_FILE, b'{"format": "other", "version": 3, "entry": "entry_001"}')
    with pytest.raises(StoreError, match=r"not a test\.store v3 pointer"):
        store.latest()
    write_atomic(root / LATEST_FILE, b"{torn")
    with pytest.raises(StoreError, match="unreadable"):
        store.latest()
    with pytest.raises(ValueError, match="not a name"):
        store.commit("../elsewhere", _fill("x"))
