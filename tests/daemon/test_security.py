"""CURVE on non-loopback binds, the ZAP allow-list, ``foveate keys``.

Sockets bind the wildcard address only to check that such a bind is accepted; all traffic
goes to 127.0.0.1.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import stat
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import zmq
import zmq.auth

from foveate.daemon.cli import keys as keys_cli
from foveate.daemon.config.schema import ConfigError, load_default
from foveate.daemon.io.security import (
    CurveServer,
    check_bind,
    check_security,
    load_allowed_clients,
    load_server_keys,
    secure_bind,
)


def run_keys(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="foveate")
    sub = parser.add_subparsers()
    keys_cli.add_parser(sub)
    args = parser.parse_args(["keys", *argv])
    status: int = args.func(args)
    return status


@pytest.fixture
def keys(tmp_path: Path) -> dict[str, Path]:
    """A server key pair, an allowed client, and a stranger, all made by ``foveate keys``."""
    server_dir, clients_dir, other_dir = tmp_path / "server", tmp_path / "clients", tmp_path / "x"
    assert run_keys([str(server_dir)]) == 0
    assert run_keys([str(clients_dir), "--name", "laptop"]) == 0
    assert run_keys([str(other_dir), "--name", "stranger"]) == 0
    # Clients keep their secret; the daemon's directory holds only public keys.
    client_secret = clients_dir / "laptop.key_secret"
    kept = tmp_path / "laptop.key_secret"
    client_secret.rename(kept)
    return {
        "server_secret": server_dir / "server.key_secret",
        "server_public": server_dir / "server.key",
        "clients": clients_dir,
        "laptop": kept,
        "stranger": other_dir / "stranger.key_secret",
    }


@pytest.fixture
def ctx() -> Iterator[zmq.Context[Any]]:
    c: zmq.Context[Any] = zmq.Context()
    yield c
    c.destroy(linger=0)


def test_keys_command_writes_usable_keys(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    d = tmp_path / "k"
    assert run_keys([str(d), "--name", "head1"]) == 0
    out = capsys.readouterr().out
    pub, sec = d / "head1.key", d / "head1.key_secret"
    assert str(pub) in out and str(sec) in out
    public, secret = zmq.auth.load_certificate(sec)
    assert secret is not None and zmq.curve_public(secret) == public
    assert zmq.auth.load_certificate(pub) == (public, None)
    assert f"public key: {public.decode()}" in out
    assert stat.S_IMODE(sec.stat().st_mode) == 0o600
    assert stat.S_IMODE(d.stat().st_mode) == 0o700
    # No silent overwrite; --force replaces the pair.
    assert run_keys([str(d), "--name", "head1"]) == 1
    assert "exists" in capsys.readouterr().err
    assert zmq.auth.load_certificate(sec)[0] == public
    assert run_keys([str(d), "--name", "head1", "--force"]) == 0
    assert zmq.auth.load_certificate(sec)[0] != public
    assert stat.S_IMODE(sec.stat().st_mode) == 0o600
    assert run_keys([str(d), "--name", "../escape"]) == 1


def test_key_loading_errors_name_the_key(keys: dict[str, Path], tmp_path: Path) -> None:
    public, secret = load_server_keys(keys["server_secret"])
    assert zmq.curve_public(secret) == public
    with pytest.raises(ConfigError, match="no secret key") as e:
        load_server_keys(keys["server_public"])
    assert e.value.key == "security.curve_secret_key_file"
    with pytest.raises(ConfigError, match="cannot read"):
        load_server_keys(tmp_path / "missing.key_secret")
    clients = load_allowed_clients(keys["clients"])
    assert list(clients.values()) == ["laptop"]
    assert list(clients) == [zmq.auth.load_certificate(keys["laptop"])[0]]
    with pytest.raises(ConfigError) as e:
        load_allowed_clients(tmp_path / "nowhere")
    assert e.value.key == "security.curve_allowed_clients_dir"
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "junk.key").write_text("not a key\n")
    with pytest.raises(ConfigError, match="junk.key"):
        load_allowed_clients(tmp_path / "bad")


def test_secret_key_path_expands_environment(
    keys: dict[str, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CREDENTIALS_DIRECTORY", str(keys["server_secret"].parent))
    public, _ = load_server_keys("${CREDENTIALS_DIRECTORY}/server.key_secret")
    assert public == zmq.auth.load_certificate(keys["server_public"])[0]


def test_check_bind() -> None:
    for ok in ("tcp://127.0.0.1:7710", "tcp://localhost:1", "tcp://[::1]:5", "ipc:///run/x"):
        check_bind("status.endpoint", ok, None)
    for exposed in ("tcp://0.0.0.0:7710", "tcp://192.168.1.4:7711", "tcp://*:7711"):
        with pytest.raises(ConfigError, match="non-loopback") as e:
            check_bind("commands.endpoint", exposed, None)
        assert e.value.key == "commands.endpoint"
        check_bind("commands.endpoint", exposed, True)
    with pytest.raises(ConfigError, match="not allowed"):
        check_bind("status.endpoint", "udp://127.0.0.1:1", True)


def test_check_security_on_a_config(keys: dict[str, Path]) -> None:
    cfg = load_default()
    check_security(cfg)
    exposed = dataclasses.replace(
        cfg, status=dataclasses.replace(cfg.status, endpoint="tcp://0.0.0.0:7710")
    )
    with pytest.raises(ConfigError) as e:
        check_security(exposed)
    assert e.value.key == "status.endpoint"
    half = dataclasses.replace(
        exposed,
        security=dataclasses.replace(
            cfg.security, curve_secret_key_file=str(keys["server_secret"])
        ),
    )
    with pytest.raises(ConfigError) as e:
        check_security(half)
    assert e.value.key == "security.curve_allowed_clients_dir"
    full = dataclasses.replace(
        half,
        security=dataclasses.replace(half.security, curve_allowed_clients_dir=str(keys["clients"])),
    )
    check_security(full)


def _client(ctx: zmq.Context[Any], secret_file: Path | None, server_public: bytes) -> Any:
    sock = ctx.socket(zmq.DEALER)
    sock.linger = 0
    if secret_file is not None:
        public, secret = zmq.auth.load_certificate(secret_file)
        sock.curve_publickey = public
        sock.curve_secretkey = secret
        sock.curve_serverkey = server_public
    return sock


def test_curve_admits_allowed_keys_and_logs_a_refused_key_once(
    keys: dict[str, Path], ctx: zmq.Context[Any], caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO, logger="foveate.daemon.io.security")
    sec = dataclasses.replace(
        load_default().security,
        curve_secret_key_file=str(keys["server_secret"]),
        curve_allowed_clients_dir=str(keys["clients"]),
    )
    curve = CurveServer.from_config(sec, ctx)
    assert curve is not None
    server = ctx.socket(zmq.ROUTER)
    server.linger = 0
    clients: list[Any] = []
    try:
        with pytest.raises(ConfigError, match="non-loopback"):
            secure_bind(server, "commands.endpoint", "tcp://0.0.0.0:*", None)
        assert not server.curve_server
        assert secure_bind(server, "commands.endpoint", "tcp://0.0.0.0:*", curve)
        assert server.curve_server
        server.bind("tcp://0.0.0.0:*")
        port = server.getsockopt_string(zmq.LAST_ENDPOINT).rsplit(":", 1)[1]
        endpoint = f"tcp://127.0.0.1:{port}"

        # An allowed client talks.
        good = _client(ctx, keys["laptop"], curve.public_key)
        clients.append(good)
        good.connect(endpoint)
        good.send(b"ping")
        assert server.poll(5000), "the allowed client's request never arrived"
        ident, frame = server.recv_multipart(copy=False)
        assert frame.bytes == b"ping"
        assert frame.get("User-Id") == "laptop"
        server.send_multipart([ident.bytes, b"pong"])
        assert good.poll(5000) and good.recv() == b"pong"

        # A stranger (and a client without CURVE) never gets through.
        # libzmq does not reconnect after a ZAP refusal: many attempts = many sockets.
        attempts = 12
        for secret in [keys["stranger"]] * attempts + [None]:
            c = _client(ctx, secret, curve.public_key)
            clients.append(c)
            c.connect(endpoint)
            c.send(b"let me in", flags=zmq.NOBLOCK)
        end = time.monotonic() + 8.0
        stranger = zmq.auth.load_certificate(keys["stranger"])[0].decode()
        while curve.refused.get(stranger, 0) < attempts and time.monotonic() < end:
            assert not server.poll(50), "a refused client's message was delivered"
        assert curve.refused.get(stranger, 0) == attempts, curve.refused
        assert not server.poll(200)
    finally:
        for c in clients:
            c.close(linger=0)
        server.close(linger=0)
        curve.close()
    refusals = [r for r in caplog.records if "refused" in r.getMessage()]
    assert len(refusals) == 1, [r.getMessage() for r in refusals]
    assert stranger in refusals[0].getMessage() and refusals[0].levelno == logging.WARNING
    admitted = [r for r in caplog.records if "admitted" in r.getMessage()]
    assert len(admitted) == 1 and "laptop" in admitted[0].getMessage()


def test_curve_refuses_a_socket_of_another_context(
    keys: dict[str, Path], ctx: zmq.Context[Any]
) -> None:
    other: zmq.Context[Any] = zmq.Context()
    try:
        with CurveServer(keys["server_secret"], keys["clients"], ctx) as curve:
            s = other.socket(zmq.PUB)
            with pytest.raises(ValueError, match="another ZMQ context"):
                curve.apply(s)
            s.close(linger=0)
            loop = ctx.socket(zmq.PUB)
            assert not secure_bind(loop, "status.endpoint", "tcp://127.0.0.1:*", curve)
            assert not loop.curve_server  # loopback stays plain
            loop.close(linger=0)
    finally:
        other.term()


def test_from_config_needs_both_keys(keys: dict[str, Path], ctx: zmq.Context[Any]) -> None:
    sec = load_default().security
    assert CurveServer.from_config(sec, ctx) is None
    only_dir = dataclasses.replace(sec, curve_allowed_clients_dir=str(keys["clients"]))
    with pytest.raises(ConfigError) as e:
        CurveServer.from_config(only_dir, ctx)
    assert e.value.key == "security.curve_secret_key_file"
    only_key = dataclasses.replace(sec, curve_secret_key_file=str(keys["server_secret"]))
    with pytest.raises(ConfigError) as e:
        CurveServer.from_config(only_key, ctx)
    assert e.value.key == "security.curve_allowed_clients_dir"
