"""Access rules: the listen address, loopback, the token file, who may view and act."""

from __future__ import annotations

import os
import stat

import pytest

from fusion_svc.console.access import (
    Access,
    create_token,
    host_is_loopback,
    is_loopback,
    origin,
    parse_listen,
    read_token,
    remove_token,
)
from fusion_svc.errors import ConfigError


@pytest.mark.parametrize(
    ("spec", "want"),
    [
        ("127.0.0.1:8800", ("127.0.0.1", 8800)),
        ("[::1]:0", ("::1", 0)),
        ("0.0.0.0:9000", ("0.0.0.0", 9000)),
        ("localhost:1", ("localhost", 1)),
    ],
    ids=["v4", "v6-any-port", "all", "name"],
)
def test_parse_listen(spec, want):
    assert parse_listen(spec) == want


@pytest.mark.parametrize(
    ("spec", "match"),
    [("8800", "HOST:PORT"), ("host:http", "port number"), ("h:70000", r"\[0, 65535\]")],
    ids=["no-host", "named-port", "range"],
)
def test_parse_listen_refuses(spec, match):
    with pytest.raises(ConfigError, match=match):
        parse_listen(spec)


def test_loopback():
    assert is_loopback("127.0.0.1") and is_loopback("127.1.2.3") and is_loopback("::1")
    assert is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.5") and not is_loopback("::")
    assert host_is_loopback("127.0.0.1:8800") and host_is_loopback("[::1]:8800")
    assert host_is_loopback("localhost")
    assert not host_is_loopback("evil.example:8800") and not host_is_loopback(None)


def test_generated_token_is_0600_and_removed_at_stop(tmp_path):
    old = os.umask(0o022)
    try:
        p = tmp_path / "console.token"
        tok = create_token(p)
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(p).st_mode) == 0o600
    assert len(tok) >= 32 and p.read_text().strip() == tok
    assert create_token(p) != tok  # a new one at each start
    remove_token(p, "someone-else's")
    assert p.exists()  # not ours any more: left alone
    remove_token(p, p.read_text().strip())
    assert not p.exists()


def test_configured_token_file_is_checked(tmp_path):
    p = tmp_path / "tok"
    p.write_text("x" * 20 + "\n")
    os.chmod(p, 0o640)
    with pytest.raises(ConfigError, match="lets others read it"):
        read_token(p)
    os.chmod(p, 0o600)
    assert read_token(p) == "x" * 20
    p.write_text("short")
    with pytest.raises(ConfigError, match="at least 16"):
        read_token(p)
    link = tmp_path / "link"
    link.symlink_to(p)
    with pytest.raises(ConfigError, match="regular file"):
        read_token(link)
    with pytest.raises(ConfigError, match="does not exist"):
        read_token(tmp_path / "nope")


def test_actions_need_the_token_in_a_header_never_a_cookie():
    a = Access(token="s" * 32, loopback=True)
    assert a.action_refusal({})[0] == 401
    assert a.action_refusal({"Authorization": "Bearer " + "w" * 32})[0] == 403
    assert a.action_refusal({"Authorization": "Bearer " + "s" * 32}) is None
    assert a.action_refusal({"X-Console-Token": "s" * 32}) is None
    assert a.action_refusal({"Cookie": "fsvc_token=" + "s" * 32})[0] == 401


def test_viewing_open_on_loopback_only():
    on, off = Access(token="s" * 32, loopback=True), Access(token="s" * 32, loopback=False)
    assert on.may_view({}, {}, {})
    assert not off.may_view({}, {}, {})
    assert not off.may_view({}, {"fsvc_token": "w" * 32}, {})
    assert off.may_view({}, {"fsvc_token": "s" * 32}, {})
    assert off.may_view({"Authorization": "Bearer " + "s" * 32}, {}, {})
    assert off.may_view({}, {}, {"token": "s" * 32})
    assert on.host_ok("127.0.0.1:8800") and not on.host_ok("rebound.example")
    assert off.host_ok("console.hospital.example")


def test_origin_names_the_peer_and_agent():
    o = origin("127.0.0.1", {"User-Agent": "curl/8", "X-Forwarded-For": "10.1.2.3"})
    assert "127.0.0.1" in o and "curl/8" in o and "10.1.2.3" in o
