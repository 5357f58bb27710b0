"""The UDP packet layout between the controller and a real-time target (or ``avis plant-server``), version 1.

Every packet, little-endian throughout::

    offset size  field
    0      4     magic          b"AVIS"
    4      2     version        uint16, 1
    6      2     type           uint16: 1 measurement, 2 command, 3 start, 4 stats
    8      4     sequence       uint32, the sample the packet belongs to
    12     8     timestamp      float64, sender's clock when sent [s]
    20     2     payload length uint16, bytes
    22     2     reserved       uint16, 0
    24     n     payload        float64 values, see below
    24+n   4     checksum       uint32, CRC-32 (zlib) of bytes 0 .. 24+n

Payloads (float64):

- measurement (13 + 1): floor accelerations x y z theta_x theta_y theta_z [m/s^2,
  rad/s^2], base accelerations (same axes), stage encoder [m], sample time [s];
- command (7): base VCM voltages (6) [V], stage current [A];
- start (1): the seed of the target's noise (a simulated target; hardware ignores it);
- stats (any): counters of the sender (a plant server answers a stats request).

The full float64 values travel, so a simulated run over the network reproduces
an in-process one bit for bit.  :func:`decode` raises :class:`PacketError`
with a reason (``magic``, ``version``, ``length``, ``checksum``, ``type``) that
the receivers count.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from avis_mb.model.errors import AvisError

__all__ = ["MAGIC", "VERSION", "MEASUREMENT", "COMMAND", "START", "STATS", "Packet", "PacketError", "encode",
           "decode", "HEADER"]

Array = NDArray[np.float64]

MAGIC = b"AVIS"
VERSION = 1
MEASUREMENT, COMMAND, START, STATS = 1, 2, 3, 4
PAYLOAD_FLOATS = {MEASUREMENT: 14, COMMAND: 7, START: 1}
HEADER = struct.Struct("<4sHHIdHH")
CRC = struct.Struct("<I")


class PacketError(AvisError, ValueError):
    """A received packet that is not a valid packet of this protocol; ``reason`` says why.

    Parameters
    ----------
    reason : str
        Short cause the receivers count by: ``"length"``, ``"magic"``, ``"version"``,
        ``"checksum"`` or ``"type"``; kept as the attribute ``reason``.
    detail : str
        Human-readable detail, part of the message ``"rejected packet (<reason>): <detail>"``.
    """

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"rejected packet ({reason}): {detail}")
        self.reason = reason


@dataclass
class Packet:
    """One decoded packet: the header fields that vary and the payload.

    Attributes
    ----------
    type : int
        Packet type: :data:`MEASUREMENT`, :data:`COMMAND`, :data:`START` or :data:`STATS`.
    sequence : int
        The sample the packet belongs to (uint32).
    timestamp : float
        Sender's clock when sent [s].
    payload : ndarray, shape (n,)
        The float64 values, in the units of the packet type (see the module docstring).
    """

    type: int
    sequence: int
    timestamp: float
    payload: Array


def encode(kind: int, sequence: int, timestamp: float, payload: Array) -> bytes:
    """One packet; ``payload`` is a float64 vector.

    Header (magic, version 1, type, sequence, timestamp, payload length), the payload as
    little-endian float64 and the CRC-32 of both.  Neither the type nor the payload size is
    checked here; :func:`decode` checks them on the other side.

    Parameters
    ----------
    kind : int
        Packet type, e.g. :data:`MEASUREMENT` or :data:`COMMAND`.
    sequence : int
        Sample the packet belongs to; taken modulo 2^32.
    timestamp : float
        Sender's clock [s].
    payload : array_like, shape (n,)
        Values, converted to float64 (measurement 14, command 7, start 1, stats any), in the
        units of the packet type, e.g. [m/s^2, rad/s^2, m, s] or [V, A].

    Returns
    -------
    bytes
        The packet, 24 + 8 n + 4 bytes.

    Raises
    ------
    struct.error
        If ``kind`` or the payload's byte length (8 n) does not fit a uint16.
    """
    body = np.ascontiguousarray(payload, dtype="<f8").tobytes()
    head = HEADER.pack(MAGIC, VERSION, kind, sequence & 0xFFFFFFFF, timestamp, len(body), 0)
    data = head + body
    return data + CRC.pack(zlib.crc32(data))


def decode(data: bytes) -> Packet:
    """Parse and check one packet.

    Checked in this order: at least a header and checksum long, magic, version, total length
    against the header's payload length, CRC-32, payload a whole number of float64, known type,
    and the payload size of a measurement (14), command (7) or start (1) packet.

    Parameters
    ----------
    data : bytes
        One received datagram.

    Returns
    -------
    Packet
        Type, sequence, timestamp [s] and the payload as a float64 array (a copy).

    Raises
    ------
    PacketError
        With ``reason`` "length", "magic", "version", "checksum" or "type".
    """
    n = len(data)
    if n < HEADER.size + CRC.size:
        raise PacketError("length", f"{n} bytes, shorter than a header")
    magic, version, kind, seq, stamp, length, _ = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise PacketError("magic", f"magic {magic!r}, not {MAGIC!r}")
    if version != VERSION:
        raise PacketError("version", f"version {version}, this side speaks {VERSION}")
    if n != HEADER.size + length + CRC.size:
        raise PacketError("length", f"{n} bytes for a payload of {length}")
    (crc,) = CRC.unpack_from(data, n - CRC.size)
    if crc != zlib.crc32(data[:n - CRC.size]):
        raise PacketError("checksum", "CRC-32 does not match")
    if length % 8:
        raise PacketError("length", f"payload of {length} bytes is not float64 values")
    payload = np.frombuffer(data, dtype="<f8", count=length // 8, offset=HEADER.size).astype(float)
    expected = PAYLOAD_FLOATS.get(kind)
    if kind not in (MEASUREMENT, COMMAND, START, STATS):
        raise PacketError("type", f"unknown packet type {kind}")
    if expected is not None and payload.size != expected:
        raise PacketError("length", f"type {kind} carries {expected} values, got {payload.size}")
    return Packet(kind, seq, stamp, payload)
