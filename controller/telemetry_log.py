"""The controller's side of a vehicle's telemetry: one CSV row per control step it answered.

Columns (as :mod:`quadcosim.results` merges them with the gateway's plant CSV)::

    t                                  simulation time of the answered sensor frame [s]
    x_ref y_ref z_ref                  position reference the outer loop tracked, NED [m]
    phi_ref theta_ref psi_ref          attitude reference the inner loop tracked, ZYX [rad]
    U1 U2 U3 U4                        requested virtual controls [N, N, N, N·m]
    omega_cmd_1 … omega_cmd_4          rotor speed commands after the mixer [rad/s]
    mode                               what the vehicle was doing (text, e.g. "formation")

``t`` is written as ``time_usec / 1e6`` of the sensor frame, which is the time key the merge
joins on. Numbers are written with ``repr`` (shortest round-trip text), so two identical runs
give identical files.
"""

from __future__ import annotations

from pathlib import Path
from typing import TextIO

COLUMNS: tuple[str, ...] = (
    "t", "x_ref", "y_ref", "z_ref", "phi_ref", "theta_ref", "psi_ref",
    "U1", "U2", "U3", "U4", "omega_cmd_1", "omega_cmd_2", "omega_cmd_3", "omega_cmd_4", "mode",
)  # fmt: skip


_ROW = ",".join(["%r"] * (len(COLUMNS) - 1)) + ",%s\n"


def _floats(values) -> list[float]:
    """Python floats of a sequence or array (numpy scalars print and format slower)."""
    out = values.tolist() if hasattr(values, "tolist") else [float(v) for v in values]
    return [float(v) for v in out]


class ControlLog:
    """Writes one vehicle's control CSV.

    Parameters
    ----------
    path : path-like
        The file (its folder is created).
    every : int
        Write every ``every``-th step only (the scenario's ``results.decimation``; the plant CSV
        uses the same, so rows match). Steps are counted from ``time_usec / dt_usec``.
    dt : float
        Control step [s], to count steps from time stamps.
    """

    def __init__(self, path: str | Path, every: int = 1, dt: float = 0.004) -> None:
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be an integer >= 1 (write every n-th step), got {every!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.every = every
        self.dt_usec = int(round(dt * 1e6))
        self._f: TextIO | None = open(self.path, "w", encoding="ascii", buffering=1 << 16)  # noqa: SIM115
        self._f.write(",".join(COLUMNS) + "\n")
        #: formatted rows not yet handed to the file (written in chunks of CHUNK_ROWS)
        self._rows: list[str] = []
        self.rows = 0

    #: rows buffered before one write to the file
    CHUNK_ROWS = 256

    def write(self, time_usec: int, pos_ref, att_ref, commands, omega, mode: str) -> None:
        """Add the row of the step answering the sensor frame stamped ``time_usec`` [µs].

        ``pos_ref`` (3,) [m], ``att_ref`` (3,) [rad], ``commands`` (U1..U4), ``omega`` (4,) [rad/s].
        """
        if self._f is None:
            return
        if self.every > 1 and (time_usec // self.dt_usec) % self.every:
            return
        self._add(_ROW % (time_usec / 1e6, *_floats(pos_ref), *_floats(att_ref), *_floats(commands), *_floats(omega), mode))

    def write_values(self, time_usec: int, x_ref: float, y_ref: float, z_ref: float, values: tuple, mode: str) -> None:
        """:meth:`write` on plain floats (the same bytes): ``values`` are the 11 floats
        (φ_d, θ_d, ψ_d [rad], U1, U2, U3 [N], U4 [N·m], Ω1…Ω4 [rad/s]) of ``Cascade.step_values``."""
        if self._f is None:
            return
        if self.every > 1 and (time_usec // self.dt_usec) % self.every:
            return
        self._add(_ROW % (time_usec / 1e6, x_ref, y_ref, z_ref, *values, mode))

    def _add(self, row: str) -> None:
        rows = self._rows
        rows.append(row)
        self.rows += 1
        if len(rows) >= self.CHUNK_ROWS:
            self._f.write("".join(rows))  # type: ignore[union-attr]
            rows.clear()

    def flush(self) -> None:
        """Hand every buffered row to the file and flush it."""
        if self._f is not None:
            if self._rows:
                self._f.write("".join(self._rows))
                self._rows.clear()
            self._f.flush()

    def close(self) -> None:
        """Write what is buffered, then close (idempotent)."""
        if self._f is not None:
            self.flush()
            self._f.close()
            self._f = None
