from fl_swarm_agent.run_log import CsvLog, EpisodeRecord, TransferRecord, read_records


def episode(index: int) -> EpisodeRecord:
    return EpisodeRecord(
        robot_id=2,
        episode=index,
        reward=-12.5 + index,
        steps=100 + index,
        outcome="collision",
        sim_time_s=10.0,
        wall_time_s=3.25,
        bytes_sent=1000 * index,
        bytes_received=0,
    )


def test_records_round_trip_with_their_types(tmp_path):
    path = tmp_path / "run" / "episodes.csv"
    with CsvLog(path, EpisodeRecord) as log:
        log.write(episode(0))
        log.write(episode(1))
    assert list(read_records(path, EpisodeRecord)) == [episode(0), episode(1)]


def test_a_resumed_log_appends_without_a_second_header(tmp_path):
    path = tmp_path / "episodes.csv"
    with CsvLog(path, EpisodeRecord) as log:
        log.write(episode(0))
    with CsvLog(path, EpisodeRecord) as log:
        log.write(episode(1))
    assert path.read_text().count("robot_id") == 1
    assert [r.episode for r in read_records(path, EpisodeRecord)] == [0, 1]


def test_rows_are_on_disk_before_close(tmp_path):
    path = tmp_path / "communication.csv"
    log = CsvLog(path, TransferRecord)
    log.write(TransferRecord(1.5, 0, "up", "model_upload", 3, 1_100_000))
    # Another reader sees the row while the writer is still open (a crash would keep it).
    assert [r.bytes for r in read_records(path, TransferRecord)] == [1_100_000]
    log.close()


def test_a_torn_last_line_is_skipped(tmp_path):
    path = tmp_path / "episodes.csv"
    with CsvLog(path, EpisodeRecord) as log:
        log.write(episode(0))
    with open(path, "a") as file:
        file.write("2,1,-3.0")  # killed mid-row
    assert [r.episode for r in read_records(path, EpisodeRecord)] == [0]
