"""`--live [HOST:]PORT`: the address parsed, and the URL uwb prints for it (an IPv6 host in brackets: the red
team's ninth round found `--live ::1:8765` printed `ws://::1:8765`, which no client can open)."""

from __future__ import annotations

import pytest

from uwbcli.io.live import host_port, parse_address


@pytest.mark.parametrize("text, host, port, url", [
    ("8765", "127.0.0.1", 8765, "127.0.0.1:8765"),
    ("0.0.0.0:9000", "0.0.0.0", 9000, "0.0.0.0:9000"),
    ("::1:8765", "::1", 8765, "[::1]:8765"),
    ("[::1]:8765", "::1", 8765, "[::1]:8765"),
    ("[fe80::1]:0", "fe80::1", 0, "[fe80::1]:0"),
    ("::1", "::1", 8765, "[::1]:8765"),  # a bare address: the default port (was host ':' port 1)
    ("fe80::1", "fe80::1", 8765, "[fe80::1]:8765"),
    ("[::1]", "::1", 8765, "[::1]:8765"),  # a bracketed host alone: the default port (review C)
    ("::", "::", 8765, "[::]:8765"),
])
def test_address_and_url(text, host, port, url):
    assert parse_address(text) == (host, port)
    assert host_port(host, port) == url


def test_a_bad_port_is_the_reason():
    with pytest.raises(ValueError, match="not in 0..65535"):
        parse_address("::1:70000")


@pytest.mark.parametrize("text", ["1:2:3", "a::b::c", "::1:x"])
def test_an_unbracketed_non_address_asks_for_brackets(text):
    with pytest.raises(ValueError, match=r"write an IPv6 host in brackets, e\.g\. \[::1\]:8765"):
        parse_address(text)
