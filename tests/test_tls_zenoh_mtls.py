"""Zenoh over mutual TLS (issue 22): ``serve --zenoh-client-ca CA`` makes its ``tls/`` listen endpoint ask every
subscriber for a certificate of that CA. A subscriber in another process with one receives the state; one that
trusts the server but has no certificate, or one of another CA, receives nothing; the option without a ``tls/``
listen endpoint exits 2. Clients connect through 127.0.0.1.
"""

from __future__ import annotations

import datetime
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID
from test_tls_exposure import free_port, subscribe
from tls_support import TlsServe, serve_exit


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _issued(
    subject: str, issuer: x509.Name | None, key: ec.EllipticCurvePrivateKey, signer: object
) -> x509.Certificate:
    now = datetime.datetime.now(datetime.UTC)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)])
    b = (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(issuer or name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=2))
    )
    if issuer is None:
        b = b.add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        b = b.add_extension(x509.KeyUsage(False, False, False, False, False, True, True, False, False), critical=True)
    else:
        b = b.add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        b = b.add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH]), critical=False)
        b = b.add_extension(x509.SubjectAlternativeName([x509.DNSName(subject)]), critical=False)
    return b.sign(signer, hashes.SHA256())  # type: ignore[arg-type]


def client_ca(directory: Path, name: str) -> tuple[Path, Path, Path]:
    """A client CA and one client certificate of it in ``directory``: (ca.pem, client.pem, client.key)."""
    directory.mkdir(parents=True)
    ca_key, key = ec.generate_private_key(ec.SECP256R1()), ec.generate_private_key(ec.SECP256R1())
    ca = _issued(f"{name} CA", None, ca_key, ca_key)
    cert = _issued(f"{name}-subscriber", ca.subject, key, ca_key)
    paths = (directory / "ca.pem", directory / "client.pem", directory / "client.key")
    paths[0].write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    paths[1].write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    paths[2].write_bytes(_pem_key(key))
    return paths


def test_mutual_tls_lets_only_a_subscriber_with_a_certificate_of_the_client_ca_in(tmp_path: Path) -> None:
    lab_ca, lab_cert, lab_key = client_ca(tmp_path / "lab", "lab")
    _, other_cert, other_key = client_ca(tmp_path / "other", "other")
    port = free_port()
    srv = TlsServe(
        tmp_path / "rec", "--host", "0.0.0.0", "--tls-self-signed", "--zenoh", "--zenoh-public",
        "--zenoh-listen", f"tls/0.0.0.0:{port}", "--zenoh-client-ca", str(lab_ca), "--no-foxglove",
    )  # fmt: skip
    try:
        assert srv.ca_path is not None
        member = subscribe(f"tls/127.0.0.1:{port}", srv.ca_path, 3.0, lab_cert, lab_key)
        assert member["count"] >= 20, member  # 50 Hz for 3 s: at least 20 on a loaded machine
        anonymous = subscribe(f"tls/127.0.0.1:{port}", srv.ca_path, 1.5)
        assert anonymous["count"] == 0, anonymous
        stranger = subscribe(f"tls/127.0.0.1:{port}", srv.ca_path, 1.5, other_cert, other_key)
        assert stranger["count"] == 0, stranger
    finally:
        srv.p.terminate()
        srv.finish()


def test_a_client_ca_without_a_tls_listen_endpoint_exits_2(tmp_path: Path) -> None:
    lab_ca, _, _ = client_ca(tmp_path / "lab", "lab")
    code, err = serve_exit(
        tmp_path, "--zenoh", "--zenoh-listen", "tcp/127.0.0.1:7447", "--zenoh-client-ca", str(lab_ca)
    )
    assert code == 2 and "--zenoh-client-ca" in err and "tls/" in err, err
