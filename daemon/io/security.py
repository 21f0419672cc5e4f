"""CURVE security for ZMQ sockets bound to non-loopback addresses.

Loopback TCP and ``ipc://`` endpoints are reachable only from this machine and stay
unauthenticated. Any other bind needs ``[security]``: the server's key pair
(``curve_secret_key_file``, made by ``foveate keys``) and a directory of allowed clients'
public keys (``curve_allowed_clients_dir``, ``*.key`` files in ``zmq.auth``'s format, as
written by :func:`zmq.auth.create_certificates`). :class:`CurveServer` makes such a socket
a CURVE server and runs a ZAP authenticator (a :class:`zmq.auth.thread.ThreadAuthenticator`)
in the socket's context that admits only the allowed keys. A refused key is logged once
(a refused peer reconnects every ``reconnect_ivl``; the log would otherwise fill up), with
a count kept in :attr:`CurveServer.refused`.

Paths may use environment variables (``${CREDENTIALS_DIRECTORY}/foveate.key_secret`` with
systemd's ``LoadCredential=``).
"""

from __future__ import annotations

import ipaddress
import logging
import os
import stat
import threading
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator
from zmq.utils import z85

from foveate.daemon.config.schema import ConfigError

log = logging.getLogger(__name__)

SECRET_KEY = "security.curve_secret_key_file"
CLIENTS_KEY = "security.curve_allowed_clients_dir"


def _expand(path: str | os.PathLike[str]) -> Path:
    return Path(os.path.expandvars(os.fspath(path))).expanduser()


def load_server_keys(
    secret_key_file: str | os.PathLike[str], key: str = SECRET_KEY
) -> tuple[bytes, bytes]:
    """``(public, secret)`` Z85 keys from a ``*.key_secret`` file; ConfigError naming ``key``.

    Warns when the file is readable by group or others.
    """
    path = _expand(secret_key_file)
    try:
        public, secret = zmq.auth.load_certificate(path)
    except OSError as exc:
        raise ConfigError(
            key, f"cannot read the CURVE secret key file {str(path)!r}: {exc}"
        ) from exc
    except ValueError as exc:
        raise ConfigError(key, f"{str(path)!r} is not a CURVE key file: {exc}") from exc
    if secret is None:
        raise ConfigError(
            key,
            f"{str(path)!r} holds no secret key (give the .key_secret file written by "
            "`foveate keys`, not the public .key)",
        )
    for name, value in (("public", public), ("secret", secret)):
        if len(value) != 40:
            raise ConfigError(key, f"{str(path)!r}: the {name} key is not 40 Z85 characters")
    try:
        mode = path.stat().st_mode
    except OSError:  # pragma: no cover - just read
        mode = 0
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        log.warning(
            "%s: %s is accessible by group or others (mode %o); chmod 600 it",
            key,
            path,
            stat.S_IMODE(mode),
        )
    return public, secret


def load_allowed_clients(
    directory: str | os.PathLike[str], key: str = CLIENTS_KEY
) -> dict[bytes, str]:
    """Allowed client public keys from the ``*.key`` files in ``directory``.

    Returns ``{z85 public key: name}`` (the file name without ``.key``). Raises
    ConfigError naming ``key`` for a missing directory or an unreadable key file.
    """
    path = _expand(directory)
    if not path.is_dir():
        raise ConfigError(key, f"{str(path)!r} is not a directory of client public keys")
    clients: dict[bytes, str] = {}
    for file in sorted(path.glob("*.key")):
        try:
            public, _secret = zmq.auth.load_certificate(file)
        except (OSError, ValueError) as exc:
            raise ConfigError(key, f"{str(file)!r} is not a CURVE public key file: {exc}") from exc
        if len(public) != 40:
            raise ConfigError(key, f"{str(file)!r}: the public key is not 40 Z85 characters")
        clients[public] = file.stem
    return clients


def is_loopback(endpoint: str) -> bool:
    """True for ``ipc://``/``inproc://`` endpoints and TCP endpoints on a loopback address."""
    parts = urlsplit(endpoint)
    if parts.scheme in ("ipc", "inproc"):
        return True
    if parts.scheme != "tcp":
        return False
    host = (parts.hostname or "").strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_bind(key: str, endpoint: str, curve: object = None) -> None:
    """Refuse a bind that would expose an unauthenticated socket.

    ``curve`` is the :class:`CurveServer` (or any true value meaning CURVE is configured)
    that will secure the socket; ``None``/False means no CURVE. Raises ConfigError naming
    ``key`` for an unsupported scheme or a non-loopback endpoint without CURVE.
    """
    scheme = urlsplit(endpoint).scheme
    if scheme not in ("tcp", "ipc", "inproc"):
        raise ConfigError(key, f"{endpoint!r} is not allowed; expected tcp://, ipc:// or inproc://")
    if not is_loopback(endpoint) and not curve:
        raise ConfigError(
            key,
            f"{endpoint!r} binds a non-loopback address; set [security] "
            "curve_secret_key_file and curve_allowed_clients_dir (see `foveate keys`) or "
            "bind a loopback address or ipc://",
        )


class _Authenticator(ThreadAuthenticator):
    """ZAP handler that reports each client key's first admission and first refusal."""

    def __init__(self, context: zmq.Context[Any], owner: CurveServer) -> None:
        super().__init__(context=context, log=logging.getLogger(__name__ + ".zap"))
        self._owner = owner
        self._address = ""

    async def handle_zap_message(self, msg: list[bytes]) -> None:
        self._address = msg[3].decode("utf-8", "replace") if len(msg) > 3 else "?"
        await super().handle_zap_message(msg)

    async def _authenticate_curve(self, domain: str, client_key: bytes) -> tuple[bool, bytes]:
        allowed, reason = await super()._authenticate_curve(domain, client_key)
        self._owner._record(z85.encode(client_key), allowed, self._address)
        return allowed, reason

    def curve_user_id(self, client_public_key: bytes) -> str:
        z = z85.encode(client_public_key)
        return self._owner.clients.get(z) or z.decode("ascii")


class CurveServer:
    """A CURVE server identity plus a ZAP authenticator admitting only allowed clients.

    ``context`` must be the context of the sockets it secures (ZAP handlers are
    per-context; :meth:`apply` refuses a socket of another context, which would otherwise
    accept any client). The authenticator starts on construction; :meth:`close` stops it.
    """

    def __init__(
        self,
        secret_key_file: str | os.PathLike[str],
        allowed_clients_dir: str | os.PathLike[str],
        context: zmq.Context[Any],
    ) -> None:
        self.public_key, self.secret_key = load_server_keys(secret_key_file)
        self.clients_dir = _expand(allowed_clients_dir)
        self.clients = load_allowed_clients(self.clients_dir)
        if not self.clients:
            log.warning(
                "%s: no *.key files in %s: every CURVE client will be refused",
                CLIENTS_KEY,
                self.clients_dir,
            )
        self.context = context
        #: refusals per client key (Z85), and the first admission of each allowed key
        self.refused: dict[str, int] = {}
        self.admitted: dict[str, int] = {}
        self._lock = threading.Lock()
        self._auth: _Authenticator | None = _Authenticator(context, self)
        self._auth.start()
        self._configure()

    @classmethod
    def from_config(cls, security: Any, context: zmq.Context[Any]) -> CurveServer | None:
        """From a ``[security]`` section; None when no secret key file is configured."""
        if not security.curve_secret_key_file:
            if security.curve_allowed_clients_dir:
                raise ConfigError(
                    SECRET_KEY, f"needed when {CLIENTS_KEY} is set (the server's key pair)"
                )
            return None
        if not security.curve_allowed_clients_dir:
            raise ConfigError(
                CLIENTS_KEY,
                f"needed with {SECRET_KEY}: the public keys of the clients to admit",
            )
        return cls(security.curve_secret_key_file, security.curve_allowed_clients_dir, context)

    def _configure(self) -> None:
        if self._auth is None:
            return
        # The same mapping configure_curve() builds from the directory, from keys we
        # already validated (so a bad file is a ConfigError, not a silent empty list).
        self._auth.configure_curve(domain="*", location=str(self.clients_dir))
        self._auth.certs["*"] = {k: True for k in self.clients}

    def reload_clients(self) -> int:
        """Re-read the allowed-clients directory (after adding or removing keys)."""
        clients = load_allowed_clients(self.clients_dir)
        with self._lock:
            self.clients = clients
            self.refused.clear()
        self._configure()
        log.info("CURVE: %d allowed client keys from %s", len(clients), self.clients_dir)
        return len(clients)

    def _record(self, client_key: bytes, allowed: bool, address: str) -> None:
        name = client_key.decode("ascii", "replace")
        with self._lock:
            counts = self.admitted if allowed else self.refused
            first = name not in counts
            counts[name] = counts.get(name, 0) + 1
        if not first:
            return
        if allowed:
            log.info("CURVE client %r admitted from %s", self.clients.get(client_key), address)
        else:
            log.warning(
                "CURVE client key %s from %s refused: not in %s (further refusals of this key "
                "are not logged)",
                name,
                address,
                self.clients_dir,
            )

    def apply(self, socket: zmq.Socket[Any]) -> None:
        """Make ``socket`` (not yet bound) a CURVE server with this identity."""
        if self._auth is None:
            raise RuntimeError("the CURVE authenticator is closed")
        if socket.context.underlying != self.context.underlying:
            raise ValueError(
                "the socket belongs to another ZMQ context than the CURVE authenticator; "
                "clients would not be checked"
            )
        socket.curve_secretkey = self.secret_key
        socket.curve_publickey = self.public_key
        socket.curve_server = True

    def close(self) -> None:
        """Stop the authenticator (idempotent). Close the sockets first."""
        if self._auth is not None:
            self._auth.stop()
            self._auth = None

    def __enter__(self) -> CurveServer:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def secure_bind(
    socket: zmq.Socket[Any], key: str, endpoint: str, curve: CurveServer | None
) -> bool:
    """Check ``endpoint`` (:func:`check_bind`) and, for a non-loopback one, make
    ``socket`` a CURVE server. Call before ``bind``. Returns whether CURVE was applied."""
    check_bind(key, endpoint, curve)
    if curve is None or is_loopback(endpoint):
        return False
    curve.apply(socket)
    return True


def check_security(cfg: Any) -> None:
    """Validate ``[security]`` against the endpoints of a config (for check-config).

    Loads the key files when configured; every non-loopback endpoint needs them.
    """
    sec = cfg.security
    if bool(sec.curve_secret_key_file) != bool(sec.curve_allowed_clients_dir):
        missing = CLIENTS_KEY if sec.curve_secret_key_file else SECRET_KEY
        raise ConfigError(missing, f"{SECRET_KEY} and {CLIENTS_KEY} go together")
    curve = bool(sec.curve_secret_key_file)
    for key, endpoint in (
        ("status.endpoint", cfg.status.endpoint),
        ("commands.endpoint", cfg.commands.endpoint),
        ("preview.endpoint", cfg.preview.endpoint),
    ):
        check_bind(key, endpoint, curve)
    if curve:
        load_server_keys(sec.curve_secret_key_file)
        load_allowed_clients(sec.curve_allowed_clients_dir)
