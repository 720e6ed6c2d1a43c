"""Typed parameter store with each firmware's PARAM_VALUE encoding (docs/simulator.md)."""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from enum import IntEnum
from importlib import resources

_INT_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}
"""MAV_PARAM_TYPE UINT8, INT8, UINT16, INT16, UINT32, INT32 -> its struct format."""


def _int_range(fmt: str) -> tuple[int, int]:
    bits = 8 * struct.calcsize(fmt)
    if fmt[1].isupper():  # unsigned
        return 0, (1 << bits) - 1
    return -(1 << (bits - 1)), (1 << (bits - 1)) - 1


_INT_RANGES = {ptype: _int_range(fmt) for ptype, fmt in _INT_FORMATS.items()}


class Encoding(IntEnum):
    C_CAST = 0
    BYTEWISE = 1


def _f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def coerce(ptype: int, value: float) -> float | int:
    """Clamp/round a value into the parameter's type."""
    if ptype in _INT_RANGES:
        lo, hi = _INT_RANGES[ptype]
        if isinstance(value, float) and not math.isfinite(value):
            return lo if value < 0 else 0
        return max(lo, min(hi, round(value)))
    return _f32(float(value))


def encode_value(ptype: int, value: float | int, encoding: Encoding) -> float:
    """The float that goes into PARAM_VALUE.param_value / PARAM_SET.param_value."""
    if ptype in _INT_FORMATS and encoding is Encoding.BYTEWISE:
        raw = struct.pack(_INT_FORMATS[ptype], int(value)).ljust(4, b"\x00")
        return float(struct.unpack("<f", raw)[0])
    return float(value)


def decode_value(ptype: int, wire: float, encoding: Encoding) -> float | int:
    """Inverse of :func:`encode_value` (wire float -> typed value)."""
    if ptype in _INT_FORMATS and encoding is Encoding.BYTEWISE:
        fmt = _INT_FORMATS[ptype]
        return int(struct.unpack(fmt, struct.pack("<f", wire)[: struct.calcsize(fmt)])[0])
    return coerce(ptype, wire)


@dataclass
class Param:
    name: str
    ptype: int
    value: float | int


def load_table(name: str) -> list[tuple[str, int, float | int]]:
    """Load a shipped default table (``ardupilot_copter`` or ``px4_sih``)."""
    text = resources.files("nectar_async.sim").joinpath("data", f"{name}.json").read_text("utf-8")
    return [(str(pname), int(ptype), value) for pname, ptype, value in json.loads(text)["params"]]


class ParamStore:
    """Ordered, typed parameters; index order is the list order."""

    def __init__(self, table: list[tuple[str, int, float | int]], encoding: Encoding) -> None:
        self.encoding = encoding
        self._list: list[Param] = []
        self._by_name: dict[str, int] = {}
        self.version = 0
        """Bumped by every change made through the store (what is derived is cached by it)."""
        for name, ptype, value in table:
            self.add(name, ptype, value)

    # --- container -----------------------------------------------------
    def add(self, name: str, ptype: int, value: float | int) -> None:
        self.version += 1
        if name in self._by_name:
            self._list[self._by_name[name]].value = coerce(ptype, value)
            return
        self._by_name[name] = len(self._list)
        self._list.append(Param(name, ptype, coerce(ptype, value)))

    def rename(self, old: str, new: str, scale: float = 1.0) -> None:
        """Rename in place (same index), rescaling the value."""
        self.version += 1
        idx = self._by_name.pop(old)
        p = self._list[idx]
        p.name = new
        p.value = coerce(p.ptype, float(p.value) * scale)
        self._by_name[new] = idx

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __len__(self) -> int:
        return len(self._list)

    def __getitem__(self, name: str) -> float | int:
        return self._list[self._by_name[name]].value

    def get(self, name: str, default: float = 0.0) -> float:
        idx = self._by_name.get(name)
        return float(self._list[idx].value) if idx is not None else default

    def first(self, *names_scales: tuple[str, float], default: float) -> float:
        """Value of the first present name, times its scale (for renamed params)."""
        for n, scale in names_scales:
            idx = self._by_name.get(n)
            if idx is not None:
                return float(self._list[idx].value) * scale
        return default

    def set(self, name: str, value: float | int) -> Param:
        p = self._list[self._by_name[name]]
        p.value = coerce(p.ptype, value)
        self.version += 1
        return p

    def index_of(self, name: str) -> int:
        return self._by_name[name]

    def by_index(self, idx: int) -> Param | None:
        if 0 <= idx < len(self._list):
            return self._list[idx]
        return None

    def by_name(self, name: str) -> Param | None:
        idx = self._by_name.get(name)
        return self._list[idx] if idx is not None else None

    def as_dict(self) -> dict[str, float | int]:
        return {p.name: p.value for p in self._list}

    def wire_value(self, p: Param) -> float:
        return encode_value(p.ptype, p.value, self.encoding)

    def hash_check(self) -> int:
        """A 32-bit digest of names and values (PX4's ``_HASH_CHECK`` stand-in)."""
        h = 2166136261
        for p in self._list:
            for b in p.name.encode() + struct.pack("<d", float(p.value)):
                h = ((h ^ b) * 16777619) & 0xFFFFFFFF
        return h
