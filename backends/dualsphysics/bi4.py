"""Reader of DualSPHysics's binary files (JBinaryData: ``Part_XXXX.bi4``, ``Part_Head.ibi4``,
``Case.bi4``, ...), written from the format as the engine's ``JBinaryData.cpp`` defines it.

A file is a 64-byte header (60 characters ``#FileJBD <code>`` padded with blanks,
a byte-order byte, plus 10 where sizes are 64-bit, a 64-bit flag and two unused
bytes) followed by one *item*. An item is

* uint32 size of its definition, then the definition: the string ``"\\nITEM\\n"``, its
  name, two booleans (hidden, values hidden; each an int32), the float and double
  print formats (strings), uint32 counts of arrays and of child items, uint32 size of
  its value block;
* the value block (when its size is not zero): ``"\\nVALUES"``, uint32 count, then per
  value its name, an int32 type code and the value;
* its arrays: uint32 size of the array definition, then ``"\\nARRAY"``, name, boolean
  hidden, int32 type, element count and byte size (uint32, or uint64 in a 64-bit
  file), then the raw elements;
* its child items, the same way.

A *list file* (``PartOut_XXX.obi4``, ``PartInfo.ibi4``) appends further items, one
per PART, after the first (:func:`parse_bi4_list`).

Strings are a uint32 length and that many bytes. Numbers are in the writer's byte
order (little-endian on every machine DualSPHysics runs on; a big-endian file is
refused). Nothing here depends on the engine's code; only its file layout is used.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Bi4FormatError", "Item", "parse_bi4", "parse_bi4_list", "read_bi4", "read_bi4_list"]

HEADER_SIZE = 64
_ITEM, _VALUES, _ARRAY = b"\nITEM\n", b"\nVALUES", b"\nARRAY"

#: JBinaryDataDef::TpData -> (numpy dtype, components); text (1) is special
_TYPES: dict[int, tuple[str, int]] = {
    2: ("<i4", 1),    # bool, stored as int
    3: ("<i1", 1),    # char
    4: ("<u1", 1),    # uchar
    5: ("<i2", 1),    # short
    6: ("<u2", 1),    # ushort
    7: ("<i4", 1),    # int
    8: ("<u4", 1),    # uint
    9: ("<i8", 1),    # llong
    10: ("<u8", 1),   # ullong
    11: ("<f4", 1),   # float
    12: ("<f8", 1),   # double
    20: ("<i4", 3),   # int3
    21: ("<u4", 3),   # uint3
    22: ("<f4", 3),   # float3
    23: ("<f8", 3),   # double3
}
TEXT = 1


class Bi4FormatError(ValueError):
    """A file that is not, or not entirely, a JBinaryData file."""


@dataclass
class Item:
    """One JBinaryData item: its values, its arrays (numpy, triples as (n, 3)), its children."""

    name: str
    values: dict[str, Any] = field(default_factory=dict)
    arrays: dict[str, Any] = field(default_factory=dict)
    items: list["Item"] = field(default_factory=list)

    def item(self, name: str) -> "Item":
        """The first child called ``name`` (KeyError if none)."""
        for it in self.items:
            if it.name == name:
                return it
        raise KeyError(f"no item '{name}' in item '{self.name}' "
                       f"(children: {', '.join(i.name for i in self.items) or 'none'})")

    def find(self, name: str) -> "Item | None":
        """The first item called ``name`` in this item or below it, depth first."""
        if self.name == name:
            return self
        for it in self.items:
            got = it.find(name)
            if got is not None:
                return got
        return None


class _Reader:
    def __init__(self, buf: bytes, si64: bool, source: str):
        self.buf, self.pos, self.si64, self.source = buf, 0, si64, source

    def _take(self, n: int) -> bytes:
        end = self.pos + n
        if n < 0 or end > len(self.buf):
            raise Bi4FormatError(f"{self.source}: truncated at byte {self.pos + HEADER_SIZE} "
                                 f"(wanted {n} more bytes, {len(self.buf) - self.pos} left)")
        out = self.buf[self.pos:end]
        self.pos = end
        return out

    def u32(self) -> int:
        return struct.unpack("<I", self._take(4))[0]

    def i32(self) -> int:
        return struct.unpack("<i", self._take(4))[0]

    def count(self) -> int:
        return struct.unpack("<Q", self._take(8))[0] if self.si64 else self.u32()

    def string(self) -> bytes:
        return self._take(self.u32())

    def text(self) -> str:
        return self.string().decode("latin-1")

    def expect(self, code: bytes) -> None:
        at = self.pos
        got = self.string()
        if got != code:
            raise Bi4FormatError(f"{self.source}: expected {code!r} at byte {at + HEADER_SIZE}, "
                                 f"found {got[:16]!r}")

    def value(self, tp: int) -> Any:
        if tp == TEXT:
            return self.text()
        if tp not in _TYPES:
            raise Bi4FormatError(f"{self.source}: unknown value type {tp} at byte "
                                 f"{self.pos + HEADER_SIZE}")
        dtype, ncomp = _TYPES[tp]
        size = np.dtype(dtype).itemsize * ncomp
        arr = np.frombuffer(self._take(size), dtype=dtype)
        if tp == 2:
            return bool(arr[0])
        if ncomp == 3:
            return tuple(arr.tolist())
        return arr[0].item()

    def array(self) -> tuple[str, Any]:
        self.u32()  # size of the definition
        self.expect(_ARRAY)
        name = self.text()
        self.i32()  # hidden
        tp = self.i32()
        n, nbytes = self.count(), self.count()
        if tp == TEXT:
            return name, [self.text() for _ in range(n)]
        if tp not in _TYPES:
            raise Bi4FormatError(f"{self.source}: array '{name}' has unknown type {tp}")
        dtype, ncomp = _TYPES[tp]
        if nbytes != np.dtype(dtype).itemsize * ncomp * n:
            raise Bi4FormatError(f"{self.source}: array '{name}' declares {nbytes} bytes for "
                                 f"{n} elements of type {tp}")
        data = np.frombuffer(self._take(nbytes), dtype=dtype).copy()
        return name, (data.reshape(n, 3) if ncomp == 3 else data)

    def item(self) -> Item:
        self.u32()  # size of the definition
        self.expect(_ITEM)
        item = Item(self.text())
        self.i32(), self.i32()  # hidden, values hidden
        self.string(), self.string()  # print formats
        narrays, nitems, svalues = self.u32(), self.u32(), self.u32()
        if svalues:
            end = self.pos + svalues
            self.expect(_VALUES)
            for _ in range(self.u32()):
                name = self.text()
                item.values[name] = self.value(self.i32())
            if self.pos != end:
                raise Bi4FormatError(f"{self.source}: value block of item '{item.name}' "
                                     f"ends at {self.pos}, declared {end}")
        for _ in range(narrays):
            name, arr = self.array()
            item.arrays[name] = arr
        for _ in range(nitems):
            item.items.append(self.item())
        return item


def _open(data: bytes, source: str) -> tuple[str, _Reader]:
    if len(data) < HEADER_SIZE or not data.startswith(b"#FileJBD"):
        raise Bi4FormatError(f"{source}: not a JBinaryData file (no '#FileJBD' header)")
    code = data[9:59].decode("latin-1").strip()
    order, si64 = data[60], data[61]
    if (order - 10 if si64 else order) != 0:
        raise Bi4FormatError(f"{source}: big-endian file (byte order {order}); not supported")
    return code, _Reader(data[HEADER_SIZE:], bool(si64), source)


def parse_bi4(data: bytes, source: str = "<bytes>") -> tuple[str, Item]:
    """(file code, root item) of the bytes of a JBinaryData file."""
    code, reader = _open(data, source)
    return code, reader.item()


def parse_bi4_list(data: bytes, source: str = "<bytes>") -> tuple[str, list[Item]]:
    """(file code, every top-level item in order) of a JBinaryData list file."""
    code, reader = _open(data, source)
    items = [reader.item()]
    while reader.pos < len(reader.buf):
        items.append(reader.item())
    return code, items


def read_bi4(path: str | Path) -> tuple[str, Item]:
    """(file code, root item) of the JBinaryData file at ``path``."""
    path = Path(path)
    return parse_bi4(path.read_bytes(), str(path))


def read_bi4_list(path: str | Path) -> tuple[str, list[Item]]:
    """(file code, top-level items) of the JBinaryData list file at ``path``."""
    path = Path(path)
    return parse_bi4_list(path.read_bytes(), str(path))
