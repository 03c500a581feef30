"""Standard MAVLink ``.tlog`` files: each record an 8-byte big-endian time stamp [µs since
1970] followed by the raw frame, as QGroundControl and MAVProxy write them.

Records are stamped ``epoch_usec + simulation time``, not the wall clock, so a tlog is the
same on every run of a scenario and tools show the scenario's date. pymavlink reads it back
with ``mavutil.mavlink_connection(path)``.
"""

from __future__ import annotations

import struct
from pathlib import Path

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends frames to a tlog file (buffered; call :meth:`close`, or use as a context manager).

    Parameters
    ----------
    path : path-like
        File to create (parent folders are created; an existing file is replaced).
    epoch_usec : int
        Time stamp of simulation time 0 [µs since 1970-01-01 UTC].
    """

    def __init__(self, path: str | Path, epoch_usec: int) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.epoch_usec = int(epoch_usec)
        self._file = open(self.path, "wb", buffering=1 << 16)  # noqa: SIM115 (closed in close())
        self.records = 0

    def write(self, sim_time_usec: int, frame: bytes) -> None:
        """Record one ``frame`` at simulation time [µs] (one frame per record: readers expect it)."""
        self._file.write(_STAMP.pack(self.epoch_usec + sim_time_usec) + frame)
        self.records += 1

    def write_many(self, sim_time_usec: int, frames: list[bytes]) -> None:
        """Record several frames, each as its own record, all stamped at simulation time [µs]."""
        # stamp.join(("", f1, f2)) == stamp + f1 + stamp + f2: every record in one write
        self._file.write(_STAMP.pack(self.epoch_usec + sim_time_usec).join((b"", *frames)))
        self.records += len(frames)

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()

    def __enter__(self) -> "TlogWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
