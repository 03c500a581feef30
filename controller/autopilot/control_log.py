"""The controller's side of a vehicle's telemetry: one row per control step it answered.

Columns (as :mod:`quadcosim.results.telemetry` merges them with the gateway's plant rows)::

    t                                  simulation time of the answered sensor frame [s]
    x_ref y_ref z_ref                  position reference the outer loop tracked, NED [m]
    phi_ref theta_ref psi_ref          attitude reference the inner loop tracked, ZYX [rad]
    U1 U2 U3 U4                        requested virtual controls [N, N, N, N·m]
    omega_cmd_1 … omega_cmd_4          rotor speed commands after the mixer [rad/s]
    mode                               what the vehicle was doing (text, e.g. "formation")

A vehicle flying on its own estimate (``state_source = "estimator"``) also logs the state it
flew on, before ``mode``: ``x_est y_est z_est`` [m NED], ``vx_est vy_est vz_est`` [m/s],
``phi_est theta_est psi_est`` [rad] (:data:`ESTIMATE_COLUMNS`).

``t`` is written as ``time_usec / 1e6`` of the sensor frame, which is the time key the merge
joins on. The rows are spooled binary (:mod:`quadcosim.core.spool`); the file's suffix says
what the log becomes when it closes (``.spool``: it stays the spool the results merge reads;
``.parquet`` or ``.csv``: that table).
"""

from __future__ import annotations

from array import array
from pathlib import Path

from quadcosim.controller.team.planner import MODES as PLANNER_MODES
from quadcosim.core.spool import RowSpool

COLUMNS: tuple[str, ...] = (
    "t", "x_ref", "y_ref", "z_ref", "phi_ref", "theta_ref", "psi_ref",
    "U1", "U2", "U3", "U4", "omega_cmd_1", "omega_cmd_2", "omega_cmd_3", "omega_cmd_4", "mode",
)  # fmt: skip


#: the estimated state, logged by a vehicle that flies on its estimator (inserted before ``mode``)
ESTIMATE_COLUMNS: tuple[str, ...] = (
    "x_est", "y_est", "z_est", "vx_est", "vy_est", "vz_est", "phi_est", "theta_est", "psi_est",
)  # fmt: skip

#: what the ``mode`` column may hold: the climb of a ground start, then the planner's modes
MODES: tuple[str, ...] = ("takeoff", *PLANNER_MODES)


def _floats(values) -> list[float]:
    """Python floats of a sequence or array (numpy scalars print and format slower)."""
    out = values.tolist() if hasattr(values, "tolist") else [float(v) for v in values]
    return [float(v) for v in out]


class ControlLog:
    """Writes one vehicle's control rows.

    Rows are held as numbers in a :class:`~quadcosim.core.spool.RowSpool` while the run flies and
    become text at :meth:`close`, so the formatting costs nothing on the lockstep's path.

    Parameters
    ----------
    path : path-like
        The file (its folder is created).
    every : int
        Write every ``every``-th step only (the scenario's ``results.decimation``; the plant rows
        uses the same, so rows match). Steps are counted from ``time_usec / dt_usec``.
    dt : float
        Control step [s], to count steps from time stamps.
    estimate : bool
        Add the :data:`ESTIMATE_COLUMNS` (the rows then need ``est``).
    """

    def __init__(self, path: str | Path, every: int = 1, dt: float = 0.004, estimate: bool = False) -> None:
        if isinstance(every, bool) or not isinstance(every, int) or every < 1:
            raise ValueError(f"every must be an integer >= 1 (write every n-th step), got {every!r}")
        self.path = Path(path)
        self.every = every
        self.dt_usec = int(round(dt * 1e6))
        self.columns = (*COLUMNS[:-1], *ESTIMATE_COLUMNS, COLUMNS[-1]) if estimate else COLUMNS
        self.estimate = estimate
        mode_col = len(self.columns) - 1
        self._spool: RowSpool | None = RowSpool(self.path, self.columns, {mode_col: MODES})
        self._mode_index = {m: self._spool.label_index(mode_col, m) for m in MODES}

    @property
    def rows(self) -> int:
        """Rows written so far."""
        return self._spool.rows if self._spool is not None else self._rows_at_close

    _rows_at_close = 0

    def write(self, time_usec: int, pos_ref, att_ref, commands, omega, mode: str) -> None:
        """Add the row of the step answering the sensor frame stamped ``time_usec`` [µs].

        ``pos_ref`` (3,) [m], ``att_ref`` (3,) [rad], ``commands`` (U1..U4), ``omega`` (4,) [rad/s],
        ``mode`` one of :data:`MODES`.
        """
        x, y, z = _floats(pos_ref)
        self.write_values(time_usec, x, y, z, (*_floats(att_ref), *_floats(commands), *_floats(omega)), mode)

    def write_values(self, time_usec: int, x_ref: float, y_ref: float, z_ref: float, values: tuple, mode: str,
                     est: tuple = ()) -> None:  # fmt: skip
        """:meth:`write` on plain floats (the same bytes): ``values`` are the 11 floats
        (φ_d, θ_d, ψ_d [rad], U1, U2, U3 [N], U4 [N·m], Ω1…Ω4 [rad/s]) of ``Cascade.step_values``;
        ``est`` the 9 floats of the estimate (with ``estimate=True``: position, velocity, Euler).

        Raises
        ------
        ValueError
            ``mode`` is not one of :data:`MODES`.
        """
        spool = self._spool
        if spool is None:
            return
        if self.every > 1 and (time_usec // self.dt_usec) % self.every:
            return
        m = self._mode_index.get(mode)
        if m is None:
            m = spool.label_index(len(self.columns) - 1, mode)  # raises, naming the allowed modes
        if self.estimate:
            if len(est) != len(ESTIMATE_COLUMNS):
                raise ValueError(f"est must be the {len(ESTIMATE_COLUMNS)} floats {ESTIMATE_COLUMNS}, got {len(est)}")
            spool.add((time_usec / 1e6, x_ref, y_ref, z_ref, *values, *est, m))
        else:
            spool.add((time_usec / 1e6, x_ref, y_ref, z_ref, *values, m))

    def mode_value(self, mode: str) -> float:
        """The number the ``mode`` column holds for ``mode`` (one of :data:`MODES`)."""
        m = self._mode_index.get(mode)
        return m if m is not None else self._spool.label_index(len(self.columns) - 1, mode)

    def add_rows(self, data: bytes) -> None:
        """Add whole rows given as native float64 bytes (a compiled team step's rows: the
        numbers :meth:`write_values` adds, decimation already applied)."""
        spool = self._spool
        if spool is None or not data:
            return
        if len(data) % (8 * len(self.columns)):
            raise ValueError(f"rows of {len(self.columns)} float64 expected, got {len(data)} bytes")
        rows = array("d")
        rows.frombytes(data)
        spool.add(rows)

    def close(self) -> None:
        """Write the table (a ``.spool`` path keeps the spool for the results merge), then release it (idempotent)."""
        if self._spool is not None:
            self._rows_at_close = self._spool.rows
            self._spool.close()
            self._spool = None
