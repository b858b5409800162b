"""``wpconsole serve --host 0.0.0.0 --tls-self-signed`` (issue 22): clients that trust the generated CA get the
state and the stream on one HTTPS port; a client that does not trust it fails the handshake; plain HTTP to the
TLS port gets no data; the certificate names the SANs; TLS 1.2 is the lowest version offered; HSTS on responses;
Foxglove stays on loopback (``wss://``) and is received by a client trusting the CA; the key files are 0600 and
reused across a restart. The server binds 0.0.0.0; every client connects through 127.0.0.1.
"""

from __future__ import annotations

import json
import socket
import ssl
import stat
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest
import websockets
from cryptography import x509
from foxglove_client import receive
from tls_support import TlsServe, listeners, openssl_connects
from websockets.sync.client import connect

from server.console.tls import cert_sans

SANS = ("console.lab.example", "127.0.0.1", "localhost")


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TlsServe]:
    tmp = tmp_path_factory.mktemp("tls")
    sans = [a for n in SANS for a in ("--tls-san", n)]
    s = TlsServe(tmp, "--host", "0.0.0.0", "--tls-self-signed", *sans, "--watchdog-s", "5")
    try:
        yield s
    finally:
        s.p.terminate()
        s.finish()


def test_a_client_trusting_the_ca_gets_health_state_and_hsts(srv: TlsServe) -> None:
    assert srv.scheme == "https" and srv.ca_path is not None
    health = srv.client.get("/api/health")
    assert health.status_code == 200 and health.json()["tls"] is True
    assert health.headers["strict-transport-security"].startswith("max-age=")
    state = srv.get("/api/state")
    assert state.status_code == 200, state.text
    assert state.json()["tick"] > 0
    assert "wss://127.0.0.1:" in "".join(srv.output)  # Foxglove on loopback: no --foxglove-public


def test_the_websocket_stream_over_wss(srv: TlsServe) -> None:
    url = f"wss://127.0.0.1:{srv.port}/api/ws?rate_hz=50"
    with connect(url, ssl=srv.trusting(), additional_headers=srv.h()) as ws:
        msgs = [json.loads(ws.recv(timeout=5.0)) for _ in range(10)]
    ticks = [m["tick"] for m in msgs]
    assert ticks == sorted(ticks) and ticks[-1] > ticks[0], ticks


def test_a_client_not_trusting_the_ca_fails_the_handshake(srv: TlsServe) -> None:
    with pytest.raises(httpx.ConnectError, match="CERTIFICATE_VERIFY_FAILED"):
        httpx.get(f"{srv.url}/api/health", verify=ssl.create_default_context())  # the system's CAs only
    with (
        pytest.raises(ssl.SSLCertVerificationError),
        connect(f"wss://127.0.0.1:{srv.port}/api/ws", ssl=ssl.create_default_context(), open_timeout=5),
    ):
        pass


def test_plain_http_to_the_tls_port_gets_no_data(srv: TlsServe) -> None:
    with socket.create_connection(("127.0.0.1", srv.port), timeout=5.0) as s:
        auth = srv.h()["Authorization"]
        s.sendall(f"GET /api/state HTTP/1.1\r\nHost: x\r\nAuthorization: {auth}\r\n\r\n".encode())
        got = b""
        try:
            while chunk := s.recv(65536):
                got += chunk
        except (ConnectionResetError, TimeoutError):
            pass
    assert b'"tick"' not in got and b"200 OK" not in got, got[:200]


def test_the_certificate_names_the_sans_and_the_banner_its_ca(srv: TlsServe) -> None:
    ctx = srv.trusting()
    raw = socket.create_connection(("127.0.0.1", srv.port), timeout=5.0)
    with ctx.wrap_socket(raw, server_hostname="console.lab.example") as tls:  # a SAN: the name matches
        der = tls.getpeercert(binary_form=True)
        version = tls.version()
    assert der is not None and version in ("TLSv1.2", "TLSv1.3")
    cert = x509.load_der_x509_certificate(der)
    assert set(cert_sans(cert)) == set(SANS)
    ca = x509.load_pem_x509_certificate(srv.ca_path.read_bytes())  # type: ignore[union-attr]
    assert cert.issuer == ca.subject
    assert srv.ca_sha256 == ca.fingerprint(ca.signature_hash_algorithm).hex(":").upper()  # type: ignore[arg-type]
    with (
        pytest.raises(ssl.SSLCertVerificationError),  # a name it does not carry
        socket.create_connection(("127.0.0.1", srv.port), timeout=5.0) as raw2,
    ):
        ctx.wrap_socket(raw2, server_hostname="elsewhere.example").close()


def test_tls_1_2_is_the_lowest_version_offered(srv: TlsServe) -> None:
    got12, out12 = openssl_connects(srv.port, "-tls1_2")
    got11, out11 = openssl_connects(srv.port, "-tls1_1")
    got10, out10 = openssl_connects(srv.port, "-tls1")
    assert got12 == "TLSv1.2", out12
    assert got11 is None and "New, (NONE), Cipher is (NONE)" in out11, out11
    assert got10 is None and "New, (NONE), Cipher is (NONE)" in out10, out10


def test_the_key_files_are_0600(srv: TlsServe) -> None:
    assert srv.ca_path is not None
    tls_dir = srv.ca_path.parent
    for name in ("ca.key", "server.key"):
        assert stat.S_IMODE((tls_dir / name).stat().st_mode) == 0o600, name
    assert stat.S_IMODE(tls_dir.stat().st_mode) == 0o700


def test_foxglove_stays_on_loopback_and_speaks_wss_to_a_client_trusting_the_ca(
    srv: TlsServe, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = "".join(srv.output)
    port = int(out.split("Foxglove:         wss://127.0.0.1:")[1].split()[0])
    assert listeners(port) == {"127.0.0.1"}
    assert listeners(srv.port) == {"0.0.0.0"}
    with pytest.raises((ssl.SSLCertVerificationError, OSError, websockets.InvalidHandshake)):
        receive(f"wss://127.0.0.1:{port}", ("/state",), 0.5)  # the system's CAs: refused
    monkeypatch.setenv("SSL_CERT_FILE", str(srv.ca_path))  # websockets' default context then trusts the CA
    got = receive(f"wss://127.0.0.1:{port}", ("/state",), 1.5)
    assert len(got.messages["/state"]) >= 5, len(got.messages["/state"])


def test_the_certificate_is_reused_across_a_restart(srv: TlsServe, tmp_path: Path) -> None:
    from server.console.tls import self_signed

    assert srv.ca_path is not None
    before = {p.name: p.read_bytes() for p in srv.ca_path.parent.iterdir()}
    again = self_signed(srv.ca_path.parent, SANS)  # what the next `serve` with the same settings does
    assert {p.name: p.read_bytes() for p in srv.ca_path.parent.iterdir()} == before
    assert again.spki_sha256_b64 == srv.spki and again.ca_sha256 == srv.ca_sha256
    other = tmp_path / "tls"
    changed = self_signed(other, SANS)
    renamed = self_signed(other, (*SANS, "second.lab.example"))  # a new SAN: a new server cert, the same CA
    assert renamed.ca_sha256 == changed.ca_sha256 and renamed.spki_sha256_b64 != changed.spki_sha256_b64
