"""``phd keys create|list``: CURVE key pairs for authenticated tcp graphs (``passive_haptics.graph.auth``)."""

from __future__ import annotations

import json
import os

from passive_haptics.cli.args import add_json
from passive_haptics.errors import CliError
from passive_haptics.graph.auth import create_keypair, list_keys

DEFAULT_KEYS_DIR = os.path.join("~", ".config", "phd", "keys")


def cmd_keys_create(args) -> int:
    directory = os.path.expanduser(args.dir)
    try:
        k = create_keypair(directory, args.name)
    except FileExistsError as exc:
        raise CliError(f"NAME {args.name}: a key pair of that name exists ({exc}); keys are never overwritten") from None
    except ValueError as exc:
        raise CliError(f"NAME {args.name!r}: {exc}") from None
    print(f"{k.name}: public {k.public_file}, secret {k.secret_file} (mode 0600)\npublic key {k.public_key.decode()}")
    return 0


def cmd_keys_list(args) -> int:
    keys = list_keys(os.path.expanduser(args.dir))
    if args.json:
        print(json.dumps([{"name": k.name, "public_key": k.public_key.decode(), "public_file": k.public_file,
                           "secret_file": k.secret_file or None} for k in keys], indent=1))
        return 0
    for k in keys:
        print(f"{k.name:<20} {k.public_key.decode()}  {'pair' if k.secret_file else 'public only'}")
    if not keys:
        print(f"no keys in {args.dir} (create one with 'phd keys create NAME')")
    return 0


def register(sub) -> None:
    k = sub.add_parser("keys", help="CURVE key pairs for authenticated tcp graphs").add_subparsers(dest="keys_cmd", metavar="CMD")
    kc = k.add_parser("create", help="create a key pair NAME.key / NAME.key_secret")
    kc.add_argument("name", metavar="NAME")
    kc.add_argument("--dir", default=DEFAULT_KEYS_DIR, help=f"key directory (default {DEFAULT_KEYS_DIR})")
    kc.set_defaults(func=cmd_keys_create)
    kl = k.add_parser("list", help="key pairs and public keys of a directory")
    kl.add_argument("--dir", default=DEFAULT_KEYS_DIR, help=f"key directory (default {DEFAULT_KEYS_DIR})")
    add_json(kl)
    kl.set_defaults(func=cmd_keys_list)
