"""The one loopback fact (``server.settings.is_loopback``) and the off-loopback rule
(``server.console.tls_policy``) on settings alone: fast, every branch (the served behaviour is in
tests/test_tls_serve.py and tests/test_tls_exposure.py)."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.console.tls_policy import exposure_problems, foxglove_host, insecure_off_loopback, page_host
from server.settings import Settings, endpoint_host, is_loopback


@pytest.mark.parametrize(
    ("host", "loopback"),
    [
        ("127.0.0.1", True), ("127.8.9.10", True), ("::1", True), ("[::1]", True), ("localhost", True),
        ("LOCALHOST", True), ("0.0.0.0", False), ("::", False), ("", False), ("192.168.1.20", False),
        ("10.0.0.1", False), ("robot-pc.lab", False), ("fe80::1%eth0", False), ("128.0.0.1", False),
    ],
)  # fmt: skip
def test_is_loopback(host: str, loopback: bool) -> None:
    assert is_loopback(host) is loopback


def test_endpoint_host() -> None:
    assert endpoint_host("tcp/127.0.0.1:7447") == "127.0.0.1"
    assert endpoint_host("tls/[::1]:7447") == "::1"
    assert endpoint_host("tls/robot-pc.lab:7447") == "robot-pc.lab"


def _s(**kw: object) -> Settings:
    return Settings(**kw)  # type: ignore[arg-type]


def test_loopback_defaults_have_nothing_to_refuse() -> None:
    s = _s()
    assert exposure_problems(s) == [] and not insecure_off_loopback(s)
    assert page_host(s) == "127.0.0.1" and foxglove_host(s) == "127.0.0.1"
    assert exposure_problems(_s(zenoh=True)) == []  # loopback: as it always was


def test_off_loopback_needs_tls_or_insecure_http() -> None:
    (msg,) = exposure_problems(_s(host="0.0.0.0"))
    assert "off loopback" in msg and "--insecure-http" in msg
    assert exposure_problems(_s(host="0.0.0.0", tls_self_signed=True)) == []
    insecure = _s(host="0.0.0.0", insecure_http=True)
    assert exposure_problems(insecure) == [] and insecure_off_loopback(insecure)
    assert page_host(insecure) == "0.0.0.0"  # plain: viser itself serves the page
    assert page_host(_s(host="0.0.0.0", tls_self_signed=True)) == "127.0.0.1"  # relayed through the console


def test_foxglove_stays_on_loopback_unless_public_and_then_tls_only() -> None:
    assert foxglove_host(_s(host="0.0.0.0", tls_self_signed=True)) == "127.0.0.1"
    assert foxglove_host(_s(host="0.0.0.0", tls_self_signed=True, foxglove_public=True)) == "0.0.0.0"
    (msg,) = exposure_problems(_s(host="0.0.0.0", insecure_http=True, foxglove_public=True))
    assert "--foxglove-public" in msg
    assert exposure_problems(_s(host="0.0.0.0", insecure_http=True, foxglove_public=True, foxglove=False)) == []


@pytest.mark.parametrize(
    ("kw", "words"),
    [
        ({"host": "0.0.0.0", "tls_self_signed": True}, "every interface"),
        ({"zenoh_listen": "tls/0.0.0.0:7447", "tls_self_signed": True}, "add --zenoh-public"),
        ({"zenoh_connect": "tcp/192.168.1.5:7447", "tls_self_signed": True}, "add --zenoh-public"),
        ({"zenoh_listen": "tcp/0.0.0.0:7447", "zenoh_public": True, "tls_self_signed": True}, "use a tls/ endpoint"),
        ({"zenoh_listen": "tls/127.0.0.1:7447"}, "needs a certificate"),
        ({"zenoh_listen": "tcp/127.0.0.1:7447", "zenoh_client_ca": Path(__file__)}, "needs a tls/ listen endpoint"),
        (
            {
                "zenoh_listen": "tls/127.0.0.1:7447",
                "zenoh_connect": "tls/127.0.0.1:7448",
                "tls_self_signed": True,
                "zenoh_client_ca": Path(__file__),
            },
            "one root CA",
        ),
        (
            {"zenoh_listen": "tls/127.0.0.1:7447", "tls_self_signed": True, "zenoh_client_ca": Path("/nonexistent")},
            "no such file",
        ),
    ],
)
def test_zenoh_refusals(kw: dict[str, object], words: str) -> None:
    problems = exposure_problems(_s(zenoh=True, **kw))
    assert len(problems) == 1 and words in problems[0], problems


def test_zenoh_accepted() -> None:
    ok = ({"zenoh_listen": "tcp/127.0.0.1:7447", "host": "0.0.0.0", "tls_self_signed": True},
          {"zenoh_listen": "tls/0.0.0.0:7447", "zenoh_public": True, "tls_self_signed": True},
          {"zenoh_listen": "tls/127.0.0.1:7447", "tls_self_signed": True})  # fmt: skip
    for kw in ok:
        assert exposure_problems(_s(zenoh=True, **kw)) == [], kw


def test_tls_and_insecure_http_together_is_refused() -> None:
    (msg,) = exposure_problems(_s(tls_self_signed=True, insecure_http=True))
    assert "give one of them" in msg
