"""The message reference, rendered from the definitions (``phd msg doc -o docs/messages.md``)."""

from __future__ import annotations

from .schema import HEADER, KINDS, MAP_MAX_ENTRIES, MAX_ITEMS, MAX_JOINTS, NAME_MAX_BYTES, REGISTRY, TEXT_MAX_BYTES
from .types import MODE_NAMES


def _row(f) -> str:
    shape = "" if f.length is None else str(f.length)
    required = "yes" if f.required else f"no (default {f.default() if callable(f.default) else f.default!r})"
    return f"| `{f.name}` | {f.kind} | {shape} | {f.unit or '–'} | {required} | {f.doc} |"


def render_markdown() -> str:
    lines = [
        "# Message reference",
        "",
        "Generated from `messages/types.py` by `phd msg doc -o docs/messages.md`; a test keeps the two in agreement.",
        "",
        "Every message is one msgpack map on the wire, in a two-frame ZeroMQ message `[topic + NUL, payload]`.",
        "Decoding checks the type name, the schema version, that every required field is present, the lengths",
        "and that every number is finite; a message that fails is counted in `decode_errors` and dropped.",
        "A length named `joints` is shared by every field of the message that names it.",
        "A message of an older version that the type knows how to upgrade (`MessageType.upgrades`: Scene 1, whose",
        "walls were JSON text) is read as the current version, so older records replay and replan.",
        "",
        f"Every message is bounded: a `joints` array has at most {MAX_JOINTS} elements, any other array of any",
        f"length at most {MAX_ITEMS}, a map at most {MAP_MAX_ENTRIES} entries; a string field at most {TEXT_MAX_BYTES} bytes",
        f"of UTF-8, a map key or an item of a `str[]` at most {NAME_MAX_BYTES}. A type's largest valid message follows",
        "(`MessageType.max_size_bytes`, below); a publisher refuses a larger one, and a node's socket drops the",
        "connection to a publisher that sends one before reading it (docs/safety.md).",
        "",
        "## Header (every message)",
        "",
        "| field | kind | length | unit | required | meaning |",
        "|---|---|---|---|---|---|",
        *(_row(f) for f in HEADER),
        "",
        "Kinds: " + "; ".join(f"`{k}` {v}" for k, v in KINDS.items()) + ".",
        "",
        "Brake modes (`BrakeCommand.mode`): " + ", ".join(f"{k} {v}" for k, v in MODE_NAMES.items()) + ".",
        "",
    ]
    for name, t in sorted(REGISTRY.items()):
        lines += [f"## {name} (version {t.version})", "", t.doc, f"At most {t.max_size_bytes} bytes.", "",
                  "| field | kind | length | unit | required | meaning |", "|---|---|---|---|---|---|",
                  *(_row(f) for f in t.fields), ""]
    return "\n".join(lines)
