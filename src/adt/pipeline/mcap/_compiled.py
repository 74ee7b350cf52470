"""Compiled helpers of the MCAP reader: walk a decompressed chunk's records, join the
payloads of one channel into one JSON array (so a chunk costs one ``json.loads`` per
channel and no Python work per message), and check JSON text against the decoder's bounds
(nesting depth, number size) before Python parses it."""

from __future__ import annotations

import numba
import numpy as np
from numpy.typing import NDArray

_OP_MESSAGE = 5
_MSG_HEAD = 22  # channel id u16, sequence u32, log time u64, publish time u64


@numba.njit(cache=True)
def _u64(data: NDArray[np.uint8], at: int) -> int:  # pragma: no cover - compiled
    v = 0
    for i in range(7, -1, -1):
        v = (v << 8) | int(data[at + i])
    return v


@numba.njit(cache=True)
def walk_records(
    data: NDArray[np.uint8],
) -> tuple[int, bool, NDArray[np.uint8], NDArray[np.int64], NDArray[np.int64],
           NDArray[np.int64], NDArray[np.int64]]:  # pragma: no cover - compiled
    """Records of a chunk: (count, overrun, opcode, body start, body length, channel id,
    log time [ns]); channel id and log time are -1 for records that are not messages.
    ``overrun`` is True when a record's length runs past the data (the walk stops there)."""
    end = data.shape[0]
    n_max = end // 9 + 1
    ops = np.empty(n_max, dtype=np.uint8)
    body = np.empty(n_max, dtype=np.int64)
    length = np.empty(n_max, dtype=np.int64)
    cid = np.empty(n_max, dtype=np.int64)
    t = np.empty(n_max, dtype=np.int64)
    pos = 0
    k = 0
    while pos + 9 <= end:
        op = data[pos]
        n = _u64(data, pos + 1)
        b = pos + 9
        if n < 0 or n > end - b:  # a length of 2**63 or more reads as negative here
            return k, True, ops, body, length, cid, t
        ops[k] = op
        body[k] = b
        length[k] = n
        if op == _OP_MESSAGE and n >= _MSG_HEAD:
            cid[k] = int(data[b]) | (int(data[b + 1]) << 8)
            t[k] = _u64(data, b + 6)
        else:
            cid[k] = -1
            t[k] = -1
        k += 1
        pos = b + n
    return k, False, ops, body, length, cid, t


@numba.njit(cache=True)
def join_json(
    data: NDArray[np.uint8], body: NDArray[np.int64], length: NDArray[np.int64]
) -> NDArray[np.uint8]:  # pragma: no cover - compiled
    """``[payload,payload,...]`` of the message records at ``body`` / ``length``."""
    total = 2
    for i in range(body.shape[0]):
        total += length[i] - _MSG_HEAD + 1
    out = np.empty(total, dtype=np.uint8)
    out[0] = 91  # '['
    w = 1
    for i in range(body.shape[0]):
        if i:
            out[w] = 44  # ','
            w += 1
        a = body[i] + _MSG_HEAD
        n = length[i] - _MSG_HEAD
        out[w:w + n] = data[a:a + n]
        w += n
    out[w] = 93  # ']'
    return out[:w + 1]


#: Why :func:`json_bounds` refused a text (its second value).
JSON_OK, JSON_TOO_DEEP, JSON_TOO_MANY_DIGITS, JSON_OUT_OF_RANGE = 0, 1, 2, 3


@numba.njit(cache=True)
def json_bounds(
    data: NDArray[np.uint8], max_depth: int, max_digits: int, max_exponent: int
) -> tuple[int, int]:  # pragma: no cover - compiled
    """(-1, JSON_OK) when the JSON text ``data`` stays within the bounds, else (byte offset,
    reason): nesting deeper than ``max_depth``, a number with more than ``max_digits``
    digits, or one of magnitude 10**``max_exponent`` or more (a float would overflow).
    Strings are skipped (escapes honoured); the syntax itself is left to the parser."""
    n = data.shape[0]
    depth = 0
    i = 0
    while i < n:
        c = data[i]
        if c == 34:  # '"': skip the string
            i += 1
            while i < n:
                c = data[i]
                if c == 92:  # backslash
                    i += 2
                    continue
                i += 1
                if c == 34:
                    break
            continue
        if c == 91 or c == 123:  # '[' '{'
            depth += 1
            if depth > max_depth:
                return i, JSON_TOO_DEEP
        elif c == 93 or c == 125:  # ']' '}'
            depth -= 1
        elif c == 45 or (c >= 48 and c <= 57):  # '-' or a digit: a number
            start = i
            if c == 45:
                i += 1
            first = i
            while i < n and data[i] >= 48 and data[i] <= 57:
                i += 1
            # decimal exponent of the value's leading digit, at most (0.xxx counts as 10**-1)
            mag = i - first - 1 if i > first and data[first] != 48 else -1
            if i < n and data[i] == 46:  # '.'
                i += 1
                while i < n and data[i] >= 48 and data[i] <= 57:
                    i += 1
            digits = i - first
            if i < n and (data[i] == 101 or data[i] == 69):  # 'e' 'E'
                i += 1
                neg = False
                if i < n and (data[i] == 43 or data[i] == 45):
                    neg = data[i] == 45
                    i += 1
                exp = 0
                e0 = i
                while i < n and data[i] >= 48 and data[i] <= 57:
                    if exp < 1_000_000:
                        exp = exp * 10 + int(data[i] - 48)
                    i += 1
                digits += i - e0
                mag += -exp if neg else exp
            if digits > max_digits:
                return start, JSON_TOO_MANY_DIGITS
            if mag >= max_exponent:
                return start, JSON_OUT_OF_RANGE
            continue
        i += 1
    return -1, JSON_OK
