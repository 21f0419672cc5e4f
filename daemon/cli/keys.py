"""``foveate keys DIR [--name NAME]``: make a CURVE key pair.

Writes ``DIR/NAME.key`` (the public key: give it to the other side; a client's goes into
the daemon's ``curve_allowed_clients_dir``) and ``DIR/NAME.key_secret`` (the secret key,
mode 0600: the daemon's ``curve_secret_key_file``, or the client's own), in ``zmq.auth``'s
certificate format, and prints both paths and the public key. Existing files are not
overwritten unless ``--force`` is given.
"""

from __future__ import annotations

import argparse
import os
import re
import sys
from pathlib import Path
from typing import Any

import zmq.auth

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


def add_parser(sub: Any) -> None:
    """Register the ``keys`` subcommand."""
    p = sub.add_parser("keys", help="create a CURVE key pair for non-loopback endpoints")
    p.add_argument("dir", metavar="DIR", help="directory to write the key files to")
    p.add_argument("--name", default="server", help="base name of the files (default: server)")
    p.add_argument("--force", action="store_true", help="overwrite existing key files")
    p.set_defaults(func=cmd_keys)


def create_key_pair(
    directory: str | os.PathLike[str], name: str, *, force: bool = False
) -> tuple[Path, Path, str]:
    """Write ``NAME.key`` and ``NAME.key_secret`` (0600) in ``directory`` (made 0700 if
    missing). Returns ``(public file, secret file, public key)``. Raises ValueError for a bad
    name, FileExistsError when a file exists and ``force`` is False."""
    if not _NAME.match(name):
        raise ValueError(
            f"key name {name!r} must be 1-64 letters, digits, '.', '_' or '-' (no path)"
        )
    d = Path(directory)
    public_file, secret_file = d / f"{name}.key", d / f"{name}.key_secret"
    if not force:
        for f in (public_file, secret_file):
            if f.exists():
                raise FileExistsError(f"{f} exists (use --force to overwrite it)")
    old_umask = os.umask(0o077)  # the secret file never exists with wider permissions
    try:
        d.mkdir(mode=0o700, parents=True, exist_ok=True)
        if force:
            for f in (public_file, secret_file):
                f.unlink(missing_ok=True)
        pub, sec = zmq.auth.create_certificates(d, name)
    finally:
        os.umask(old_umask)
    os.chmod(sec, 0o600)
    os.chmod(pub, 0o644)
    public_key, _ = zmq.auth.load_certificate(pub)
    return Path(pub), Path(sec), public_key.decode("ascii")


def cmd_keys(args: argparse.Namespace) -> int:
    """Entry point of ``foveate keys``."""
    try:
        pub, sec, key = create_key_pair(args.dir, args.name, force=args.force)
    except (ValueError, OSError) as exc:
        print(f"foveate keys: {exc}", file=sys.stderr)
        return 1
    print(f"public key file: {pub}")
    print(f"secret key file: {sec} (mode 0600; keep it private)")
    print(f"public key: {key}")
    return 0
