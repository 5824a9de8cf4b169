"""MCAP message records from JSON templates, assembled by a compiled kernel.

A recording writes three JSON messages every control period, each of a fixed shape with 5 to
70 numbers in it. Formatting each number in Python (or even splitting numbers formatted in
bulk into one text object each) costs about as much as simulating the period. Here a chunk's
floats are formatted by one call of ``orjson`` (C: the shortest text that reads back to the
very same double), and the kernel copies the pieces of each message's template and its
numbers' texts into the chunk's records, header and all, writing the integers itself: no
Python object per number or per message.

A template is the JSON of a document (``json.dumps``, compact) in which some strings are
slots: ``num_slot(j)`` is float column ``j`` of the period (null if NaN, ``"inf"`` or
``"-inf"``), ``int_slot(j)`` integer column ``j``, ``milli_slot(j)`` integer column ``j`` of
thousandths written as the decimal it stands for (``1234`` as ``1.234``: a number rounded to
three decimals, which reads back as ``round(x, 3)``), ``text_slot(j)`` the text (already
JSON) of code column ``j`` in the chunk's text table.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
import orjson

from uuv_dash.jit import kernel

Array = np.ndarray
PIECE, FLOAT, INT, MILLI, TEXT = 0, 1, 2, 3, 4
_KIND = {"F": FLOAT, "I": INT, "M": MILLI, "T": TEXT}
_SLOT = re.compile(r'"\\u0000([FIMT])(\d+)\\u0000"')  # a slot as json.dumps writes it
HEADER = 31
"""Bytes of a Message record before its data: opcode, length, channel, sequence, two times."""
_WIDTH = {FLOAT: 25, INT: 20, MILLI: 21}
"""Most bytes a slot's text takes: a float's ("-2.2250738585072014e-308", '"-inf"'), an
integer's below 10^18 in size (the kernel's range), a thousandths' one."""


def num_slot(col: int) -> str:
    """Slot of float column ``col``."""
    return f"\x00F{col}\x00"


def int_slot(col: int) -> str:
    """Slot of integer column ``col``."""
    return f"\x00I{col}\x00"


def milli_slot(col: int) -> str:
    """Slot of integer column ``col`` of thousandths."""
    return f"\x00M{col}\x00"


def text_slot(col: int) -> str:
    """Slot of text code column ``col``."""
    return f"\x00T{col}\x00"


class Templates:
    """Message templates, as the kernel reads them: ``docs`` are (channel id, document with
    slots); template ``k`` is ``docs[k]``."""

    def __init__(self, docs: Sequence[tuple[int, Any]]) -> None:
        pieces: list[bytes] = []
        kinds: list[int] = []
        args: list[int] = []
        starts = [0]
        self.bound = np.zeros(len(docs), dtype=np.int64)
        """Most bytes a record of each template can take, but for its text slots."""
        self.texts = np.zeros(len(docs), dtype=np.int64)
        """Text slots of each template."""
        for k, (_, doc) in enumerate(docs):
            text = json.dumps(doc, separators=(",", ":"))
            last, size = 0, HEADER
            for m in [*_SLOT.finditer(text), None]:
                piece = text[last:m.start() if m else len(text)].encode()
                if piece:
                    kinds.append(PIECE)
                    args.append(len(pieces))
                    pieces.append(piece)
                    size += len(piece)
                if m is None:
                    break
                kind = _KIND[m[1]]
                kinds.append(kind)
                args.append(int(m[2]))
                if kind == TEXT:
                    self.texts[k] += 1
                else:
                    size += _WIDTH[kind]
                last = m.end()
            starts.append(len(kinds))
            self.bound[k] = size
        self.channel = np.array([ch for ch, _ in docs], dtype=np.int64)
        self.kind = np.array(kinds, dtype=np.int64)
        self.arg = np.array(args, dtype=np.int64)
        self.start = np.array(starts, dtype=np.int64)
        self.pieces, self.piece_at = _table(pieces)


def _table(items: Sequence[bytes]) -> tuple[Array, Array]:
    """``items`` as one uint8 buffer and their offsets (len + 1,)."""
    at = np.zeros(len(items) + 1, dtype=np.int64)
    at[1:] = np.cumsum([len(b) for b in items])
    buf = np.frombuffer(b"".join(items) + b"\0", dtype=np.uint8).copy()
    return buf, at


def json_rows(a: Array) -> list[list[bytes]]:
    """The JSON texts of the numbers of ``a`` (n, k), row by row, as the kernel writes them
    (for the few messages written one at a time)."""
    if a.size == 0:
        return [[] for _ in range(len(a))]
    body = orjson.dumps(np.ascontiguousarray(a), option=orjson.OPT_SERIALIZE_NUMPY)
    rows = [row.split(b",") for row in body[2:-2].split(b"],[")]
    if a.dtype.kind == "f":
        for i, j in zip(*np.nonzero(np.isinf(a)), strict=True):  # orjson writes null
            rows[i][j] = b'"inf"' if a[i, j] > 0 else b'"-inf"'
    return rows


def _formatted(a: Array) -> tuple[Array, Array, Array]:
    """The floats ``a`` (n, k), k >= 1, formatted by orjson: the text as uint8 and each
    number's start and end in it (n, k)."""
    text = orjson.dumps(a, option=orjson.OPT_SERIALIZE_NUMPY)
    buf = np.frombuffer(text, dtype=np.uint8).copy()
    start = np.empty(a.shape, dtype=np.int64)
    end = np.empty(a.shape, dtype=np.int64)
    _bounds(buf, start, end)
    return buf, start, end


@kernel
def _bounds(buf: Array, start: Array, end: Array) -> None:
    """The start and end of each number in ``buf``, orjson's text of an (n, k) array."""
    pos = 2  # past "[["
    for i in range(start.shape[0]):
        for j in range(start.shape[1]):
            start[i, j] = pos
            while buf[pos] != 44 and buf[pos] != 93:  # "," or "]"
                pos += 1
            end[i, j] = pos
            pos += 1
        pos += 2  # past ",[" after the row's "]"


@kernel
def _put_int(out: Array, at: int, value: int, size: int) -> None:
    """``value`` as ``size`` little-endian bytes at ``out[at]``."""
    for b in range(size):
        out[at + b] = (value >> (8 * b)) & 255


@kernel
def _put_decimal(out: Array, pos: int, value: int, milli: bool) -> int:
    """``value`` (|value| < 10^18) in decimal at ``out[pos]`` (or, if ``milli``, value / 1000
    with one to three decimals: 1.0, 1.05, -0.001); returns the position after it."""
    if value < 0:
        out[pos] = 45  # "-"
        pos += 1
        value = -value
    whole = value // 1000 if milli else value
    digits, power = 1, 10
    while power <= whole:
        digits += 1
        power *= 10
    for d in range(digits - 1, -1, -1):
        out[pos + d] = 48 + whole % 10
        whole //= 10
    pos += digits
    if milli:
        frac = value % 1000
        out[pos] = 46  # "."
        out[pos + 1] = 48 + frac // 100
        pos += 2
        if frac % 100:
            out[pos] = 48 + frac // 10 % 10
            pos += 1
            if frac % 10:
                out[pos] = 48 + frac % 10
                pos += 1
    return pos


@kernel
def _assemble(emit: Array, times: Array, seq0: int, channel: Array, kind: Array, arg: Array,
              start: Array, pieces: Array, piece_at: Array, fvals: Array, fbuf: Array,
              fstart: Array, fend: Array, ints: Array, tbuf: Array, tat: Array, codes: Array,
              out: Array, rec_at: Array, rec_channel: Array, rec_time: Array
              ) -> tuple[int, int]:
    """Message records of template ``emit[i, m]`` (-1: none) for each period ``i`` at log time
    ``times[i]``, into ``out``; the records' offsets, channels and times into ``rec_*``.
    Returns the bytes and the records written."""
    pos = 0
    count = 0
    for i in range(emit.shape[0]):
        for m in range(emit.shape[1]):
            k = emit[i, m]
            if k < 0:
                continue
            first = pos
            out[pos] = 5  # Message
            _put_int(out, pos + 9, channel[k], 2)
            _put_int(out, pos + 11, seq0 + count, 4)
            _put_int(out, pos + 15, times[i], 8)
            _put_int(out, pos + 23, times[i], 8)
            pos += 31
            for o in range(start[k], start[k + 1]):
                a, what = arg[o], kind[o]
                if what == 2 or what == 3:
                    pos = _put_decimal(out, pos, ints[i, a], what == 3)
                    continue
                if what == 0:
                    src, lo, hi = pieces, piece_at[a], piece_at[a + 1]
                elif what == 1:
                    v = fvals[i, a]
                    if np.isinf(v):  # orjson writes null: our text for infinity instead
                        out[pos] = 34
                        if v < 0:
                            out[pos + 1] = 45
                            pos += 1
                        out[pos + 1], out[pos + 2], out[pos + 3] = 105, 110, 102  # inf
                        out[pos + 4] = 34
                        pos += 5
                        continue
                    src, lo, hi = fbuf, fstart[i, a], fend[i, a]
                else:
                    c = codes[i, a]
                    src, lo, hi = tbuf, tat[c], tat[c + 1]
                for b in range(lo, hi):
                    out[pos] = src[b]
                    pos += 1
            _put_int(out, first + 1, pos - first - 9, 8)
            rec_at[count] = first
            rec_channel[count] = channel[k]
            rec_time[count] = times[i]
            count += 1
    return pos, count


def assemble(templates: Templates, emit: Array, times: Array, seq0: int, floats: Array,
             ints: Array, texts: Sequence[bytes], codes: Array
             ) -> tuple[memoryview, Array, Array, Array]:
    """The Message records, in order, of template ``emit[i, m]`` (n, M) int (-1: none) of
    each period ``i`` at log time ``times`` (n,) int64 ns, numbered from ``seq0``, with the
    values ``floats`` (n, kf), ``ints`` (n, ki) int64 (integer and thousandths slots) and
    text codes ``codes`` (n, kt) into ``texts`` (each JSON). Returns the records' bytes and
    their offsets in them, channels and log times (the bytes as a view of the kernel's
    buffer: no copy)."""
    n = len(emit)
    fvals = np.empty((n, floats.shape[1] + 1))  # a column more: never an empty row
    fvals[:, :-1], fvals[:, -1] = floats, 0.0
    fbuf, fstart, fend = _formatted(fvals)
    tbuf, tat = _table(texts)
    widest = int(np.diff(tat).max(initial=0))
    emit = np.ascontiguousarray(emit, dtype=np.int64)
    used = emit[emit >= 0]
    size = int((templates.bound[used] + widest * templates.texts[used]).sum())
    out = np.empty(size, dtype=np.uint8)
    records = len(used)
    rec_at = np.empty(records, dtype=np.int64)
    rec_channel = np.empty(records, dtype=np.int64)
    rec_time = np.empty(records, dtype=np.int64)
    end, count = _assemble(
        emit, np.ascontiguousarray(times, dtype=np.int64), seq0, templates.channel,
        templates.kind, templates.arg, templates.start, templates.pieces, templates.piece_at,
        fvals, fbuf, fstart, fend, np.ascontiguousarray(ints, dtype=np.int64).reshape(n, -1),
        tbuf, tat, np.ascontiguousarray(codes, dtype=np.int64).reshape(n, -1), out, rec_at,
        rec_channel, rec_time)
    assert count == records
    return memoryview(out[:end]), rec_at, rec_channel, rec_time


def warm() -> None:
    """Compile (or load from numba's cache) the kernels, on a one-message chunk: a caller that
    must not stall later (the dashboard, before its first recording's first chunk) calls it up
    front."""
    docs = [(1, {"f": num_slot(0), "i": int_slot(0), "m": milli_slot(1), "t": text_slot(0)})]
    assemble(Templates(docs), np.zeros((1, 1), dtype=np.int64), np.zeros(1, dtype=np.int64), 0,
             np.zeros((1, 1)), np.zeros((1, 2), dtype=np.int64), [b"0"],
             np.zeros((1, 1), dtype=np.int64))
