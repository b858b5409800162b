"""TLS material for the console, its page, Foxglove live and Zenoh: a given certificate, or a self-signed one.

``self_signed(directory, sans)`` keeps a local CA (``ca.pem``, ``ca.key``) and a server certificate signed by it
(``server.pem``, ``server.key``) in ``directory`` (``<settings dir>/tls``; key files 0600). Both are reused
across restarts: the CA always while its files are there, the server certificate while it names the same SANs
and is valid for another ``RENEW_BEFORE_DAYS`` (else a new one from the same CA, so clients keep trusting it).
``given(cert, key, ca)`` describes a certificate from elsewhere. ``server_context`` is the server side's
``ssl.SSLContext`` (TLS 1.2 the lowest version offered), as uvicorn gets it (``server.console.serving``).
"""

from __future__ import annotations

import base64
import datetime
import ipaddress
import os
import socket
import ssl
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

#: The lowest TLS version any listener of the console offers.
MIN_TLS_VERSION = ssl.TLSVersion.TLSv1_2
CA_VALID_DAYS = 3650
SERVER_VALID_DAYS = 397
#: A reused server certificate must stay valid this much longer, else a new one is issued [days].
RENEW_BEFORE_DAYS = 30
CA_NAME = "wpconsole local CA"


@dataclass(frozen=True)
class TlsMaterial:
    """Where the certificate and key are, the CA clients trust (None: a public CA the system trusts), the CA's
    SHA-256 fingerprint (hex pairs), the server key's SPKI SHA-256 (base64, what Chromium's
    ``--ignore-certificate-errors-spki-list`` takes) and the names the certificate carries."""

    cert_path: Path
    key_path: Path
    ca_path: Path | None
    ca_sha256: str | None
    spki_sha256_b64: str
    sans: tuple[str, ...]
    self_signed: bool


def default_sans(host: str) -> tuple[str, ...]:
    """This machine's host name (and its FQDN), localhost, 127.0.0.1, ::1 and ``host`` when it is one address."""
    names = [socket.gethostname(), socket.getfqdn(), "localhost", "127.0.0.1", "::1"]
    if host not in ("", "0.0.0.0", "::"):
        names.append(host)
    return tuple(dict.fromkeys(n.strip("[]") for n in names if n))


def _general_name(name: str) -> x509.GeneralName:
    try:
        return x509.IPAddress(ipaddress.ip_address(name))
    except ValueError:
        return x509.DNSName(name)


def _write_private(path: Path, data: bytes) -> None:
    """``data`` into ``path`` readable by its owner only (0600 from its creation, never wider)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(tmp, 0o600)
    os.replace(tmp, path)


def _key_pem(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8, serialization.NoEncryption()
    )


def _cert_builder(
    subject: str, issuer: x509.Name | None, key: ec.EllipticCurvePrivateKey, days: int
) -> x509.CertificateBuilder:
    now = datetime.datetime.now(datetime.UTC)
    name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, subject)])
    return (
        x509.CertificateBuilder()
        .subject_name(name)
        .issuer_name(issuer or name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
    )


def _new_ca(directory: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    key = ec.generate_private_key(ec.SECP256R1())
    usage = x509.KeyUsage(False, False, False, False, False, True, True, False, False)  # keyCertSign, cRLSign
    cert = (
        _cert_builder(f"{CA_NAME} ({socket.gethostname()})", None, key, CA_VALID_DAYS)
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(usage, critical=True)
        .sign(key, hashes.SHA256())
    )
    _write_private(directory / "ca.key", _key_pem(key))
    (directory / "ca.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
    return cert, key


def _load_ca(directory: Path) -> tuple[x509.Certificate, ec.EllipticCurvePrivateKey]:
    if not ((directory / "ca.pem").is_file() and (directory / "ca.key").is_file()):
        return _new_ca(directory)
    cert = x509.load_pem_x509_certificate((directory / "ca.pem").read_bytes())
    key = serialization.load_pem_private_key((directory / "ca.key").read_bytes(), password=None)
    if not isinstance(key, ec.EllipticCurvePrivateKey):
        raise ValueError(f"{directory / 'ca.key'}: not the EC key wpconsole wrote")
    return cert, key


def cert_sans(cert: x509.Certificate) -> tuple[str, ...]:
    """The DNS names and IP addresses a certificate names, in its order."""
    try:
        ext = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return ()
    return tuple(str(v) for v in (*ext.get_values_for_type(x509.DNSName), *ext.get_values_for_type(x509.IPAddress)))


def _reusable(path: Path, ca: x509.Certificate, sans: tuple[str, ...]) -> bool:
    if not (path.is_file() and path.with_suffix(".key").is_file()):
        return False
    cert = x509.load_pem_x509_certificate(path.read_bytes())
    wanted = {str(v.value) if isinstance(v, x509.IPAddress) else n for n, v in ((n, _general_name(n)) for n in sans)}
    left = cert.not_valid_after_utc - datetime.datetime.now(datetime.UTC)
    return cert.issuer == ca.subject and set(cert_sans(cert)) == wanted and left.days > RENEW_BEFORE_DAYS


def _new_server(
    directory: Path, ca: x509.Certificate, ca_key: ec.EllipticCurvePrivateKey, sans: tuple[str, ...]
) -> None:
    key = ec.generate_private_key(ec.SECP256R1())
    usage = x509.KeyUsage(True, False, True, False, False, False, False, False, False)  # digitalSignature, keyAgreement
    ski = ca.extensions.get_extension_for_class(x509.SubjectKeyIdentifier).value
    cert = (
        _cert_builder(sans[0], ca.subject, key, SERVER_VALID_DAYS)
        .add_extension(x509.SubjectAlternativeName([_general_name(n) for n in sans]), critical=False)
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(usage, critical=True)
        .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
        .add_extension(x509.AuthorityKeyIdentifier.from_issuer_subject_key_identifier(ski), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    _write_private(directory / "server.key", _key_pem(key))
    (directory / "server.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def self_signed(directory: Path, sans: tuple[str, ...]) -> TlsMaterial:
    """The local CA and a server certificate for ``sans`` in ``directory`` (made, or reused; see the module)."""
    if not sans:
        raise ValueError("a self-signed certificate needs at least one name (--tls-san)")
    directory.mkdir(parents=True, exist_ok=True)
    os.chmod(directory, 0o700)
    ca, ca_key = _load_ca(directory)
    if not _reusable(directory / "server.pem", ca, sans):
        _new_server(directory, ca, ca_key, sans)
    return _describe(directory / "server.pem", directory / "server.key", directory / "ca.pem", self_signed=True)


def given(cert_path: Path, key_path: Path, ca_path: Path | None = None) -> TlsMaterial:
    """A certificate (PEM chain) and its key from elsewhere; ValueError naming the file that does not load."""
    return _describe(cert_path, key_path, ca_path, self_signed=False)


def _describe(cert_path: Path, key_path: Path, ca_path: Path | None, *, self_signed: bool) -> TlsMaterial:
    try:
        cert = x509.load_pem_x509_certificate(cert_path.read_bytes())
        ca = None if ca_path is None else x509.load_pem_x509_certificate(ca_path.read_bytes())
        ssl.create_default_context(ssl.Purpose.CLIENT_AUTH).load_cert_chain(cert_path, key_path)
    except (OSError, ValueError, ssl.SSLError) as exc:
        raise ValueError(f"TLS certificate {cert_path} / key {key_path}: {exc}") from None
    spki = cert.public_key().public_bytes(serialization.Encoding.DER, serialization.PublicFormat.SubjectPublicKeyInfo)
    return TlsMaterial(
        cert_path=cert_path,
        key_path=key_path,
        ca_path=ca_path,
        ca_sha256=None if ca is None else ca.fingerprint(hashes.SHA256()).hex(":").upper(),
        spki_sha256_b64=base64.b64encode(_sha256(spki)).decode(),
        sans=cert_sans(cert),
        self_signed=self_signed,
    )


def _sha256(data: bytes) -> bytes:
    h = hashes.Hash(hashes.SHA256())
    h.update(data)
    return h.finalize()


def server_context(cert_path: Path, key_path: Path) -> ssl.SSLContext:
    """A server-side context with the certificate and key, TLS 1.2 the lowest version it offers."""
    ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    ctx.minimum_version = MIN_TLS_VERSION
    ctx.load_cert_chain(cert_path, key_path)
    return ctx


def pem_pair(cert_path: Path, key_path: Path) -> tuple[bytes, bytes]:
    """The certificate chain as it is and the key as PKCS#8 PEM (what foxglove-sdk's ``tls_key`` takes)."""
    key = serialization.load_pem_private_key(key_path.read_bytes(), password=None)
    der = serialization.PrivateFormat.PKCS8
    return cert_path.read_bytes(), key.private_bytes(serialization.Encoding.PEM, der, serialization.NoEncryption())
