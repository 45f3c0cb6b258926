"""The lockstep slowdown of ``sma-rig rig --live``, as a user runs it: ``sma-rig rig --frequency
0.25 --cycles 2 --json`` (4,400 steps) without the live view, with it and no viewer, and with
it and a viewer subscribed to the four signals and /diagnostics (the protocol client of the
tests, ``tests/foxglove_client.py``), in alternating rounds; prints every run's wall time (the
run's, from the JSON, and the whole command's) and the ratios of the medians.

    PATH=$PWD/.venv/bin:$PATH ROS_DOMAIN_ID=<id> .venv/bin/python benchmarks/live_slowdown.py 3
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from foxglove_client import try_connect

RUN = ["sma-rig", "rig", "--frequency", "0.25", "--cycles", "2", "--json"]
TOPICS = ("/reference", "/contraction", "/current", "/temperature", "/diagnostics")


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def view(port: int, received: list[int]) -> None:
    """Connect as soon as the server listens, subscribe to everything, read until it closes."""
    deadline = time.monotonic() + 120
    client = None
    while client is None and time.monotonic() < deadline:
        client = try_connect(port)
        if client is None:
            time.sleep(0.02)  # a connection retry
    if client is None:
        return
    while len(client.channels) < len(TOPICS) and time.monotonic() < deadline:
        client.poll(0.5)
    client.subscribe(*TOPICS)
    while not client.closed and time.monotonic() < deadline:
        client.poll(0.5)
    received.append(len(client.messages))


def one(variant: str, folder: Path) -> dict:
    args = [*RUN, "--bag", str(folder / f"{variant}_{time.monotonic_ns()}")]
    received: list[int] = []
    thread = None
    if variant != "without":
        port = free_port()
        args += ["--live", "--live-port", str(port)]
        if variant == "viewer":
            thread = threading.Thread(target=view, args=(port, received), daemon=True)
            thread.start()
    started = time.perf_counter()
    result = subprocess.run(args, capture_output=True, text=True, check=True)
    command_s = time.perf_counter() - started
    if thread is not None:
        thread.join(30)
    summary = json.loads(result.stdout)
    return {"variant": variant, "run_s": summary["wall_time_s"], "command_s": command_s,
            "received": received[0] if received else None}


def main() -> None:
    rounds = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    results: dict[str, list[dict]] = {"without": [], "live": [], "viewer": []}
    with tempfile.TemporaryDirectory() as scratch:
        for _ in range(rounds):
            for variant in results:
                figure = one(variant, Path(scratch))
                results[variant].append(figure)
                print(json.dumps(figure), flush=True)

    def median(variant: str, key: str) -> float:
        values = sorted(r[key] for r in results[variant])
        return values[len(values) // 2]

    base = median("without", "run_s")
    print(json.dumps({f"{v}_run_s_median": median(v, "run_s") for v in results}
                     | {f"{v}_to_without": median(v, "run_s") / base for v in results}
                     | {f"{v}_command_s_median": median(v, "command_s") for v in results}))


if __name__ == "__main__":
    main()
