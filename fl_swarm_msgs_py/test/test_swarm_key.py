"""The swarm key file: what is refused, what is warned about, and that it authenticates."""

from __future__ import annotations

import pytest

from fl_swarm_msgs_py import wire
from fl_swarm_msgs_py.swarm_key import SwarmKeyError, load_swarm_key


def test_a_private_key_file_loads_without_warnings_and_trailing_newlines_are_dropped(tmp_path):
    # Prepare
    path = tmp_path / "swarm.key"
    path.write_bytes(b"0123456789abcdef0123456789abcdef\n")
    path.chmod(0o600)
    # Execute
    loaded = load_swarm_key(path)
    # Assert
    assert loaded.key == b"0123456789abcdef0123456789abcdef"
    assert loaded.warnings == ()


def test_missing_empty_and_directory_keys_are_refused(tmp_path):
    with pytest.raises(SwarmKeyError, match="cannot read"):
        load_swarm_key(tmp_path / "absent.key")
    empty = tmp_path / "empty.key"
    empty.write_bytes(b"\n")
    with pytest.raises(SwarmKeyError, match="empty"):
        load_swarm_key(empty)
    with pytest.raises(SwarmKeyError, match="not a regular file"):
        load_swarm_key(tmp_path)


def test_a_world_readable_or_short_key_is_loaded_with_warnings(tmp_path):
    path = tmp_path / "swarm.key"
    path.write_bytes(b"short")
    path.chmod(0o644)
    loaded = load_swarm_key(path)
    assert loaded.key == b"short"
    assert any("every user" in w for w in loaded.warnings)
    assert any("only 5 bytes" in w for w in loaded.warnings)


def test_only_the_same_key_decodes_a_tagged_payload(tmp_path):
    # Prepare
    path = tmp_path / "swarm.key"
    path.write_bytes(b"k" * 32)
    key = load_swarm_key(path).key
    status = wire.RoundStatus(round=3, state="aggregated", expected=(0, 1), received=(0,))
    # Execute
    tagged = wire.encode(status, auth_key=key)
    # Assert
    assert wire.decode(tagged, auth_key=key) == status
    assert len(tagged) == wire.encoded_size(status, auth_key=key)
    for payload, other in ((tagged, b"x" * 32), (wire.encode(status), key)):
        with pytest.raises(wire.WireFormatError) as failure:
            wire.decode(payload, auth_key=other)
        assert failure.value.reason is wire.RejectReason.AUTH_FAILED
