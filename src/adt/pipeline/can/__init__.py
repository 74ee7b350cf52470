"""The CAN side of the pipeline: J1939 logs read, vectorised decoding, quality counts.

- :func:`read_can_file` / :func:`read_can_files` read logs into :class:`CanFrames`
  (vectorised BLF reader, python-can for the text formats).
- :func:`decode_frames` / :func:`decode_can_log` decode signals by PGN with numpy;
  :func:`iter_can_file` + :class:`SignalDecoder` do it block by block (bounded memory).
"""

from adt.pipeline.can.api import decode_can_log, decode_can_log_report
from adt.pipeline.can.blf_fast import DEFAULT_CHUNK_BYTES, iter_blf_fast, read_blf_fast
from adt.pipeline.can.dbc import default_dbc_path, load_dbc
from adt.pipeline.can.decode import (
    CanDecodeResult,
    SignalDecoder,
    SignalSeries,
    decode_all_signals,
    decode_frames,
    decode_frames_report,
)
from adt.pipeline.can.frames import CanFrames, concat_frames, frames_from_messages
from adt.pipeline.can.matcher import MessageMatcher
from adt.pipeline.can.pgn import pgn_of, pgns_of
from adt.pipeline.can.quality import CanFileCounts, CanQuality
from adt.pipeline.can.readers import CanFileResult, iter_can_file, read_can_file, read_can_files

__all__ = [
    "DEFAULT_CHUNK_BYTES",
    "CanDecodeResult",
    "CanFileCounts",
    "CanFileResult",
    "CanFrames",
    "CanQuality",
    "MessageMatcher",
    "SignalDecoder",
    "SignalSeries",
    "concat_frames",
    "decode_all_signals",
    "decode_can_log",
    "decode_can_log_report",
    "decode_frames",
    "decode_frames_report",
    "default_dbc_path",
    "frames_from_messages",
    "iter_blf_fast",
    "iter_can_file",
    "load_dbc",
    "pgn_of",
    "pgns_of",
    "read_blf_fast",
    "read_can_file",
    "read_can_files",
]
