"""Generate the Python DDS types of PX4's uORB messages (what the uXRCE-DDS bridge carries).

::

    python -m nectar_async.tools.gen_px4_dds_types \\
        --msg-dir PX4-Autopilot/msg \\
        --dds-topics PX4-Autopilot/src/modules/uxrce_dds_client/dds_topics.yaml \\
        --px4-version v1.16.0 --source "px4_msgs tag v1.16.0 (commit 392e831c...)" \\
        --extra-topic out:log_message:LogMessage \\
        --out nectar_async/interfaces/px4_msgs_v1_16.py VehicleStatus VehicleCommand ...

PX4's ``msg/*.msg`` files are the schema: the agent puts each uORB message on the wire as
XCDR1 (plain CDR, little endian, natural alignment) in declaration order, with no type
information, under the DDS type name ``px4_msgs::msg::dds_::<Name>_``. A type that does not
match the firmware's byte for byte is not refused: it silently decodes garbage. So the
generated module is pinned to one PX4 release (one module per supported release: see
``nectar_async.interfaces.px4_dds.MESSAGE_SETS``), records the release, the commit its
.msg files came from (``SOURCE``) and every type's serialized size (computed here from
the .msg declarations, independently of cyclonedds); tests compare those sizes with what
cyclonedds serializes and each type's field layout with a checked-in fingerprint.

Only the named messages (and the messages they nest) are generated. ``--dds-topics`` (PX4's
``src/modules/uxrce_dds_client/dds_topics.yaml``) supplies the topic -> type mapping of the
bridge for those messages (``vehicle_gps_position`` is a ``SensorGps``); ``--extra-topic
out:log_message:LogMessage`` adds a topic a stock dds_topics.yaml does not bridge (users add
it to their build). A message with ``MESSAGE_VERSION`` > 0 gets the ``_v<N>`` topic suffix,
as PX4 >= 1.16 names them (PX4 1.15 has no message versions: no suffix).
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml

__all__ = ["Field", "Message", "generate", "main", "parse_msg", "serialized_size"]

logger = logging.getLogger(__name__)

PRIMITIVES: dict[str, tuple[str, int]] = {
    # .msg type -> (cyclonedds annotation, size = alignment in XCDR1)
    "bool": ("bool", 1),
    "char": ("types.uint8", 1),
    "byte": ("types.uint8", 1),
    "int8": ("types.int8", 1),
    "uint8": ("types.uint8", 1),
    "int16": ("types.int16", 2),
    "uint16": ("types.uint16", 2),
    "int32": ("types.int32", 4),
    "uint32": ("types.uint32", 4),
    "int64": ("types.int64", 8),
    "uint64": ("types.uint64", 8),
    "float32": ("types.float32", 4),
    "float64": ("types.float64", 8),
}
_DEFAULTS = {"bool": "False", "float32": "0.0", "float64": "0.0"}

_FIELD_RE = re.compile(
    r"^(?P<type>[A-Za-z][A-Za-z0-9_/]*)(?:\[(?P<len>\d+)\])?\s+(?P<name>[a-z][a-z0-9_]*)$"
)
_CONST_RE = re.compile(
    r"^(?P<type>[A-Za-z][A-Za-z0-9_]*)\s+(?P<name>[A-Z][A-Z0-9_]*)\s*=\s*(?P<v>\S+)$"
)


@dataclass(frozen=True)
class Field:
    type: str
    """A primitive .msg type or another message's name."""
    name: str
    length: int | None = None
    """Fixed array length (None: a scalar)."""


@dataclass
class Message:
    name: str
    fields: list[Field] = field(default_factory=list)
    constants: dict[str, str] = field(default_factory=dict)

    @property
    def version(self) -> int:
        return int(self.constants.get("MESSAGE_VERSION", "0"))

    @property
    def nested(self) -> list[str]:
        return [f.type for f in self.fields if f.type not in PRIMITIVES]


def parse_msg(name: str, text: str) -> Message:
    """One .msg file: fields in declaration order, constants by name."""
    msg = Message(name)
    for lineno, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        line = re.sub(r"\s+", " ", line)
        c = _CONST_RE.match(line)
        if c is not None:
            msg.constants[c["name"]] = c["v"]
            continue
        m = _FIELD_RE.match(line)
        if m is None:
            raise ValueError(f"{name}.msg:{lineno}: cannot parse {raw.strip()!r}")
        ftype = m["type"].split("/")[-1]  # "px4_msgs/Foo" -> "Foo"
        if ftype == "string" or "<=" in line:
            raise ValueError(f"{name}.msg:{lineno}: unbounded types are not used by PX4 topics")
        length = int(m["len"]) if m["len"] else None
        msg.fields.append(Field(ftype, m["name"], length))
    return msg


def _place(offset: int, ftype: str, messages: dict[str, Message]) -> int:
    """The offset after one element of ``ftype`` placed at ``offset``."""
    prim = PRIMITIVES.get(ftype)
    if prim is not None:
        size = prim[1]
        offset += (-offset) % size
        return offset + size
    for f in messages[ftype].fields:
        for _ in range(f.length or 1):
            offset = _place(offset, f.type, messages)
    return offset


def serialized_size(name: str, messages: dict[str, Message]) -> int:
    """Bytes of one XCDR1 sample after the 4-byte encapsulation header (natural alignment,
    no trailing padding), as PX4's ``ucdr_topic_size_<name>()`` computes it."""
    return _place(0, name, messages)


def _closure(names: list[str], messages: dict[str, Message]) -> list[str]:
    """The named messages and every message they nest, dependencies first."""
    out: list[str] = []

    def visit(n: str, stack: tuple[str, ...]) -> None:
        if n in out:
            return
        if n in stack:
            raise ValueError(f"recursive message {' -> '.join((*stack, n))}")
        if n not in messages:
            raise ValueError(f"no {n}.msg in the message folder")
        for dep in messages[n].nested:
            visit(dep, (*stack, n))
        out.append(n)

    for n in names:
        visit(n, ())
    return out


def _annotation(f: Field) -> str:
    base = PRIMITIVES[f.type][0] if f.type in PRIMITIVES else f.type
    return f"types.array[{base}, {f.length}]" if f.length else base


def _default(f: Field) -> str:
    scalar = _DEFAULTS.get(f.type, "0") if f.type in PRIMITIVES else f"{f.type}()"
    if f.length:
        if f.type in ("uint8", "char", "byte"):  # cyclonedds reads these arrays as bytes
            return f"field(default_factory=lambda: bytes({f.length}))"
        if f.type in PRIMITIVES:
            return f"field(default_factory=lambda: [{scalar}] * {f.length})"
        return f"field(default_factory=lambda: [{scalar} for _ in range({f.length})])"
    if f.type in PRIMITIVES:
        return scalar
    return f"field(default_factory={f.type})"


def topics_for(dds_topics: dict[str, object], wanted: set[str]) -> dict[str, tuple[str, str]]:
    """``{topic name without namespace: (direction "out"/"in", type name)}`` for the
    bridge's topics of the wanted types (from dds_topics.yaml)."""
    out: dict[str, tuple[str, str]] = {}
    for section, direction in (
        ("publications", "out"),
        ("subscriptions", "in"),
        ("subscriptions_multi", "in"),
    ):
        for entry in dds_topics.get(section) or []:  # type: ignore[attr-defined]
            topic = str(entry["topic"])
            tname = str(entry["type"]).split("::")[-1]
            if tname not in wanted:
                continue
            short = topic.rsplit("/", 1)[-1]
            out[short] = (direction, tname)
    return out


def generate(
    messages: dict[str, Message],
    names: list[str],
    topics: dict[str, tuple[str, str]],
    px4_version: str,
    source: str,
) -> str:
    """The generated module's text."""
    order = _closure(names, messages)
    lines = [
        f'"""PX4 {px4_version} uORB messages as cyclonedds IDL types (the uXRCE-DDS bridge).',
        "",
        "GENERATED by nectar_async/tools/gen_px4_dds_types.py from PX4's msg/ folder:",
        f"{source}. Do not edit: a type that differs from the firmware's is not refused",
        "on the wire, it decodes garbage; regenerate for another PX4 release.",
        '"""',
        "",
        "# ruff: noqa: E501",
        "# mypy: ignore-errors",
        "# (cyclonedds' types.array[T, N] annotations are runtime objects mypy cannot read)",
        "# fmt: off",
        "from dataclasses import dataclass, field",
        "",
        "from cyclonedds.idl import IdlStruct, types",
        "",
        f'PX4_VERSION = "{px4_version}"',
        '"""The PX4 release these types were generated from."""',
        "",
        f"SOURCE = {source!r}",
        '"""Where the .msg files came from (repository and commit)."""',
        "",
    ]
    for n in order:
        m = messages[n]
        lines += [
            "",
            "@dataclass",
            f'class {n}(IdlStruct, typename="px4_msgs::msg::dds_::{n}_"):',
            f'    """uORB ``{n}`` (MESSAGE_VERSION {m.version})."""',
            "",
        ]
        for f in m.fields:
            lines.append(f"    {f.name}: {_annotation(f)} = {_default(f)}")
        lines.append("")
    lines += [
        "",
        "SERIALIZED_SIZES: dict[str, int] = {",
        *(f'    "{n}": {serialized_size(n, messages)},' for n in order),
        "}",
        '"""XCDR1 payload bytes of each type (without the 4-byte header), from the .msg files."""',
        "",
        "MESSAGE_VERSIONS: dict[str, int] = {",
        *(f'    "{n}": {messages[n].version},' for n in order),
        "}",
        '"""MESSAGE_VERSION of each type: > 0 adds the ``_v<N>`` suffix to its topic name."""',
        "",
        "TYPES: dict[str, type[IdlStruct]] = {",
        *(f'    "{n}": {n},' for n in order),
        "}",
        "",
        "TOPICS: dict[str, tuple[str, str]] = {",
        *(
            f'    "{t}": ("{d}", "{tn}"),'
            for t, (d, tn) in sorted(topics.items(), key=lambda kv: (kv[1][0] != "out", kv[0]))
        ),
        "}",
        '"""Bridge topic (without namespace or version suffix) -> (direction, type), from',
        'dds_topics.yaml: "out" is published by PX4 (rt/fmu/out/...), "in" is read by it',
        '(rt/fmu/in/...)."""',
    ]
    return "\n".join(lines) + "\n"


def load_messages(msg_dir: Path) -> dict[str, Message]:
    """Every ``*.msg`` of a folder (and its ``versioned/`` subfolder, PX4 >= 1.16)."""
    paths = sorted(msg_dir.glob("*.msg")) + sorted(msg_dir.glob("versioned/*.msg"))
    if not paths:
        raise ValueError(f"{msg_dir}: no .msg files")
    return {p.stem: parse_msg(p.stem, p.read_text(encoding="utf-8")) for p in paths}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    ap.add_argument("--msg-dir", type=Path, required=True, help="PX4's msg/ folder")
    ap.add_argument("--dds-topics", type=Path, required=True, help="PX4's dds_topics.yaml")
    ap.add_argument("--px4-version", required=True, help="the release, e.g. v1.16.0")
    ap.add_argument("--source", default="", help="where the .msg files came from (recorded)")
    ap.add_argument(
        "--extra-topic",
        action="append",
        default=[],
        metavar="DIR:TOPIC:TYPE",
        help="a bridge topic not in dds_topics.yaml, e.g. out:log_message:LogMessage",
    )
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("names", nargs="+", help="message names to generate (nested ones follow)")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    messages = load_messages(args.msg_dir)
    dds = yaml.safe_load(args.dds_topics.read_text(encoding="utf-8")) or {}
    topics = topics_for(dds, set(args.names))
    for extra in args.extra_topic:
        direction, _, rest = str(extra).partition(":")
        topic, _, tname = rest.partition(":")
        if direction not in ("in", "out") or not topic or tname not in args.names:
            raise SystemExit(f"--extra-topic {extra!r}: write in|out:topic:Type (a named type)")
        topics[topic] = (direction, tname)
    text = generate(messages, list(args.names), topics, args.px4_version, args.source or "PX4")
    args.out.write_text(text, encoding="utf-8")
    logger.info("wrote %s: %d types, %d topics", args.out, len(args.names), len(topics))
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
