"""What the console exposes where: the off-loopback rule and the addresses each listener binds.

Loopback (``server.settings.is_loopback``) stays as it always was. Off loopback:
- REST, the WebSocket and the operator page need TLS (``--tls-self-signed`` or ``--tls-cert/--tls-key``), or
  ``--insecure-http`` said in words; ``check_exposure`` raises ``ValueError`` naming the risk otherwise
  (``serve`` exits 2). With TLS the page is served through the console's port (``server.console.relay``) and
  viser itself binds loopback (``page_host``).
- Foxglove and Zenoh carry no token: they stay on loopback unless ``--foxglove-public`` / ``--zenoh-public``,
  and then over TLS only (``wss://``; Zenoh ``tls/`` endpoints).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from server.settings import Settings, endpoint_host, is_loopback

if TYPE_CHECKING:
    from server.console.tls import TlsMaterial

LOOPBACK = "127.0.0.1"


def _tls_hint() -> str:
    return "give --tls-self-signed (or --tls-cert FILE --tls-key FILE)"


def _zenoh_problems(s: Settings) -> list[str]:
    problems = []
    ends = [e for e in (s.zenoh_listen, s.zenoh_connect) if e]
    if not is_loopback(s.host) and not ends:
        problems.append(
            "Zenoh without an endpoint scouts and listens on every interface, with no access control: give "
            "--zenoh-listen tcp/127.0.0.1:PORT, or --zenoh-public with --zenoh-listen tls/HOST:PORT and TLS"
        )
    if s.zenoh_client_ca is not None and not (s.zenoh_listen or "").startswith("tls/"):
        problems.append("--zenoh-client-ca (mutual TLS) needs a tls/ listen endpoint: --zenoh-listen tls/HOST:PORT")
    if s.zenoh_client_ca is not None and (s.zenoh_connect or "").startswith("tls/"):
        problems.append(
            "--zenoh-client-ca with a tls/ connect endpoint: Zenoh has one root CA, the client CA would be the one "
            "the console trusts for its peer too; connect over a listen endpoint of the peer's instead"
        )
    if s.zenoh_client_ca is not None and not s.zenoh_client_ca.is_file():
        problems.append(f"--zenoh-client-ca {s.zenoh_client_ca}: no such file")
    for ep in ends:
        if ep.startswith("tls/") and not s.tls:
            problems.append(f"the Zenoh endpoint {ep} needs a certificate: {_tls_hint()}")
        if is_loopback(endpoint_host(ep)):
            continue
        if not s.zenoh_public:
            problems.append(
                f"the Zenoh endpoint {ep} is off loopback and Zenoh has no access control: anyone on the network "
                "would read the arm's state; add --zenoh-public to mean it (TLS only)"
            )
        elif not ep.startswith("tls/"):
            problems.append(f"--zenoh-public sends the arm's state over the network: use a tls/ endpoint, not {ep}")
    return problems


def exposure_problems(s: Settings) -> list[str]:
    """Each way ``s`` would expose the console off loopback without TLS (empty: nothing to refuse)."""
    problems = []
    off = not is_loopback(s.host)
    if s.tls and s.insecure_http:
        problems.append("--insecure-http with TLS: give one of them")
    if off and not s.tls and not s.insecure_http:
        problems.append(
            f"binding {s.host!r} (off loopback) without TLS would send the operator token, every command and the "
            "arm's state over the network in clear, readable and replayable by anyone on it: "
            f"{_tls_hint()}, or --insecure-http to accept that risk"
        )
    if s.foxglove and s.foxglove_public and off and not s.tls:
        problems.append(
            f"--foxglove-public serves Foxglove off loopback with no access control: only over TLS; {_tls_hint()}"
        )
    if s.zenoh:
        problems += _zenoh_problems(s)
    return problems


def check_exposure(s: Settings) -> None:
    """ValueError with every problem ``exposure_problems`` finds."""
    problems = exposure_problems(s)
    if problems:
        raise ValueError("; ".join(problems))


def page_host(s: Settings) -> str:
    """Where viser binds: loopback when the console relays the page over TLS, else the console's host."""
    return LOOPBACK if s.tls else s.host


def foxglove_host(s: Settings) -> str:
    """Where Foxglove binds: the console's host on loopback or with ``--foxglove-public``, else loopback."""
    return s.host if is_loopback(s.host) or s.foxglove_public else LOOPBACK


def insecure_off_loopback(s: Settings) -> bool:
    """True when the console serves plain HTTP off loopback (``--insecure-http``): the banner says so."""
    return not s.tls and not is_loopback(s.host)


def resolve_tls(s: Settings) -> tuple[Settings, TlsMaterial | None]:
    """``s`` with a self-signed certificate made or reused (``<settings dir>/tls``) and named in ``tls_cert``,
    ``tls_key`` and ``tls_ca``, and what the certificate is; ``(s, None)`` without TLS. ValueError on a bad file."""
    if not s.tls:
        return s, None
    from server.console import tls

    if s.tls_cert is not None and s.tls_key is not None:
        return s, tls.given(s.tls_cert, s.tls_key, s.tls_ca)
    material = tls.self_signed(s.settings_path() / "tls", s.tls_san or tls.default_sans(s.host))
    update = {"tls_cert": material.cert_path, "tls_key": material.key_path, "tls_ca": material.ca_path}
    return s.model_copy(update=update | {"tls_self_signed": False}), material


def tls_banner_lines(s: Settings, material: TlsMaterial | None) -> list[str]:
    """The banner's lines about transport security."""
    if material is None:
        if insecure_off_loopback(s):
            return [
                f"  WARNING:          plain HTTP on {s.host} (--insecure-http): the operator token, every command "
                "and the arm's state cross the network unencrypted"
            ]
        return []
    lines = [f"  TLS:              certificate {material.cert_path} for {', '.join(material.sans)}"]
    if material.ca_path is not None:
        kind = "local CA (self-signed)" if material.self_signed else "CA"
        lines.append(f"  {kind}: {material.ca_path}  SHA-256 {material.ca_sha256}")
    lines.append(f"  server key SPKI SHA-256 (base64): {material.spki_sha256_b64}")
    return lines
