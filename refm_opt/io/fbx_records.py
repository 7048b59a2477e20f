"""Where a binary FBX file is broken: a walk over its record tree, for error messages.

ufbx says *that* a file failed to load ("Failed to load", "Bad DEFLATE
data") but not where. When it fails, ``locate_problem`` walks the binary
record structure (header; per record: end offset, property count, property
list length, name, properties, nested records; the 7.5+ layout with 64-bit
offsets included) checking every length and offset against its parent and
the file size, and inflating every compressed array, and returns the byte
offset and record path of the first inconsistency. ASCII files get the line
of the first non-text byte or unbalanced brace.
"""

from __future__ import annotations

import struct
import zlib

MAGIC = b"Kaydara FBX Binary  \x00"
_SCALARS = {b"Y": 2, b"C": 1, b"I": 4, b"F": 4, b"D": 8, b"L": 8}
_ARRAYS = {b"f": 4, b"d": 8, b"l": 8, b"i": 4, b"b": 1}
_MAX_DEPTH = 64


class _Broken(Exception):
    def __init__(self, offset: int, what: str):
        super().__init__(what)
        self.offset, self.what = offset, what


def _properties(data: bytes, pos: int, end: int, count: int, name: str) -> None:
    for k in range(count):
        if pos >= end:
            raise _Broken(pos, f"record {name!r}: property {k} starts past the property list")
        code = data[pos:pos + 1]
        pos += 1
        if code in _SCALARS:
            pos += _SCALARS[code]
        elif code in _ARRAYS:
            if pos + 12 > end:
                raise _Broken(pos, f"record {name!r}: array property {k} header runs past the property list")
            length, encoding, size = struct.unpack_from("<III", data, pos)
            pos += 12
            if pos + size > end:
                raise _Broken(pos, f"record {name!r}: array property {k} of {size} bytes runs past the property list")
            if encoding == 1:
                try:
                    raw = zlib.decompress(data[pos:pos + size])
                except zlib.error:
                    raise _Broken(pos, f"record {name!r}: array property {k} is not valid zlib data") from None
                if len(raw) != length * _ARRAYS[code]:
                    raise _Broken(pos, f"record {name!r}: array property {k} inflates to {len(raw)} bytes, "
                                       f"expected {length * _ARRAYS[code]}")
            elif encoding != 0 or size != length * _ARRAYS[code]:
                raise _Broken(pos - 12, f"record {name!r}: array property {k} has encoding {encoding}, size {size}")
            pos += size
        elif code in (b"S", b"R"):
            if pos + 4 > end:
                raise _Broken(pos, f"record {name!r}: string property {k} runs past the property list")
            (size,) = struct.unpack_from("<I", data, pos)
            pos += 4 + size
        else:
            raise _Broken(pos - 1, f"record {name!r}: unknown property type {code!r}")
        if pos > end:
            raise _Broken(pos, f"record {name!r}: property {k} runs past the property list")
    if pos != end:
        raise _Broken(pos, f"record {name!r}: property list ends at byte {pos}, declared {end}")


def _records(data: bytes, pos: int, end: int, wide: bool, trail: str, depth: int) -> None:
    head = 25 if wide else 13
    fmt = "<QQQB" if wide else "<IIIB"
    while pos + head <= end:
        rec_end, count, list_len, name_len = struct.unpack_from(fmt, data, pos)
        if rec_end == 0:  # the null record closes a list
            return
        name_at = pos + head
        name = data[name_at:name_at + name_len].decode("ascii", "replace")
        path = f"{trail}/{name}" if trail else name
        if rec_end <= pos or rec_end > end:
            raise _Broken(pos, f"record {path!r}: end offset {rec_end} outside its parent (bytes {pos}..{end})")
        props_at = name_at + name_len
        if props_at + list_len > rec_end:
            raise _Broken(pos, f"record {path!r}: property list of {list_len} bytes runs past the record")
        _properties(data, props_at, props_at + list_len, count, path)
        if depth >= _MAX_DEPTH:
            raise _Broken(pos, f"record {path!r}: nested deeper than {_MAX_DEPTH}")
        if props_at + list_len < rec_end:
            _records(data, props_at + list_len, rec_end, wide, path, depth + 1)
        pos = rec_end
    if pos < end and trail:
        raise _Broken(pos, f"records under {trail!r} end {end - pos} bytes early")


def locate_problem(data: bytes) -> tuple[str, str] | None:
    """(place, what) of the first inconsistency: place ``"byte N"`` (binary) or ``"line N"`` (ASCII); None if none."""
    if not data.startswith(MAGIC):
        if data.startswith(b"Kaydara FBX Binary"):
            return "byte 0", "malformed binary FBX header"
        text = data.decode("utf-8", "replace")
        if "FBXHeaderExtension" not in text[:65536] and not text.lstrip().startswith("; FBX"):
            return "line 1", "not an FBX file (neither the binary magic nor an ASCII FBX header)"
        depth, lines = 0, text.splitlines()
        for n, line in enumerate(lines, start=1):
            if "\ufffd" in line or "\x00" in line:
                return f"line {n}", "bytes that are not text"
            depth += line.count("{") - line.count("}")
            if depth < 0:
                return f"line {n}", "a closing brace without an opening one"
        return (f"line {len(lines)}", f"{depth} unclosed braces at the end") if depth else None
    if len(data) < 27:
        return "byte 0", "truncated binary FBX header"
    (version,) = struct.unpack_from("<I", data, 23)
    try:
        _records(data, 27, len(data), version >= 7500, "", 0)
    except _Broken as broken:
        return f"byte {broken.offset}", broken.what
    return None
