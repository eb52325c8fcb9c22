from __future__ import annotations

import socket
import urllib.request

import pytest

from pbrl_gym.errors import ConfigError
from pbrl_gym.human import LabelQueue
from pbrl_gym.human.runner import LabelServer


@pytest.fixture
def queue(tmp_path):
    q = LabelQueue(tmp_path / "q.sqlite")
    yield q
    q.close()


def test_serves_on_loopback_with_a_free_port(queue, tmp_path):
    server = LabelServer(queue, tmp_path).start()
    try:
        assert server.port > 0 and server.url.startswith(f"http://127.0.0.1:{server.port}/?token=")
        with urllib.request.urlopen(server.url, timeout=5) as reply:
            assert reply.status == 200
    finally:
        server.stop()


def test_a_taken_port_is_blamed_on_the_port(queue, tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(ConfigError, match=rf"cannot bind 127.0.0.1:{port} .*the port is in "
                           r"use; choose another port \(0 picks a free one\)"):  # fmt: skip
            LabelServer(queue, tmp_path, port=port).start()


@pytest.mark.parametrize("host", ["10.255.255.254", "no-such-host.invalid"])
def test_a_host_that_is_not_this_machine_is_blamed_on_the_host(queue, tmp_path, host):
    with pytest.raises(ConfigError, match=rf"cannot bind {host}:0 .*expected a host name or "
                       "address of this machine") as info:  # fmt: skip
        LabelServer(queue, tmp_path, host=host).start()
    assert "choose another port" not in str(info.value)


def test_an_ipv6_host_is_printed_in_brackets(queue, tmp_path):
    if not socket.has_ipv6:
        pytest.skip("no IPv6 on this machine")
    server = LabelServer(queue, tmp_path, host="::1").start()
    try:
        assert server.url.startswith(f"http://[::1]:{server.port}/?token=")
        assert server.network_url is None  # a loopback host: this machine only
        with urllib.request.urlopen(server.url, timeout=5) as reply:
            assert reply.status == 200
    finally:
        server.stop()


def test_a_wildcard_host_also_gives_an_address_other_devices_can_open(queue, tmp_path):
    from pbrl_gym.human.runner import network_address

    server = LabelServer(queue, tmp_path, host="0.0.0.0").start()
    try:
        assert server.url.startswith(f"http://127.0.0.1:{server.port}/?token=")
        address = network_address()
        if address is None:
            pytest.skip("this machine has no network address nor host name")
        assert server.network_url == f"http://{address}:{server.port}/?token={server.token}"
        assert address not in ("0.0.0.0", "127.0.0.1", "localhost")
        try:
            reachable = socket.getaddrinfo(address, server.port, socket.AF_INET)
        except socket.gaierror:
            reachable = []
        if reachable:  # an address (or a name that resolves): the page opens there
            with urllib.request.urlopen(server.network_url, timeout=5) as reply:
                assert reply.status == 200
    finally:
        server.stop()
