"""Serve the labelling app with uvicorn in a background thread.

Example:
    >>> import tempfile, os, urllib.request
    >>> from pbrl_gym.human.queue import LabelQueue
    >>> folder = tempfile.mkdtemp()
    >>> server = LabelServer(LabelQueue(os.path.join(folder, "q.sqlite")), folder).start()
    >>> urllib.request.urlopen(server.url).status
    200
    >>> server.stop()
"""

from __future__ import annotations

import errno
import ipaddress
import secrets
import socket
import threading
import time
from pathlib import Path
from typing import Any

from pbrl_gym.errors import ConfigError
from pbrl_gym.human.queue import LabelQueue

__all__ = ["LabelServer", "is_loopback", "network_address"]

_WILDCARD = {"0.0.0.0": "127.0.0.1", "::": "::1"}
"""Hosts that bind every interface -> the address this machine opens them on."""


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def network_address(ipv6: bool = False) -> str | None:
    """This machine's address on its network (the source address of a UDP socket connected
    towards a public address; nothing is sent), else its host name; None when it has neither
    (no route and no name)."""
    family = socket.AF_INET6 if ipv6 else socket.AF_INET
    target = ("2001:4860:4860::8888", 80) if ipv6 else ("8.8.8.8", 80)
    try:
        with socket.socket(family, socket.SOCK_DGRAM) as s:
            s.connect(target)
            address = s.getsockname()[0]
        if not is_loopback(address):
            return address
    except OSError:
        pass
    name = socket.gethostname()
    return name if name and name != "localhost" else None


def _http_url(host: str, port: int, token: str) -> str:
    if ":" in host and not host.startswith("["):  # an IPv6 literal
        host = f"[{host}]"
    return f"http://{host}:{port}/?token={token}"


class LabelServer:
    """The labelling page on ``http://host:port/?token=...``.

    Args:
        queue: Pairs and answers.
        clips_dir: Folder of the pairs' clips.
        host: Interface to bind; 127.0.0.1 (this machine only) by default.
        port: TCP port; 0 picks a free one.
        token: Secret of the URL; a new random one per server when None.
        max_body: Largest accepted request body in bytes.
        status: Shared dict shown on the page (e.g. whether training waits).
    """

    def __init__(
        self,
        queue: LabelQueue,
        clips_dir: str | Path,
        host: str = "127.0.0.1",
        port: int = 0,
        token: str | None = None,
        max_body: int = 4096,
        status: dict[str, Any] | None = None,
    ) -> None:
        if token is not None and len(token) < 16 and not is_loopback(host):
            raise ConfigError(
                f"LabelServer(host={host!r}): binding beyond this machine needs a token of 16 or "
                "more characters; leave token=None for a random one."
            )
        if not 0 <= port <= 65535:
            raise ConfigError(f"LabelServer: expected a port in 0..65535; got {port}.")
        self.queue, self.clips_dir, self.host = queue, Path(clips_dir), host
        self.token = token or secrets.token_urlsafe(18)
        self.status = status if status is not None else {}
        self.max_body = max_body
        self._port = port
        self._server: Any = None
        self._thread: threading.Thread | None = None

    @property
    def port(self) -> int:
        """The bound port (after :meth:`start`)."""
        return self._port

    @property
    def url(self) -> str:
        """Address to open on this machine, token included (IPv6 literals in brackets)."""
        return _http_url(_WILDCARD.get(self.host, self.host), self.port, self.token)

    @property
    def network_url(self) -> str | None:
        """For a host that binds every interface (``0.0.0.0``, ``::``), the address to open on
        another device of the network (e.g. a phone), token included; None otherwise or when
        this machine has no network address."""
        if self.host not in _WILDCARD:
            return None
        address = network_address(ipv6=self.host == "::")
        return None if address is None else _http_url(address, self.port, self.token)

    def start(self) -> LabelServer:
        """Bind and serve in a daemon thread; returns ``self`` once requests are accepted."""
        from pbrl_gym.human._deps import web_module

        uvicorn = web_module("uvicorn", "the labelling page")
        web_module("fastapi", "the labelling page")
        from pbrl_gym.human.server import create_app

        app = create_app(self.queue, self.clips_dir, self.token, self.max_body, self.status)
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self._port))
        except OSError as exc:
            sock.close()
            raise ConfigError(f"LabelServer: cannot bind {self.host}:{self._port} ({exc}); "
                              f"{_bind_advice(exc, self._port)}.") from exc  # fmt: skip
        self._port = sock.getsockname()[1]
        config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off")
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self._server.run, kwargs={"sockets": [sock]}, daemon=True, name="pbrl-label"
        )
        self._thread.start()
        deadline = time.monotonic() + 10
        while not self._server.started and time.monotonic() < deadline:
            time.sleep(0.01)
        return self

    def stop(self) -> None:
        """Stop serving (idempotent)."""
        if self._server is not None:
            self._server.should_exit = True
            if self._thread is not None:
                self._thread.join(timeout=5)
            self._server = None


def _bind_advice(exc: OSError, port: int) -> str:
    """What to change after a failed bind: the port when it is taken or privileged, else the
    host (an address this machine does not have, or a name that does not resolve)."""
    if exc.errno == errno.EADDRINUSE:
        return "the port is in use; choose another port (0 picks a free one)"
    if exc.errno == errno.EACCES and 0 < port < 1024:
        return "ports below 1024 need privileges; choose a port from 1024 up (0 picks a free one)"
    return (
        "expected a host name or address of this machine (127.0.0.1, the default, keeps the "
        "page on this machine; 0.0.0.0 opens it on every interface)"
    )
