"""A polite "no" to MAVLink FTP: every request is answered with a NAK (unknown command).

The vehicle has no file system to offer and does not advertise FTP in
``AUTOPILOT_VERSION``; some ground stations still try it first (MAVProxy fetches parameters
over FTP before ``PARAM_REQUEST_LIST``) and wait for a timeout when nobody answers. A NAK
lets them fall back at once.
"""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

HEADER = struct.Struct("<HBBBBBBI")  # seq, session, opcode, size, req_opcode, burst_complete, padding, offset
OP_NAK = 129
ERR_UNKNOWN_COMMAND = 7
PAYLOAD_LEN = 251


def nak_reply(msg: Any) -> mavlink.MAVLink_file_transfer_protocol_message:
    """The NAK answering a ``FILE_TRANSFER_PROTOCOL`` request (sequence + 1, same session)."""
    payload = bytes(msg.payload)
    seq, session, opcode = HEADER.unpack_from(payload.ljust(HEADER.size, b"\0"))[:3]
    reply = HEADER.pack((seq + 1) & 0xFFFF, session, OP_NAK, 1, opcode, 0, 0, 0) + bytes([ERR_UNKNOWN_COMMAND])
    return mavlink.MAVLink_file_transfer_protocol_message(
        0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply.ljust(PAYLOAD_LEN, b"\0")))
