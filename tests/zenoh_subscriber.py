"""A Zenoh subscriber process for the tests and the bench: ``python tests/zenoh_subscriber.py ENDPOINT PREFIX S``.

Connects to ENDPOINT (e.g. ``tcp/127.0.0.1:7447``), subscribes to PREFIX/state and PREFIX/events, asks the
queryable PREFIX/config and the liveliness PREFIX/alive, prints ``ready``, collects for S seconds (or, with
S = 0, until stdin closes) and prints one JSON line: the /state samples' ``t_s``, ``tick`` and the time they
arrived here (monotonic [s]), the events, the config and the liveliness keys.
"""

from __future__ import annotations

import json
import sys
import threading
import time

import zenoh


def main(endpoint: str, prefix: str, duration_s: float) -> int:
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"client"')
    cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    states: list[tuple[float, int, float]] = []
    events: list[dict] = []  # type: ignore[type-arg]
    lock = threading.Lock()

    def on_state(sample: zenoh.Sample) -> None:
        msg = json.loads(sample.payload.to_bytes())
        with lock:
            states.append((msg["t_s"], msg["tick"], time.monotonic()))

    def on_event(sample: zenoh.Sample) -> None:
        with lock:
            events.append(json.loads(sample.payload.to_bytes()))

    with zenoh.open(cfg) as session:
        subs = [session.declare_subscriber(f"{prefix}/state", on_state)]
        subs.append(session.declare_subscriber(f"{prefix}/events", on_event))
        config = [json.loads(r.ok.payload.to_bytes()) for r in session.get(f"{prefix}/config") if r.ok is not None]
        alive = [str(r.ok.key_expr) for r in session.liveliness().get(f"{prefix}/alive") if r.ok is not None]
        print("ready", flush=True)
        if duration_s > 0:
            time.sleep(duration_s)
        else:
            sys.stdin.read()
        with lock:
            out = {"states": list(states), "events": list(events), "config": config, "alive": alive}
        del subs
    print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1], sys.argv[2], float(sys.argv[3])))
