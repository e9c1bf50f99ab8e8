"""Model uploads over a real constrained link: rate limit and random loss between namespaces.

A robot namespace sends paper-size ``ModelUpload`` s (float32, 2.22 MB) to an aggregator
namespace over one veth link shaped by ``tests/netns.py`` (tbf rate on both directions, nft
per-frame random loss on both ingresses), by two schemes:

- ``dds``: one ``UInt8MultiArray`` per upload with today's ``FEDERATED_QOS`` (reliable,
  KEEP_LAST 16). Nothing tells the sender whether it arrived; a scenario waits up to its
  timeout for the upload.
- ``chunked``: ``fl_swarm_msgs_py.transfer_ros`` (1.2 kB best-effort chunks, selective acks,
  retransmission with backoff, a deadline after which the sender reports the upload failed).

Per scenario: rate, loss, payload bytes, wire bytes (veth tx_bytes of both namespaces: data,
repairs, acks, discovery), delivered / lost / reported failed, latency p50 / p95 from publish to
intact decode. Two cores shared with a training run and other work: figures are pessimistic
(Python per-chunk cost, scheduling delays); the load average is recorded.

    python benchmarks/bench_links.py [--quick] [--schemes dds,chunked]

Needs root (network namespaces); prints a table and writes benchmarks/results/links.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "fl_swarm_msgs_py"))

import netns  # noqa: E402

from fl_swarm_msgs_py.isolation import isolate_ros_environment  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "links.json"

# (scheme, rate Mbit/s, loss %, uploads, encoding, deadline s, timeout s)
SCENARIOS = (
    ("dds", 8.0, 0, 1, "float32", 0.0, 60.0),
    ("dds", 8.0, 5, 3, "float32", 0.0, 90.0),
    ("dds", 1.0, 0, 1, "float32", 0.0, 60.0),
    ("dds", 1.0, 5, 1, "float32", 0.0, 90.0),
    ("chunked", 8.0, 0, 3, "float32", 30.0, 120.0),
    ("chunked", 8.0, 5, 3, "float32", 30.0, 120.0),
    ("chunked", 1.0, 0, 1, "float32", 60.0, 90.0),
    ("chunked", 1.0, 5, 10, "float32", 60.0, 700.0),
    ("chunked", 1.0, 5, 10, "int8", 20.0, 300.0),
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--schemes", default="dds,chunked")
    parser.add_argument("--quick", action="store_true", help="one upload per scenario")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    reason = netns.unavailable_reason()
    if reason is not None:
        print(f"bench_links: skipped: {reason}")
        return 0
    claim = isolate_ros_environment()
    schemes = set(args.schemes.split(","))
    load_start = os.getloadavg()
    rows = []
    for scheme, rate, loss, count, encoding, deadline, timeout in SCENARIOS:
        if scheme not in schemes:
            continue
        count = 1 if args.quick else count
        with netns.point_to_point(rate_mbit=rate, loss_percent=loss) as link:
            row = netns.measure_uploads(
                link,
                scheme=scheme,
                count=count,
                encoding=encoding,
                deadline_s=deadline or timeout,
                timeout_s=timeout,
            )
        rows.append(row)
        print(_line(row), flush=True)
    claim.release()
    result = {
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_start": load_start,
        "load_average_end": os.getloadavg(),
        "note": "2 cores shared with a training run: pessimistic",
        "scenarios": rows,
    }
    if not args.quick:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.out}")
    return 0


def _line(row: dict[str, object]) -> str:
    wire = sum(row["wire_bytes"].values())  # type: ignore[attr-defined]
    p50, p95 = row["latency_p50_s"], row["latency_p95_s"]
    fmt = lambda x: "-" if x is None else f"{x:.1f}"  # noqa: E731
    return (
        f"{row['scheme']:8s} {row['rate_mbit']:4.0f} Mbit/s {row['loss_percent']:2d} % "
        f"{row['encoding']:7s} payload {row['payload_bytes']:>8} B x{row['uploads']:<2} "
        f"wire {wire / 1e6:7.2f} MB ({row['wire_over_payload']}x) "
        f"delivered {row['delivered']}/{row['uploads']} failed-reported {row['reported_failed']} "
        f"unreported-loss {row['unreported_losses']} p50 {fmt(p50)} s p95 {fmt(p95)} s "
        f"({row['elapsed_s']} s)"
    )


if __name__ == "__main__":
    sys.exit(main())
