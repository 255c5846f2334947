"""Authenticated ZeroMQ transport: CURVE key pairs and a ZAP allow-list of public keys.

A graph that leaves loopback over tcp must not be readable or writable by
whoever reaches the port. ZeroMQ's CURVE (CurveZMQ: Curve25519 keys, every
frame encrypted and authenticated) with a ZAP handler that admits only the
public keys in an allow-list directory gives that: a peer with an unknown key,
or a plain-tcp peer, completes no handshake, so it receives nothing and
injects nothing.

- :func:`create_keypair` / :func:`list_keys`: ``phd keys create NAME`` and
  ``phd keys list`` (``zmq.auth.create_certificates``: ``NAME.key`` public,
  ``NAME.key_secret`` secret, mode 0600).
- :func:`start_authenticator`: the ZAP handler of a context
  (``zmq.auth.thread.ThreadAuthenticator``) admitting the public keys of a
  directory.
- :func:`curve_server` / :func:`curve_client`: a socket's role and keys. Every
  binding socket of the graph is a server; a connecting socket is a client and
  needs the server's public key.

The launcher and bus wiring (``--transport tcp`` with a bind address, keys in
launch files) is not built on this yet; see docs/safety-supervision.md.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import zmq
import zmq.auth
from zmq.auth.thread import ThreadAuthenticator


class KeyFiles(NamedTuple):
    name: str
    public_file: str
    secret_file: str  # '' when only the public key is there (a peer's)
    public_key: bytes  # Z85


def create_keypair(directory: str, name: str) -> KeyFiles:
    """A new CURVE key pair ``name`` in ``directory`` (created 0700; the secret file 0600).
    FileExistsError when the pair exists: a key is never overwritten."""
    if not name or os.sep in name or name.startswith("."):
        raise ValueError(f"key name: expected a plain file name, got {name!r}")
    os.makedirs(directory, mode=0o700, exist_ok=True)
    for suffix in (".key", ".key_secret"):
        if os.path.exists(os.path.join(directory, name + suffix)):
            raise FileExistsError(os.path.join(directory, name + suffix))
    public_file, secret_file = zmq.auth.create_certificates(directory, name)
    os.chmod(secret_file, 0o600)
    public, _ = zmq.auth.load_certificate(public_file)
    return KeyFiles(name, public_file, secret_file, public)


def list_keys(directory: str) -> list[KeyFiles]:
    """The key pairs and public keys in ``directory``, by name."""
    out = []
    if not os.path.isdir(directory):
        return out
    for f in sorted(os.listdir(directory)):
        if not f.endswith(".key"):
            continue
        name = f[:-len(".key")]
        public, _ = zmq.auth.load_certificate(os.path.join(directory, f))
        secret = os.path.join(directory, name + ".key_secret")
        out.append(KeyFiles(name, os.path.join(directory, f), secret if os.path.exists(secret) else "", public))
    return out


def load_secret(secret_file: str) -> tuple[bytes, bytes]:
    """(public, secret) of a ``.key_secret`` file."""
    public, secret = zmq.auth.load_certificate(secret_file)
    if secret is None:
        raise ValueError(f"{secret_file}: no secret key in it")
    return public, secret


def start_authenticator(ctx: zmq.Context, allowed_dir: str) -> ThreadAuthenticator:
    """ZAP for every CURVE server socket of ``ctx``: only the public keys in ``allowed_dir`` (``*.key``)
    are admitted. Stop it with ``.stop()`` before the context terminates."""
    auth = ThreadAuthenticator(ctx)
    auth.start()
    auth.configure_curve(domain="*", location=allowed_dir)
    return auth


def curve_server(sock: zmq.Socket, public: bytes, secret: bytes) -> None:
    """``sock`` (before bind) accepts only CURVE peers the context's authenticator admits."""
    sock.curve_publickey, sock.curve_secretkey = public, secret
    sock.curve_server = True


def curve_client(sock: zmq.Socket, public: bytes, secret: bytes, server_public: bytes) -> None:
    """``sock`` (before connect) talks CURVE to a server whose public key is ``server_public``."""
    sock.curve_publickey, sock.curve_secretkey = public, secret
    sock.curve_serverkey = server_public
