"""The HIL link's bytes, in memory, without sockets (the transports live with the gateway and
the autopilot): :mod:`.framing` (MAVLink 2 frames: CRC, encoder, readers, the resynchronising
parser; message-agnostic) and :mod:`.messages` (the messages of PX4's simulator interface and
``GLOBAL_POSITION_INT`` to and from SI values) — the Python reference; :mod:`.fast` (the hot
paths: the compiled codec built from pymavlink's generated C headers, or that reference) and
:mod:`.numbering` (MAVLink system ids of teams of any size)."""
