"""An MCAP file's own checks and the ``omnical`` metadata record, read through the file's
summary (a few reads, not the whole file)."""

from __future__ import annotations

import struct
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mcap.exceptions import McapError

if TYPE_CHECKING:
    pass

from calib.errors import (
    LogFormatError,
)
from calib.io.records import (
    MCAP_MAGIC,
    parse_run_record,
)


def check_mcap_file(p: Path) -> None:
    """Empty, non-MCAP and truncated files get a message of their own."""
    size = p.stat().st_size
    if size == 0:
        raise LogFormatError(f"{p}: empty file; expected an MCAP file")
    with p.open("rb") as fh:
        head = fh.read(8)
        fh.seek(max(0, size - 8))
        tail = fh.read(8)
    if head != MCAP_MAGIC:
        raise LogFormatError(
            f"{p}: not an MCAP file (it starts with {head[:8]!r}, expected the MCAP magic "
            f"{MCAP_MAGIC!r})"
        )
    if size < 2 * len(MCAP_MAGIC) + 37 or tail != MCAP_MAGIC:
        raise LogFormatError(
            f"{p}: truncated MCAP file: no footer at the end (was the recording interrupted?); "
            "expected a complete MCAP file ending in the MCAP magic"
        )


#: MCAP record opcodes (MCAP specification) :func:`summary_metadata` reads.
_OP_FOOTER, _OP_METADATA, _OP_METADATA_INDEX = 0x02, 0x0C, 0x0D
#: Bytes of a footer record: opcode, length, summary start, summary offset start, CRC.
_FOOTER_BYTES = 1 + 8 + 8 + 8 + 4


def _mcap_string(buf: bytes, at: int) -> tuple[str, int]:
    """The MCAP string (uint32 length, UTF-8) at ``at`` in ``buf``, and the offset after it."""
    (n,) = struct.unpack_from("<I", buf, at)
    end = at + 4 + n
    if end > len(buf):
        raise ValueError("string beyond its record")
    return buf[at + 4:end].decode("utf-8"), end


def summary_metadata(fh: Any, size: int, name: str) -> dict[str, str] | None:
    """The metadata record ``name`` found through the summary section's metadata index.

    A few reads at the end of the file instead of the ``mcap`` library's reader (a good part of
    ``omnical info``'s start-up). Returns None when the file has no such record.

    Raises
    ------
    LookupError
        If the file has no summary section (then only a scan of the file can tell).
    struct.error, ValueError, UnicodeDecodeError
        On a damaged footer, summary or record.
    """
    fh.seek(size - len(MCAP_MAGIC) - _FOOTER_BYTES)
    footer = fh.read(_FOOTER_BYTES)
    opcode, length, start, offset_start, _crc = struct.unpack("<BQQQI", footer)
    if opcode != _OP_FOOTER or length != _FOOTER_BYTES - 9:
        raise ValueError("no MCAP footer record")
    if start == 0:
        raise LookupError("no summary section")
    end = offset_start or size - len(MCAP_MAGIC) - _FOOTER_BYTES
    if not 0 < start <= end <= size:
        raise ValueError("summary section outside the file")
    fh.seek(start)
    summary = fh.read(end - start)
    at = 0
    while at + 9 <= len(summary):
        opcode, length = struct.unpack_from("<BQ", summary, at)
        body = at + 9
        at = body + length
        if opcode != _OP_METADATA_INDEX:
            continue
        offset, rec_length = struct.unpack_from("<QQ", summary, body)
        if _mcap_string(summary, body + 16)[0] != name:
            continue
        fh.seek(offset)
        rec = fh.read(rec_length)
        opcode, length = struct.unpack_from("<BQ", rec, 0)
        if opcode != _OP_METADATA or 9 + length > len(rec):
            raise ValueError("the metadata index points at no metadata record")
        rec_name, pos = _mcap_string(rec, 9)
        if rec_name != name:
            raise ValueError("the metadata index points at another record")
        (map_bytes,) = struct.unpack_from("<I", rec, pos)
        pos += 4
        stop = pos + map_bytes
        entries: dict[str, str] = {}
        while pos < stop:
            key, pos = _mcap_string(rec, pos)
            entries[key], pos = _mcap_string(rec, pos)
        return entries
    return None


def read_record(p: Path) -> dict[str, Any] | None:
    """The ``omnical`` metadata record of a bare MCAP file, if any.

    Read through the file's summary (:func:`summary_metadata`); a file without one is scanned
    with the ``mcap`` library's reader (imported only then).
    """
    errors = (McapError, struct.error, ValueError, EOFError, OverflowError, MemoryError,
              KeyError, IndexError)
    try:
        with p.open("rb") as fh:
            try:
                entries = summary_metadata(fh, p.stat().st_size, "omnical")
            except LookupError:
                from mcap.reader import make_reader

                fh.seek(0)
                entries = next((rec.metadata for rec in make_reader(fh).iter_metadata()
                                if rec.name == "omnical"), None)
    except errors:
        return None  # the main read reports what is wrong with the file
    return None if entries is None else parse_run_record(entries, str(p))
