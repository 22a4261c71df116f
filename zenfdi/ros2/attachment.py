"""The attachment rmw_zenoh puts on every sample a publisher sends: its sequence number (from 1), the
source timestamp (ns since the epoch, the publisher's clock at publication) and its GID.

Since rmw_zenoh 0.2.4 for Jazzy (ros2/rmw_zenoh#601, backported) the three are written positionally
with Zenoh's serializer (zenoh-ext): the int64 sequence number and the int64 timestamp, little-endian,
then the GID as a sequence of 16 bytes (its length, 16, as one LEB128 byte, then the bytes): 33 bytes.
Releases up to 0.2.3 wrote each value after its name (``sequence_number``, ``source_timestamp``,
``source_gid``, each a length-prefixed string); :func:`decode` reads both, :func:`encode` writes the
current one.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from zenfdi.errors import WireError
from zenfdi.ros2.graph import GID_SIZE

SIZE = 8 + 8 + 1 + GID_SIZE
_NUMBERS = struct.Struct("<qq")
_LABELS = (b"sequence_number", b"source_timestamp", b"source_gid")


@dataclass(frozen=True)
class Attachment:
    sequence: int
    timestamp_ns: int  # source timestamp, ns since the epoch
    gid: bytes  # 16 bytes


def encode(sequence: int, timestamp_ns: int, gid: bytes) -> bytes:
    if len(gid) != GID_SIZE:
        raise WireError(f"attachment: expected a GID of {GID_SIZE} bytes but found {len(gid)}")
    return _NUMBERS.pack(sequence, timestamp_ns) + bytes((GID_SIZE,)) + gid


def decode(data: bytes) -> Attachment:
    if data[:1] == bytes((len(_LABELS[0]),)) and data[1 : 1 + len(_LABELS[0])] == _LABELS[0]:
        return _decode_labelled(data)
    if len(data) != SIZE or data[16] != GID_SIZE:
        raise WireError(f"attachment: expected {SIZE} bytes (two int64 and a 16-byte GID) but found {len(data)}")
    sequence, timestamp = _NUMBERS.unpack_from(data)
    return Attachment(sequence, timestamp, bytes(data[17:]))


def _decode_labelled(data: bytes) -> Attachment:
    """The format of rmw_zenoh up to 0.2.3: (label, value) pairs, labels and the GID length-prefixed."""
    values: list[bytes] = []
    at = 0
    for label, size in zip(_LABELS, (8, 8, 1 + GID_SIZE), strict=True):
        if data[at : at + 1 + len(label)] != bytes((len(label),)) + label:
            raise WireError(f"attachment: expected the label {label.decode()} at byte {at}")
        at += 1 + len(label)
        values.append(data[at : at + size])
        at += size
    if at != len(data) or values[2][:1] != bytes((GID_SIZE,)):
        raise WireError(f"attachment: expected {at} bytes in the labelled format but found {len(data)}")
    sequence, timestamp = _NUMBERS.unpack(values[0] + values[1])
    return Attachment(sequence, timestamp, bytes(values[2][1:]))
