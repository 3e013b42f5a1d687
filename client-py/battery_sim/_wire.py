"""battery.v1 messages read from and written to their wire bytes with NumPy.

A 256-cell StepResponse is fifteen packed arrays. Turning protobuf's Python objects into
NumPy arrays costs about 100 us a step, as much again as the gRPC call; here each packed
array is one `np.frombuffer` over the received bytes. The reader follows the message
descriptors, so it knows every field the stubs know and skips the ones they do not.
It reads the canonical encoding (each repeated scalar packed, every field once), which is
what protobuf writes; anything else is put in that form by protobuf first.
"""

from __future__ import annotations

import functools
import struct

import numpy as np
from google.protobuf import message_factory
from google.protobuf.descriptor import Descriptor, FieldDescriptor

# Wire types (https://protobuf.dev/programming-guides/encoding/).
_VARINT, _I64, _LEN, _I32 = 0, 1, 2, 5

# The field types of battery.v1 that travel as varints (read as bool, or as int64).
_VARINT_TYPES = {
    FieldDescriptor.TYPE_BOOL,
    FieldDescriptor.TYPE_ENUM,
    FieldDescriptor.TYPE_UINT32,
    FieldDescriptor.TYPE_UINT64,
}


class _NotCanonical(Exception):
    """The bytes are valid protobuf, but not in the one form the fast reader takes."""


def _varint(buf: bytes, pos: int) -> tuple:
    """The varint at `pos` and the position after it."""
    value, shift = 0, 0
    while True:
        b = buf[pos]
        pos += 1
        value |= (b & 0x7F) << shift
        if b < 0x80:
            return value, pos
        shift += 7


def _encode_varint(value: int) -> bytes:
    out = bytearray()
    while value >= 0x80:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


_LE_F64, _U8 = np.dtype("<f8"), np.dtype(np.uint8)
_unpack_double = struct.Struct("<d").unpack_from

# How a field is read: a kind, what it is stored as, and its message type if it has one.
_DOUBLES, _VARINTS, _MESSAGE, _MESSAGES, _DOUBLE, _SCALAR_VARINT, _STRING = range(7)


@functools.lru_cache(maxsize=None)
def _plan(desc: Descriptor) -> tuple:
    """How `desc` is read: per key (field number and the wire type protobuf writes it on)
    (name, kind, dtype, message type); the defaults; and the field numbers."""
    keys, defaults = {}, {}
    for f in desc.fields:
        dtype, wire = None, _LEN
        if f.type == FieldDescriptor.TYPE_MESSAGE:
            kind = _MESSAGES if f.is_repeated else _MESSAGE
            default = [] if f.is_repeated else None
        elif f.type == FieldDescriptor.TYPE_DOUBLE:
            if f.is_repeated:
                kind, dtype, default = _DOUBLES, np.dtype(np.float64), np.zeros(0)
            else:
                kind, dtype, default, wire = _DOUBLE, float, 0.0, _I64
        elif f.type in _VARINT_TYPES:
            if f.is_repeated:
                kind, dtype = _VARINTS, np.dtype(bool if f.type == FieldDescriptor.TYPE_BOOL else np.int64)
                default = np.zeros(0, dtype=dtype)
            else:
                kind, dtype, wire = _SCALAR_VARINT, bool if f.type == FieldDescriptor.TYPE_BOOL else int, _VARINT
                default = dtype()
        elif f.type == FieldDescriptor.TYPE_STRING and not f.is_repeated:
            kind, default = _STRING, ""
        else:
            raise TypeError(f"{f.full_name}: field type {f.type} is not read here")
        keys[f.number << 3 | wire] = (f.name, kind, dtype, f.message_type)
        defaults[f.name] = default
    return keys, defaults, frozenset(f.number for f in desc.fields)


@functools.lru_cache(maxsize=None)
def _message_class(desc: Descriptor) -> type:
    return message_factory.GetMessageClass(desc)


def _skip(buf: bytes, pos: int, wire: int) -> int:
    """The position after the value on `wire` at `pos`."""
    if wire == _VARINT:
        return _varint(buf, pos)[1]
    if wire == _I64:
        return pos + 8
    if wire == _LEN:
        size, at = _varint(buf, pos)
        return at + size
    if wire == _I32:
        return pos + 4
    raise _NotCanonical(f"wire type {wire}")  # groups: never in battery.v1


def _read(buf: bytes, pos: int, end: int, desc: Descriptor) -> dict:
    keys, defaults, numbers = _plan(desc)
    out = dict(defaults)
    while pos < end:
        field_at = pos
        key = buf[pos]
        if key < 0x80:
            pos += 1
        else:
            key, pos = _varint(buf, pos)
        field = keys.get(key)
        if field is None:
            if key >> 3 in numbers:
                raise _NotCanonical(f"field {key >> 3} on wire type {key & 7}")  # e.g. an unpacked array
            pos = _skip(buf, pos, key & 7)  # a field newer than these stubs
            continue
        name, kind, dtype, message = field
        if kind == _DOUBLE:
            out[name] = _unpack_double(buf, pos)[0]
            pos += 8
            continue
        if kind == _SCALAR_VARINT:
            value, pos = _varint(buf, pos)
            out[name] = dtype(value)
            continue
        size = buf[pos]  # the rest are on _LEN
        if size < 0x80:
            at = pos + 1
        elif buf[pos + 1] < 0x80:  # 128 B to 16 KiB: a 256-cell array
            size, at = (size & 0x7F) | buf[pos + 1] << 7, pos + 2
        else:
            size, at = _varint(buf, pos)
        pos = at + size
        if kind == _DOUBLES or kind == _VARINTS:
            if out[name] is not defaults[name]:
                raise _NotCanonical(name)  # packed in pieces
            # A copy: aligned, native and writable. (Positional arguments: keywords double
            # frombuffer's time.)
            if kind == _DOUBLES:
                out[name] = np.frombuffer(buf, _LE_F64, size >> 3, at).astype(dtype)
            elif buf[at:pos].isascii():  # every value below 128: one byte each
                out[name] = np.frombuffer(buf, _U8, size, at).astype(dtype)
            else:  # protobuf's C parser beats NumPy at longer varints
                parsed = _message_class(desc).FromString(buf[field_at:pos])
                out[name] = np.asarray(getattr(parsed, name), dtype=dtype)
        elif kind == _MESSAGE:
            if out[name] is not None:
                raise _NotCanonical(name)  # protobuf merges the pieces
            out[name] = _read(buf, at, pos, message)
        elif kind == _MESSAGES:
            if out[name] is defaults[name]:
                out[name] = []
            out[name].append(_read(buf, at, pos, message))
        else:  # _STRING
            out[name] = bytes(buf[at:pos]).decode()
    return out


def read(data: bytes, desc: Descriptor) -> dict:
    """The message of type `desc` in `data` as a dict: repeated scalars as NumPy arrays
    (double as float64, bool as bool, the rest int64), nested messages as dicts (None when
    absent), repeated messages as lists of dicts, other scalars as Python values."""
    try:
        return _read(data, 0, len(data), desc)
    except _NotCanonical:
        # Valid, but not as protobuf writes it (an unpacked array, a field in pieces).
        data = _message_class(desc).FromString(data).SerializeToString()
        return _read(data, 0, len(data), desc)


def packed_doubles(number: int, values: np.ndarray) -> bytes:
    """Field `number` holding `values` as a packed repeated double (nothing when empty)."""
    data = np.ascontiguousarray(values, dtype="<f8").tobytes()
    if not data:
        return b""
    return _encode_varint(number << 3 | _LEN) + _encode_varint(len(data)) + data


def string(number: int, value: str) -> bytes:
    """Field `number` holding the string `value` (nothing when empty)."""
    data = value.encode()
    if not data:
        return b""
    return _encode_varint(number << 3 | _LEN) + _encode_varint(len(data)) + data
