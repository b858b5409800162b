"""The off-loopback rule (issue 22): binding 0.0.0.0 without TLS exits 2 naming the risk; ``--insecure-http``
serves and says so (banner, ``GET /api/health`` ``"tls": false``); Foxglove and Zenoh stay on loopback unless
``--foxglove-public`` / ``--zenoh-public``, and then TLS only; Zenoh on a ``tls/`` endpoint is received by a
subscriber in another process that trusts the CA, and not by one that does not. Clients connect through 127.0.0.1.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from tls_support import TlsServe, listeners, serve_exit

#: A Zenoh client in its own process: connects to ENDPOINT trusting CA ("-": no CA), with its certificate CERT and
#: key KEY when given (mutual TLS), prints how many ``wpconsole/workpartner/state`` samples arrived in S seconds,
#: and the last one's tick.
SUBSCRIBER = """
import json, sys, time, zenoh
endpoint, ca, seconds, cert, key = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4], sys.argv[5]
cfg = zenoh.Config()
cfg.insert_json5("mode", '"client"')
cfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
cfg.insert_json5("scouting/multicast/enabled", "false")
if ca != "-":
    cfg.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(ca))
if cert != "-":
    cfg.insert_json5("transport/link/tls/enable_mtls", "true")  # else the client sends no certificate
    cfg.insert_json5("transport/link/tls/connect_certificate", json.dumps(cert))
    cfg.insert_json5("transport/link/tls/connect_private_key", json.dumps(key))
got = []
try:
    session = zenoh.open(cfg)
except zenoh.ZError as exc:
    print(json.dumps({"count": 0, "error": str(exc)}), flush=True)
    sys.exit(0)
sub = session.declare_subscriber("wpconsole/workpartner/state", lambda s: got.append(json.loads(s.payload.to_bytes())))
time.sleep(seconds)
print(json.dumps({"count": len(got), "tick": got[-1]["tick"] if got else None}), flush=True)
session.close()
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def subscribe(
    endpoint: str, ca: Path | None, seconds: float = 3.0, cert: Path | None = None, key: Path | None = None
) -> dict:  # type: ignore[type-arg]
    """Run SUBSCRIBER in its own process; its JSON line."""
    cmd = [sys.executable, "-c", SUBSCRIBER, endpoint, str(ca or "-"), str(seconds), str(cert or "-"), str(key or "-")]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])  # type: ignore[no-any-return]


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (("--host", "0.0.0.0"), ("off loopback", "in clear", "--tls-self-signed", "--insecure-http")),
        (("--host", "0.0.0.0", "--insecure-http", "--foxglove-public"), ("--foxglove-public", "only over TLS")),
        (("--host", "0.0.0.0", "--tls-self-signed", "--zenoh"), ("every interface", "--zenoh-listen")),
        (
            ("--tls-self-signed", "--zenoh", "--zenoh-listen", "tls/0.0.0.0:7447"),
            ("off loopback", "--zenoh-public"),
        ),
        (
            ("--tls-self-signed", "--zenoh", "--zenoh-public", "--zenoh-listen", "tcp/0.0.0.0:7447"),
            ("use a tls/ endpoint",),
        ),
        (("--zenoh", "--zenoh-listen", "tls/127.0.0.1:7447"), ("needs a certificate",)),
        (("--tls-self-signed", "--insecure-http"), ("give one of them",)),
        (("--tls-cert", "x.pem"), ("tls_cert and tls_key go together",)),
    ],
)
def test_exposure_without_tls_exits_2_naming_the_risk(
    tmp_path: Path, args: tuple[str, ...], words: tuple[str, ...]
) -> None:
    rc, out = serve_exit(tmp_path, *args)
    assert rc == 2, out
    assert "wpconsole serve: error:" in out
    for w in words:
        assert w in out, (w, out)
    assert "operator token:" not in out and "REST + WebSocket" not in out  # nothing was served


def test_insecure_http_serves_off_loopback_and_says_so(tmp_path: Path) -> None:
    srv = TlsServe(tmp_path, "--host", "0.0.0.0", "--insecure-http")
    try:
        out = "".join(srv.output)
        assert srv.scheme == "http" and srv.ca_path is None
        assert "WARNING" in out and "plain HTTP on 0.0.0.0 (--insecure-http)" in out and "unencrypted" in out
        health = srv.client.get("/api/health")
        assert health.status_code == 200 and health.json()["tls"] is False
        assert "strict-transport-security" not in health.headers
        assert listeners(srv.port) == {"0.0.0.0"}
        fox = int(out.split("Foxglove:         ws://127.0.0.1:")[1].split()[0])  # Foxglove stayed on loopback
        assert listeners(fox) == {"127.0.0.1"}
    finally:
        srv.p.terminate()
        srv.finish()


def test_zenoh_over_tls_reaches_a_subscriber_in_another_process_that_trusts_the_ca(tmp_path: Path) -> None:
    port = free_port()
    srv = TlsServe(
        tmp_path, "--host", "0.0.0.0", "--tls-self-signed", "--zenoh", "--zenoh-public",
        "--zenoh-listen", f"tls/0.0.0.0:{port}", "--no-foxglove",
    )  # fmt: skip
    try:
        assert srv.ca_path is not None
        assert listeners(port) == {"0.0.0.0"}
        trusted = subscribe(f"tls/127.0.0.1:{port}", srv.ca_path)
        assert trusted["count"] >= 20, trusted  # 50 Hz for 3 s: at least 20 even on a loaded machine
        assert trusted["tick"] > 0
        stranger = subscribe(f"tls/127.0.0.1:{port}", None, seconds=1.5)  # the system's CAs only
        assert stranger["count"] == 0, stranger
        plain = subscribe(f"tcp/127.0.0.1:{port}", None, seconds=1.5)  # plain TCP to the TLS endpoint
        assert plain["count"] == 0, plain
    finally:
        srv.p.terminate()
        srv.finish()
