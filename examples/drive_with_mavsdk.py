"""Watch a real-time run from MAVSDK, as from any PX4 ground-station tool.

The run is ``quadcosim run scenarios/paper_scenario1.toml --realtime --ground-links``, started
with :func:`run_scenario` in a thread. Each vehicle then is a PX4-style autopilot on MAVLink
(system id i + 1); MAVSDK (PyPI ``mavsdk``, the C++ library) listens where PX4 SITL's offboard
API listens, UDP 14540 + the run's port offset, and finds the leader there. This script reads
its telemetry, its position and a formation parameter; commanding it (``Action``, ``Offboard``,
``Mission``) works the same way, see the README's ground-station section.

Run ``python examples/drive_with_mavsdk.py`` (about 20 s of wall clock).
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import Telemetry

import quadcosim.scenarios
from quadcosim.core.ports import free_offset
from quadcosim.core.schema.scenario import load_scenario, replace_in
from quadcosim.flight.runner import RunResult, run_scenario

SCENARIO = Path(quadcosim.scenarios.__file__).with_name("paper_scenario1.toml")
OFFBOARD_PORT = 14540  #: MAVSDK's port for vehicle 0 (the leader), before the port offset


def _eventually(predicate, timeout: float, what: str):
    """Poll ``predicate`` on the wall clock until it returns something true."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise TimeoutError(f"no {what} within {timeout:g} s")


def run(duration: float = 20.0, speed: float = 1.0, out: str | Path = "results", port_offset: int | None = None,
        timeout: float = 20.0) -> dict:  # fmt: skip
    """Fly scenario 1 in real time with ground links, read the leader over MAVSDK, wait for the end.

    Parameters
    ----------
    duration : float
        Simulated time [s] of the run (the reading must fit in it).
    speed : float
        Real-time factor of the run [-] (1 = wall clock).
    out : path
        Parent folder of the results folder.
    port_offset : int, optional
        Moves every port of the run (default: a free one).
    timeout : float
        Wall-clock limit [s] for each thing awaited over MAVLink.

    Returns
    -------
    dict
        ``sysid``, ``armed``, ``in_air``, ``flight_mode``; ``ned`` (north, east, down [m]) and
        ``geodetic`` (lat, lon [deg], altitude above home [m]) of the leader; ``form_spacing``
        [m] (the ``FORM_SPACING`` parameter); ``status`` of the run and its ``folder``.
    """
    sc = replace_in(load_scenario(SCENARIO), duration=float(duration))
    offset = free_offset(len(sc.vehicles) + 2) if port_offset is None else port_offset
    outcome: dict[str, RunResult | BaseException] = {}

    def fly() -> None:
        try:
            outcome["result"] = run_scenario(sc, out, port_offset=offset, realtime=True, speed=speed, progress=False,
                                             ground_links=True)  # fmt: skip
        except BaseException as exc:  # noqa: BLE001 - handed to the main thread
            outcome["error"] = exc

    flight = threading.Thread(target=fly, name="quadcosim run", daemon=True)
    flight.start()
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{OFFBOARD_PORT + offset}")
        system = sdk.first_autopilot(timeout)
        if system is None:
            raise TimeoutError(f"no autopilot on UDP {OFFBOARD_PORT + offset} within {timeout:g} s")
        telemetry = Telemetry(system)
        # the values are those of the last message of their kind: wait until each has come
        # (the heartbeat, at 1 Hz, says armed; the extended state says in the air)
        _eventually(lambda: telemetry.armed() and telemetry.in_air(), timeout, "leader armed in the air")
        pos = _eventually(lambda: (p := telemetry.position_velocity_ned().position).down_m < -1.0 and p,
                          timeout, "leader position in flight")  # fmt: skip
        geo = telemetry.position()
        read = {
            "sysid": system.get_system_id(),
            "armed": telemetry.armed(),
            "in_air": telemetry.in_air(),
            "flight_mode": telemetry.flight_mode().name,
            "ned": (pos.north_m, pos.east_m, pos.down_m),
            "geodetic": (geo.latitude_deg, geo.longitude_deg, geo.relative_altitude_m),
            "form_spacing": Param(system).get_param_float("FORM_SPACING"),
        }
    finally:
        sdk.destroy()
        flight.join()
    if "error" in outcome:
        raise outcome["error"]
    result = outcome["result"]
    read.update(status=result.status, folder=str(result.folder))
    return read


if __name__ == "__main__":
    for key, value in run().items():
        print(f"{key:>13}: {value}")
