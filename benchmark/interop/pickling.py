"""Pickles written one entry at a time, in the opcodes of pickle protocol 3.

A PointNetVLAD training pickle lists every scan's negatives: with tens of thousands of training
scans that is hundreds of millions of ints, too many to build as Python objects before pickling.
`PickleStream` writes dicts and lists entry by entry instead, and the numbers of a numpy array in
one vectorised step. It writes plain values (None, bool, int, float, str, lists, tuples and dicts
of them) and two kinds of objects that the reading code defines:

- a numpy array, as the call `numpy.array(list, dtype)`, which every numpy loads (the pickles of
  numpy >= 2 name `numpy._core`, which numpy 1, still common beside MinkowskiEngine, cannot import);
- a `Foreign(module, name, state)`: an instance of the reader's class `module.name` (MinkLoc3Dv2's
  `datasets.base_datasets.TrainingTuple`), made as pickle makes any plain object: `cls.__new__(cls)`
  and then `state` as its attributes, without calling `__init__`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager
from typing import Any, BinaryIO, NamedTuple

import numpy as np

PROTOCOL = 3
BATCH = 1000  # items per SETITEMS / APPENDS, as pickle itself batches them

_PROTO, _STOP, _MARK = b"\x80", b".", b"("
_NONE, _TRUE, _FALSE = b"N", b"\x88", b"\x89"
_BININT, _BININT1, _BININT2, _LONG1 = b"J", b"K", b"M", b"\x8a"
_BINFLOAT, _BINUNICODE = b"G", b"X"
_EMPTY_LIST, _APPENDS, _EMPTY_DICT, _SETITEMS = b"]", b"e", b"}", b"u"
_TUPLE, _EMPTY_TUPLE = b"t", b")"
_GLOBAL, _REDUCE, _NEWOBJ, _BUILD = b"c", b"R", b"\x81", b"b"
_BINPUT, _BINGET = b"q", b"h"


class Foreign(NamedTuple):
    """An instance of class `name` of module `module` in the reading code, with attributes `state`."""

    module: str
    name: str
    state: dict[str, Any]


class AsList(NamedTuple):
    """A 1-D numeric array to write as a plain Python list (not as a numpy array)."""

    values: np.ndarray


class PickleStream:
    """Writes one pickled value to `f`: `write(value)` for a whole value, or `dict()` / `list()`
    to stream a container's entries; `close()` ends the pickle."""

    def __init__(self, f: BinaryIO):
        self._f = f
        self._memo: dict[tuple[str, str], int] = {}
        f.write(_PROTO + bytes([PROTOCOL]))

    def close(self) -> None:
        self._f.write(_STOP)

    def dict(self) -> AbstractContextManager[Callable[[Any, Any], None]]:
        """A dict whose items are given one at a time: `with stream.dict() as put: put(k, v)`."""
        return self._streamed(_EMPTY_DICT, _SETITEMS)

    def list(self) -> AbstractContextManager[Callable[[Any], None]]:
        """A list whose items are given one at a time: `with stream.list() as append: append(v)`."""
        return self._streamed(_EMPTY_LIST, _APPENDS)

    @contextmanager
    def _streamed(self, empty: bytes, add: bytes) -> Iterator[Callable[..., None]]:
        """A container filled by `add` (SETITEMS or APPENDS) from what was written since the
        last mark: the yielded function writes one item (a key and a value, or a value)."""
        count = 0

        def item(*values: Any) -> None:
            nonlocal count
            for value in values:
                self.write(value)
            count += 1
            if count % BATCH == 0:
                self._f.write(add + _MARK)

        self._f.write(empty + _MARK)
        yield item
        self._f.write(add)

    def write(self, value: Any) -> None:
        f = self._f
        if value is None:
            f.write(_NONE)
        elif isinstance(value, (bool, np.bool_)):
            f.write(_TRUE if value else _FALSE)
        elif isinstance(value, (int, np.integer)):
            f.write(_int(int(value)))
        elif isinstance(value, (float, np.floating)):
            f.write(_BINFLOAT + struct.pack(">d", float(value)))
        elif isinstance(value, str):
            data = value.encode("utf-8")
            f.write(_BINUNICODE + struct.pack("<I", len(data)) + data)
        elif isinstance(value, AsList):
            self._number_list(np.asarray(value.values))
        elif isinstance(value, Foreign):
            self._global(value.module, value.name)
            f.write(_EMPTY_TUPLE + _NEWOBJ)
            self.write(value.state)
            f.write(_BUILD)
        elif isinstance(value, np.ndarray):
            if value.ndim != 1:
                raise TypeError(f"only 1-D arrays are written, not shape {value.shape}")
            self._global("numpy", "array")
            f.write(_MARK)
            self._number_list(value)
            self.write(value.dtype.str)
            f.write(_TUPLE + _REDUCE)
        elif isinstance(value, tuple):
            f.write(_MARK)
            for item in value:
                self.write(item)
            f.write(_TUPLE)
        elif isinstance(value, list):
            with self.list() as append:
                for item in value:
                    append(item)
        elif isinstance(value, dict):
            with self.dict() as put:
                for key, item in value.items():
                    put(key, item)
        else:
            raise TypeError(f"cannot write a {type(value).__name__} into a pickle stream")

    def _global(self, module: str, name: str) -> None:
        """The object `module.name` of the reader, looked up once and then taken from the memo."""
        key = (module, name)
        if key in self._memo:
            self._f.write(_BINGET + bytes([self._memo[key]]))
            return
        index = len(self._memo)
        assert index < 256, "more globals than BINPUT can number"
        self._memo[key] = index
        self._f.write(_GLOBAL + f"{module}\n{name}\n".encode("ascii") + _BINPUT + bytes([index]))

    def _number_list(self, values: np.ndarray) -> None:
        """A Python list of the array's numbers (ints stay ints, floats become floats)."""
        f = self._f
        f.write(_EMPTY_LIST)
        if values.size == 0:
            return
        f.write(_MARK)
        if values.dtype.kind in "iub":
            f.write(_int_items(values.astype(np.int64, copy=False)))
        elif values.dtype.kind == "f":
            rec = np.empty(values.size, dtype=[("op", "u1"), ("v", ">f8")])
            rec["op"], rec["v"] = _BINFLOAT[0], values
            f.write(rec.tobytes())
        else:
            raise TypeError(f"only numeric arrays are written, not {values.dtype}")
        f.write(_APPENDS)


def _int(x: int) -> bytes:
    if 0 <= x < 256:
        return _BININT1 + bytes([x])
    if 0 <= x < 65536:
        return _BININT2 + struct.pack("<H", x)
    if -(2**31) <= x < 2**31:
        return _BININT + struct.pack("<i", x)
    data = x.to_bytes((x.bit_length() + 8) // 8, "little", signed=True)
    return _LONG1 + bytes([len(data)]) + data


def _int_items(values: np.ndarray) -> bytes:
    """Every int of `values` as one opcode each, in the narrowest form that holds them all."""
    lo, hi = int(values.min()), int(values.max())
    if lo >= 0 and hi < 256:
        code, dtype = _BININT1, "u1"
    elif lo >= 0 and hi < 65536:
        code, dtype = _BININT2, "<u2"
    elif lo >= -(2**31) and hi < 2**31:
        code, dtype = _BININT, "<i4"
    else:
        return b"".join(_int(x) for x in values.tolist())
    rec = np.empty(values.size, dtype=[("op", "u1"), ("v", dtype)])
    rec["op"], rec["v"] = code[0], values
    return rec.tobytes()
