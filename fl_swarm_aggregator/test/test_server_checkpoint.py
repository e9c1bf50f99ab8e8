"""Server checkpoints and node parameters, without ROS: round trips, crash leftovers, refusals."""

from __future__ import annotations

import csv
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from fl_swarm_agent.budget import model_tensors
from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.durable import LATEST_FILE
from fl_swarm_aggregator.aggregator_config import AggregatorConfigError, AggregatorParams
from fl_swarm_aggregator.server_checkpoint import (
    LEDGER_FIELDS,
    REJECTION_FIELDS,
    CheckpointError,
    CsvJournal,
    ServerCheckpointer,
    ServerLedger,
    checkpoint_name,
    read_journal,
)
from fl_swarm_aggregator.strategies import ServerStrategy, make_server_strategy
from fl_swarm_msgs_py.wire import (
    ExperienceDownload,
    ExperienceUpload,
    GlobalModel,
    Message,
    ModelUpload,
    RoundStatus,
    encode,
)

MakeConfig = Callable[..., AgentConfig]


def uploads(config: AgentConfig, round_: int, *, seed: int = 0) -> list[Message]:
    """One upload per robot for ``round_`` of the configured strategy, seeded values."""
    rng = np.random.default_rng(seed + 10 * round_)
    net = config.network
    out: list[Message] = []
    for robot in range(config.training.num_robots):
        if config.federated.strategy == "flddpg":
            tensors = {
                name: rng.normal(size=array.shape).astype(np.float32)
                for name, array in model_tensors(config).items()
            }
            out.append(
                ModelUpload(
                    robot_id=robot,
                    round=round_,
                    strategy="flddpg",
                    tensors=tensors,
                    num_samples=10,
                    metrics={},
                )
            )
        else:
            n = 12
            tensors = {
                "obs": rng.uniform(size=(n, net.obs_dim)).astype(np.float32),
                "action": rng.uniform(size=(n, net.action_dim)).astype(np.float32),
                "reward": rng.normal(size=n).astype(np.float32),
                "next_obs": rng.uniform(size=(n, net.obs_dim)).astype(np.float32),
                "done": rng.uniform(size=n) < 0.2,
            }
            out.append(ExperienceUpload(robot_id=robot, round=round_, tensors=tensors))
    return out


def run_round(server: ServerStrategy, messages: list[Message]) -> list[Message]:
    out: list[Message] = []
    for message in messages:
        out += server.handle(message, 0.0)
    return out


def server(config: AgentConfig) -> ServerStrategy:
    fed = config.federated
    ledger = ServerLedger(budget_bytes=fed.budget_bytes, scope=fed.budget_scope)
    return make_server_strategy(config, ledger=ledger)


def downloads(out: list[Message]) -> list[GlobalModel | ExperienceDownload]:
    return [m for m in out if isinstance(m, GlobalModel | ExperienceDownload)]


@pytest.mark.parametrize("strategy", ["flddpg", "snddpg", "seddpg"])
def test_restored_server_continues_exactly_like_the_original(
    make_config: MakeConfig, tmp_path: Path, strategy: str
) -> None:
    # Prepare: round 1 closed, a refused upload counted, checkpointed.
    config = make_config(
        federated={"strategy": strategy, "min_participants": 2},
        training={"num_robots": 2},
    )
    original = server(config)
    out = run_round(original, uploads(config, 1))
    (first,) = downloads(out)
    original.handle_bytes(b"garbage", 0.0)
    checkpointer = ServerCheckpointer(tmp_path)
    path = checkpointer.save(original, last_download=encode(first), last_status=encode(out[-1]))

    # Execute
    restored = server(config)
    info = checkpointer.load(restored)
    next_original = downloads(run_round(original, uploads(config, 2)))
    next_restored = downloads(run_round(restored, uploads(config, 2)))

    # Assert
    assert path.name == "round_000001" and info.name == "round_000001"
    assert info.next_round == 2 and info.pending == ()
    assert info.last_download == encode(first)
    assert restored.rejected() == {"wire_bad_magic": 1}
    assert restored.collector.current_round == 3
    assert restored.ledger is not None and original.ledger is not None
    assert restored.ledger.rows() == original.ledger.rows()
    assert restored.ledger.spent(0) == original.ledger.spent(0) > 0
    (a,), (b,) = next_original, next_restored
    assert a.round == b.round == 2
    assert a.tensors.keys() == b.tensors.keys()
    for name in a.tensors:
        np.testing.assert_array_equal(a.tensors[name], b.tensors[name], err_msg=name)


def test_snddpg_checkpoint_holds_the_trained_learner(make_config: MakeConfig, tmp_path: Path):
    # Prepare
    config = make_config(
        federated={"strategy": "snddpg", "min_participants": 2}, training={"num_robots": 2}
    )
    original = server(config)
    run_round(original, uploads(config, 1))
    run_round(original, uploads(config, 2))
    ServerCheckpointer(tmp_path).save(original)

    # Execute
    restored = server(config)
    ServerCheckpointer(tmp_path).load(restored)

    # Assert
    learner, twin = original.learner, restored.learner  # type: ignore[attr-defined]
    assert learner.updates > 0 and twin.counters() == learner.counters()
    weights, again = learner.get_weights(), twin.get_weights()
    assert all(np.array_equal(weights[k], again[k]) for k in weights)
    assert len(restored.shared_memory) == 48  # type: ignore[attr-defined]


def test_a_torn_attempt_leaves_the_committed_checkpoint_and_is_replaced(
    make_config: MakeConfig, tmp_path: Path
) -> None:
    # Prepare: round 1 committed; a crash left a partial and a renamed-but-uncommitted round 2.
    config = make_config(federated={"min_participants": 2}, training={"num_robots": 2})
    original = server(config)
    run_round(original, uploads(config, 1))
    checkpointer = ServerCheckpointer(tmp_path)
    checkpointer.save(original)
    (tmp_path / "round_000002.partial").mkdir()
    (tmp_path / "round_000002.partial" / "state.json").write_text("{tor")
    (tmp_path / "round_000002").mkdir()

    # Execute
    restored = server(config)
    info = checkpointer.load(restored)
    run_round(restored, uploads(config, 2))
    checkpointer.save(restored)

    # Assert
    assert info.name == "round_000001" and info.next_round == 2
    assert checkpointer.latest() == "round_000002"
    assert not (tmp_path / "round_000002.partial").exists()
    assert (
        json.loads((tmp_path / "round_000002" / "state.json").read_text())["collector"][
            "current_round"
        ]
        == 3
    )


def test_pending_uploads_of_the_open_round_come_back_and_older_ones_go(
    make_config: MakeConfig, tmp_path: Path
) -> None:
    # Prepare
    config = make_config(federated={"min_participants": 2}, training={"num_robots": 2})
    original = server(config)
    run_round(original, uploads(config, 1))
    checkpointer = ServerCheckpointer(tmp_path)
    checkpointer.save(original)
    stale = encode(uploads(config, 1)[0])
    kept = encode(uploads(config, 2)[1])
    checkpointer.save_pending(1, 0, stale)
    checkpointer.save_pending(2, 1, kept)

    # Execute
    info = checkpointer.load(server(config))

    # Assert
    assert [p.payload for p in info.pending] == [kept]
    assert info.pending[0].message.robot_id == 1 and not info.pending[0].charged
    assert sorted(p.name for p in (tmp_path / "pending").iterdir()) == ["round_000002_robot_1.flsw"]
    original.handle(uploads(config, 2)[0], 0.0)
    original.handle(uploads(config, 2)[1], 0.0)
    checkpointer.save(original)
    assert list((tmp_path / "pending").iterdir()) == []


def test_keeps_the_newest_checkpoints(make_config: MakeConfig, tmp_path: Path) -> None:
    config = make_config(federated={"min_participants": 1}, training={"num_robots": 1})
    strategy = server(config)
    checkpointer = ServerCheckpointer(tmp_path, keep=2)
    for round_ in (1, 2, 3):
        run_round(strategy, uploads(config, round_))
        checkpointer.save(strategy)
    names = sorted(p.name for p in tmp_path.iterdir() if p.is_dir())
    assert names == [checkpoint_name(2), checkpoint_name(3)]
    assert json.loads((tmp_path / LATEST_FILE).read_text())["checkpoint"] == "round_000003"


def test_refuses_an_open_round_a_missing_or_foreign_checkpoint(
    make_config: MakeConfig, tmp_path: Path
) -> None:
    config = make_config(federated={"min_participants": 2}, training={"num_robots": 2})
    strategy = server(config)
    checkpointer = ServerCheckpointer(tmp_path)
    with pytest.raises(CheckpointError, match="no committed checkpoint"):
        checkpointer.load(strategy)
    strategy.handle(uploads(config, 1)[0], 0.0)
    with pytest.raises(CheckpointError, match="checkpoint between rounds"):
        checkpointer.save(strategy)
    strategy.handle(uploads(config, 1)[1], 0.0)
    checkpointer.save(strategy)

    other_strategy = make_config(
        federated={"strategy": "seddpg", "min_participants": 2}, training={"num_robots": 2}
    )
    with pytest.raises(CheckpointError, match="strategy 'flddpg', this server 'seddpg'"):
        checkpointer.load(server(other_strategy))
    other_network = make_config(
        network={"hidden_sizes": [8, 8]},
        federated={"min_participants": 2},
        training={"num_robots": 2},
    )
    with pytest.raises(CheckpointError, match="network"):
        checkpointer.load(server(other_network))
    (tmp_path / LATEST_FILE).write_text('{"format": "something else"}')
    with pytest.raises(CheckpointError, match="pointer"):
        checkpointer.latest()


def test_ledger_rows_restore_totals_and_refuse_rows_that_do_not_add_up(
    make_config: MakeConfig, tmp_path: Path
) -> None:
    # Prepare
    config = make_config(
        federated={"min_participants": 2, "budget_bytes": 10**9}, training={"num_robots": 2}
    )
    strategy = server(config)
    run_round(strategy, uploads(config, 1))
    ledger = strategy.ledger
    assert isinstance(ledger, ServerLedger)
    rows = ledger.rows()

    # Execute
    twin = ServerLedger(budget_bytes=10**9)
    twin.load_rows(rows)
    csv_path = tmp_path / "server_ledger.csv"
    log = CsvJournal(csv_path, LEDGER_FIELDS, rows[:2])
    log.append(ledger.rows_since(2))
    log.close()
    ledger.write_csv(tmp_path / "reference.csv")

    # Assert
    assert len(twin) == len(rows) == 4
    assert twin.totals() == ledger.totals()
    assert twin.remaining(1) == ledger.remaining(1) < 10**9
    assert csv_path.read_text() == (tmp_path / "reference.csv").read_text()
    with open(csv_path, newline="") as stream:
        assert [row["direction"] for row in csv.DictReader(stream)] == ["up", "up", "down", "down"]
    tampered = [dict(row) for row in rows]
    tampered[1]["bytes"] = 1
    with pytest.raises(CheckpointError, match="does not add up"):
        ServerLedger().load_rows(tampered)


def test_round_status_payload_is_validated_on_load(make_config: MakeConfig, tmp_path: Path):
    config = make_config(federated={"min_participants": 1}, training={"num_robots": 1})
    strategy = server(config)
    run_round(strategy, uploads(config, 1))
    checkpointer = ServerCheckpointer(tmp_path)
    status = RoundStatus(round=2, state="aggregated", expected=(0,), received=())
    checkpointer.save(strategy, last_status=encode(status)[:-3])
    with pytest.raises(CheckpointError, match=r"status\.flsw"):
        checkpointer.load(server(config))


def test_journals_restore_what_happened_after_the_checkpoint(
    make_config: MakeConfig, tmp_path: Path
) -> None:
    # Prepare: round 1 checkpointed; then a kept upload, a late one, garbage; journals as the
    # node writes them, the last line torn by a crash.
    config = make_config(federated={"min_participants": 2}, training={"num_robots": 2})
    original = server(config)
    run_round(original, uploads(config, 1))
    checkpointer = ServerCheckpointer(tmp_path / "aggregator")
    checkpointer.save(original)
    assert original.ledger is not None
    saved_rows = original.ledger.rows()
    kept = uploads(config, 2)[0]
    checkpointer.save_pending(2, 0, encode(kept))
    original.handle(kept, 0.0)
    original.handle(uploads(config, 1)[1], 0.0)  # late: refused, not charged
    original.handle_bytes(b"garbage", 0.0)
    ledger_csv = tmp_path / "server_ledger.csv"
    CsvJournal(ledger_csv, LEDGER_FIELDS, original.ledger.rows()).close()
    with open(ledger_csv, "a") as stream:
        stream.write("7,1,up,flddpg,model_up")
    rejections = [
        {"seq": 1, "reason": "late", "detail": "robot 1: round 1 is closed"},
        {"seq": 2, "reason": "wire_bad_magic", "detail": "garbage"},
    ]
    rejection_csv = tmp_path / "rejections.csv"
    rows = [{**dict.fromkeys(REJECTION_FIELDS, -1), **row} for row in rejections]
    CsvJournal(rejection_csv, REJECTION_FIELDS, rows).close()

    # Execute
    restored = server(config)
    info = checkpointer.load(
        restored,
        ledger_journal=read_journal(ledger_csv, LEDGER_FIELDS),
        rejection_journal=read_journal(rejection_csv, REJECTION_FIELDS),
    )

    # Assert
    assert info.journal_problems == ()
    assert info.recovered_charges == 1 and info.recovered_rejections == 2
    assert restored.ledger is not None and restored.ledger.rows() == original.ledger.rows()
    assert list(info.ledger_rows) == original.ledger.rows()
    assert restored.rejected() == original.rejected() == {"late": 1, "wire_bad_magic": 1}
    assert [(p.message.robot_id, p.charged) for p in info.pending] == [(0, True)]
    assert len(saved_rows) == 4


def test_a_journal_that_disagrees_with_the_checkpoint_is_not_used(
    make_config: MakeConfig, tmp_path: Path
) -> None:
    config = make_config(federated={"min_participants": 1}, training={"num_robots": 1})
    strategy = server(config)
    run_round(strategy, uploads(config, 1))
    checkpointer = ServerCheckpointer(tmp_path)
    checkpointer.save(strategy)
    assert strategy.ledger is not None
    foreign = [{k: str(v) for k, v in row.items()} for row in strategy.ledger.rows()]
    foreign[0]["bytes"] = "1"

    restored = server(config)
    info = checkpointer.load(restored, ledger_journal=foreign)

    assert info.recovered_charges == 0
    assert "does not start with the checkpoint's" in info.journal_problems[0]
    assert restored.ledger is not None and restored.ledger.rows() == strategy.ledger.rows()


# ---------------------------------------------------------------------------------------------
# Parameters.


def test_parameters_build_the_learning_config(tmp_path: Path) -> None:
    config_file = tmp_path / "agent.yaml"
    config_file.write_text("federated:\n  strategy: seddpg\ntraining:\n  num_robots: 3\n")
    params = AggregatorParams.from_values(
        {
            "config_file": str(config_file),
            "overrides": ["training.num_robots=2", "network.hidden_sizes=[16, 16]"],
        }
    )
    config = params.agent_config()
    assert config.federated.strategy == "seddpg"
    assert config.training.num_robots == 2
    assert config.network.hidden_sizes == (16, 16)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"poll_period_s": 0.0}, "parameter 'poll_period_s' must be a finite number > 0"),
        ({"status_period_s": float("nan")}, "parameter 'status_period_s'"),
        ({"resume": True}, "'run_dir' is empty"),
        ({"overrides": ["federated.strategy"]}, "must look like 'section.key=value'"),
        ({"overrides": "federated.strategy=flddpg"}, "must be a list of strings"),
        ({"verbose": True}, "unknown parameter"),
        ({"max_payload_bytes": 0}, "parameter 'max_payload_bytes' must be >= 1"),
    ],
)
def test_bad_parameters_are_named(values: dict[str, object], message: str) -> None:
    with pytest.raises(AggregatorConfigError, match=message.replace("(", r"\(")):
        AggregatorParams.from_values(values)


@pytest.mark.parametrize(
    ("values", "message"),
    [
        (
            {"overrides": ["federated.nope=1"]},
            "parameter 'overrides': unknown key 'federated.nope'",
        ),
        ({"overrides": ["federated.strategy=fedprox"]}, r"parameter 'overrides'.*fedprox"),
        ({"config_file": "/nonexistent/agent.yaml"}, "parameter 'config_file'"),
    ],
)
def test_bad_learning_configs_are_named(values: dict[str, object], message: str) -> None:
    params = AggregatorParams.from_values(values)
    with pytest.raises(AggregatorConfigError, match=message):
        params.agent_config()
