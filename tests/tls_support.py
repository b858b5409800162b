"""Test support for the TLS tests: ``wpconsole serve`` over TLS (``tests/serve_process.ServeProcess``, its URL on
https), clients that trust its CA, and what listens where (``/proc/net/tcp``).

Every client connects through 127.0.0.1, also when the server binds 0.0.0.0: no test sends traffic to any other
address of the machine.
"""

from __future__ import annotations

import re
import ssl
import subprocess
import sys
from pathlib import Path

import httpx
from serve_process import REPO, ServeProcess
from server_support import TOKEN


class TlsServe(ServeProcess):
    """``wpconsole serve ARGS`` whose banner names an https URL; clients reach it on 127.0.0.1 trusting ``ca``
    (``ca_path``: the CA the banner names). Without ``ca`` in the banner (``--insecure-http``): plain http."""

    def __init__(self, tmp: Path, *args: str, viser: bool = False, **kw: object) -> None:
        self._tmp = tmp
        try:
            super().__init__(tmp, *args, viser=viser, **kw)  # type: ignore[arg-type]
        except AssertionError:
            if not hasattr(self, "p"):
                raise
        out = "".join(self.output)
        m = re.search(r"REST \+ WebSocket: (https?)://[^:]+:(\d+)/api", out)
        assert m and "operator token" in out, out
        self.scheme, self.port = m.group(1), int(m.group(2))
        ca = re.search(r"CA(?: \(self-signed\))?: (\S+)  SHA-256 ([0-9A-F:]+)", out)
        self.ca_path = Path(ca.group(1)) if ca else None
        self.ca_sha256 = ca.group(2) if ca else None
        spki = re.search(r"SPKI SHA-256 \(base64\): (\S+)", out)
        self.spki = spki.group(1) if spki else None
        self.url = f"{self.scheme}://127.0.0.1:{self.port}"
        self.client = httpx.Client(base_url=self.url, timeout=10.0, verify=self.trusting() if self.ca_path else True)

    def trusting(self) -> ssl.SSLContext:
        """A client context that trusts the server's CA (and nothing else)."""
        assert self.ca_path is not None
        return ssl.create_default_context(cafile=str(self.ca_path))

    def get(self, path: str) -> httpx.Response:
        return self.client.get(path, headers=self.h())


def listeners(port: int) -> set[str]:
    """The local addresses listening on TCP ``port`` (IPv4 and IPv6), e.g. ``{"127.0.0.1"}`` or ``{"0.0.0.0"}``."""
    found = set()
    for name, width in (("tcp", 8), ("tcp6", 32)):
        for line in Path(f"/proc/net/{name}").read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, _, port_hex = local.partition(":")
            if state != "0A" or int(port_hex, 16) != port:  # 0A: LISTEN
                continue
            found.add(_address(addr, width))
    return found


def _address(hex_addr: str, width: int) -> str:
    import ipaddress

    raw = bytes.fromhex(hex_addr)
    if width == 8:
        return str(ipaddress.IPv4Address(raw[::-1]))
    words = b"".join(raw[i : i + 4][::-1] for i in range(0, 16, 4))
    return str(ipaddress.IPv6Address(words))


def serve_exit(tmp: Path, *args: str, timeout_s: float = 30.0) -> tuple[int, str]:
    """Run ``wpconsole serve ARGS`` that must end by itself (refused input): its exit code and output."""
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", "0", "--recordings-dir", str(tmp), "--no-rt", *args]
    env = {"WPCONSOLE_TOKEN": TOKEN, "PATH": "/usr/bin:/bin"}
    r = subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout_s)
    return r.returncode, r.stdout + r.stderr


def openssl_connects(port: int, version_flag: str) -> tuple[str | None, str]:
    """``openssl s_client VERSION_FLAG`` to 127.0.0.1:port: the version a completed handshake negotiated (None:
    refused) and the output. The client side allows the old versions (``@SECLEVEL=0``): a refusal is the server's."""
    cmd = ["openssl", "s_client", "-connect", f"127.0.0.1:{port}", version_flag, "-cipher", "DEFAULT:@SECLEVEL=0"]
    r = subprocess.run(cmd, input="", capture_output=True, text=True, timeout=30)
    out = r.stdout + r.stderr
    m = re.search(r"^New, (TLSv1(?:\.\d)?|SSLv3), Cipher is (\S+)", out, re.M)
    return (m.group(1) if m and m.group(2) != "(NONE)" else None), out
