"""A frsba recording as one table per topic, read with the standard ``mcap`` packages.

The recorder writes MCAP segments into the run directory (``recording.mcap``, then
``recording.1.mcap``, … when it restarts or a segment is full), each topic a channel with a
``ros2msg`` schema and CDR messages (``shared/record/src/schema.rs``). :func:`read` decodes
them with ``mcap`` and ``mcap-ros2-support`` into a pandas DataFrame per topic, its columns
named as ``frsba export`` names its CSV columns (``header.seq``, ``duty.0``,
``edge_time_s.1.7``) plus ``log_time_ns``, when the recorder received the sample
(CLOCK_MONOTONIC). A restarted recorder records again the samples its predecessor may not
have written (the publishers' history); as the Rust reader does, a publication already read
from an earlier segment is dropped (same source, stamp, ``pub_seq``, episode and sample).

A segment cut short (a killed recorder) is read up to its last complete record, with a
warning saying where it ends.
"""

from __future__ import annotations

import math
import os
import re
import struct
import warnings
from pathlib import Path

import numpy as np

from . import wire

#: The schema package of the frsba types (``frsba_msgs/msg/<Type>``).
PACKAGE = "frsba_msgs"

#: How an MCAP file begins and ends.
_MAGIC = b"\x89MCAP0\r\n"

_SEGMENT = re.compile(r"^recording(?:\.(\d+))?\.mcap$")


class RecordingError(Exception):
    """A path that holds no recording, or a file that is not one."""


def segments(path: str | os.PathLike) -> list[Path]:
    """The MCAP files of a recording: ``path`` itself, or a run directory's segments in order."""
    p = Path(path)
    if p.is_file():
        return [p]
    if not p.is_dir():
        raise RecordingError(f"{p}: no such file or directory")
    found = []
    for child in p.iterdir():
        m = _SEGMENT.match(child.name)
        if m and child.is_file():
            found.append((int(m.group(1) or 0), child))
    if not found:
        raise RecordingError(f"{p}: no recording.mcap in this directory")
    return [c for _, c in sorted(found)]


def _mirror_of(schema_name: str):
    """The ctypes mirror of a frsba schema (``frsba_msgs/msg/CoilSample``), else None."""
    pkg, _, name = schema_name.partition("/msg/")
    if pkg != PACKAGE:
        return None
    return getattr(wire, name, None)


def _dims(mirror, field: str) -> tuple[int, ...] | None:
    """The array dimensions of ``field`` in a mirror, outermost first (None: not an array)."""
    if mirror is None:
        return None
    for name, ctype in mirror._fields_:
        if name != field:
            continue
        dims = []
        while hasattr(ctype, "_length_"):
            dims.append(ctype._length_)
            ctype = ctype._type_
        return tuple(dims) or None
    return None


def _flatten(msg, prefix: str, mirror, out: dict) -> None:
    for name in msg.__slots__:
        value = getattr(msg, name)
        key = prefix + name
        if hasattr(value, "__slots__"):
            nested = None
            if mirror is not None:
                nested = dict(mirror._fields_).get(name)
            _flatten(value, key + ".", nested if hasattr(nested, "_fields_") else None, out)
        elif isinstance(value, (list, tuple, bytes, bytearray, np.ndarray)):
            # CDR writes a fixed 2-D array flat: give it the wire type's shape back.
            dims = _dims(mirror, name)
            if dims is None or math.prod(dims) != len(value):
                dims = (len(value),)
            for flat, idx in enumerate(np.ndindex(*dims)):
                out[key + "." + ".".join(str(i) for i in idx)] = value[flat]
        else:
            out[key] = value


def _publication(row: dict) -> tuple | None:
    try:
        return (
            row["header.source_id"],
            row["header.stamp_ns"],
            row["header.pub_seq"],
            row["header.episode"],
            row["header.seq"],
        )
    except KeyError:
        return None


def read_rows(path: str | os.PathLike, topics=None) -> dict[str, list[dict]]:
    """Every message of the recording as a flat dict, per topic, in recording order."""
    from mcap.exceptions import McapError
    from mcap.reader import NonSeekingReader
    from mcap_ros2.decoder import DecoderFactory

    wanted = None if topics is None else set(topics)
    rows: dict[str, list[dict]] = {}
    for index, file in enumerate(segments(path)):
        seen = {
            t: {_publication(r) for r in rs[-2 * wire.HISTORY :]} for t, rs in rows.items()
        }
        count = 0
        with open(file, "rb") as f:
            # The streaming reader: it needs no summary, so a segment cut short is read up to
            # its last complete record.
            reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()])
            try:
                for schema, channel, message, decoded in reader.iter_decoded_messages(
                    topics=None if wanted is None else sorted(wanted), log_time_order=False
                ):
                    count += 1
                    row: dict = {}
                    _flatten(decoded, "", _mirror_of(schema.name) if schema else None, row)
                    row["log_time_ns"] = message.log_time
                    if index > 0 and _publication(row) in seen.get(channel.topic, ()):
                        continue
                    rows.setdefault(channel.topic, []).append(row)
            except (McapError, EOFError, ValueError, OSError, struct.error) as e:
                warnings.warn(
                    f"{file}: the recording ends after {count} messages "
                    f"(cut short?): {e}",
                    stacklevel=2,
                )
                continue
            # A cut at a record boundary reads without an error: a whole file ends with the
            # MCAP magic.
            f.seek(0, os.SEEK_END)
            if f.tell() < len(_MAGIC) or (f.seek(-len(_MAGIC), os.SEEK_END), f.read())[1] != _MAGIC:
                warnings.warn(
                    f"{file}: the recording ends after {count} messages "
                    "(cut short?): no MCAP footer",
                    stacklevel=2,
                )
    return rows


def read(path: str | os.PathLike, topics=None) -> dict:
    """A pandas DataFrame per topic of the recording at ``path`` (an MCAP file or a run
    directory); ``topics`` limits it to those. A topic with no message has no table."""
    import pandas as pd

    return {t: pd.DataFrame.from_records(rs) for t, rs in read_rows(path, topics).items()}


def read_topic(path: str | os.PathLike, topic: str):
    """The DataFrame of one topic (empty when it has no message)."""
    import pandas as pd

    return read(path, [topic]).get(topic, pd.DataFrame())


def metadata(path: str | os.PathLike) -> dict[str, dict[str, str]]:
    """The metadata records of the recording's segments (``frsba.run``, ``frsba.recorder``),
    by name; a later segment's record of the same name replaces an earlier one's."""
    from mcap.reader import make_reader

    out: dict[str, dict[str, str]] = {}
    for file in segments(path):
        with open(file, "rb") as f:
            try:
                for m in make_reader(f).iter_metadata():
                    out[m.name] = dict(m.metadata)
            except Exception as e:  # noqa: BLE001 - a segment cut short has no summary
                warnings.warn(f"{file}: no metadata index: {e}", stacklevel=2)
    return out
