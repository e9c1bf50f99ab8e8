import os
import subprocess
import sys

from fl_swarm_msgs_py.isolation import (
    FIRST_DOMAIN_ID,
    LAST_DOMAIN_ID,
    claim_free_domain_id,
    localhost_ros_environment,
)


def test_claims_are_exclusive_while_held_and_reusable_after_release():
    first = claim_free_domain_id()
    second = claim_free_domain_id()
    assert first.domain_id != second.domain_id
    assert FIRST_DOMAIN_ID <= first.domain_id <= LAST_DOMAIN_ID

    # Another process cannot take the held id.
    code = (
        "import fcntl,sys;"
        f"f=open({str(claim_lock_path(first.domain_id))!r},'w');"
        "fcntl.flock(f,fcntl.LOCK_EX|fcntl.LOCK_NB)"
    )
    held = subprocess.run([sys.executable, "-c", code], capture_output=True)
    assert held.returncode != 0

    first.release()
    released = subprocess.run([sys.executable, "-c", code], capture_output=True)
    assert released.returncode == 0
    second.release()


def claim_lock_path(domain_id):
    from fl_swarm_msgs_py.isolation import LOCK_DIR

    return LOCK_DIR / f"{domain_id}.lock"


def test_environment_is_localhost_only():
    env = localhost_ros_environment(42)
    assert env["ROS_DOMAIN_ID"] == "42"
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


def test_session_fixture_exported_isolation():
    # The root conftest isolates the whole test session before any test runs.
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert FIRST_DOMAIN_ID <= int(os.environ["ROS_DOMAIN_ID"]) <= LAST_DOMAIN_ID
