"""Compiled helpers of the MCAP reader: walk a decompressed chunk's records, and join the
payloads of one channel into one JSON array (so a chunk costs one ``json.loads`` per
channel and no Python work per message)."""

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
        if n > end - b:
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
