"""How the vehicles of a run are numbered on MAVLink: system ids for teams of any size.

MAVLink has 255 system ids; 255 is the ground stations' (QGroundControl, MAVProxy), so a network
holds at most :data:`MAX_SYSTEMS` = 254 vehicles. The links of a run are of two kinds:

* **HIL links** (gateway ↔ autopilot, one TCP connection per vehicle) are point to point: each
  carries one vehicle's frames, so ids may repeat across them. Vehicle ``i`` (0-based: the
  team first, then the moving obstacles) has system id :func:`system_id` ``(i) = i mod 254 + 1``
  — ``i + 1`` for the first 254, as before, so every scenario up to 254 vehicles is numbered
  as it always was;
* **shared networks** need unique ids: the ground-station links of ``--ground-links`` (every
  vehicle's link to the one ground-station port) and the moving obstacles' position broadcasts
  (to the team's traffic port). So a run has at most 254 moving obstacles (consecutive
  indices, hence distinct ids), and ground links only for a team of at most 254 vehicles.

Files of a run stay named by the vehicle's number ``i + 1`` (``telemetry/<i + 1>_<name>…``),
which is unique whatever the team's size.
"""

from __future__ import annotations

#: vehicles one MAVLink network can tell apart (ids 1..254; 255 is the ground stations')
MAX_SYSTEMS = 254


def system_id(index: int) -> int:
    """MAVLink system id of vehicle ``index`` (0-based) on its HIL link: ``index mod 254 + 1``.

    >>> [system_id(i) for i in (0, 1, 253, 254, 255, 999)]
    [1, 2, 254, 1, 2, 238]
    """
    if index < 0:
        raise ValueError(f"a vehicle index is >= 0, got {index}")
    return index % MAX_SYSTEMS + 1


def unique_on_one_network(n_vehicles: int) -> bool:
    """Whether ``n_vehicles`` consecutive vehicles have distinct ids (a ground-station network,
    the obstacles' broadcasts)."""
    return n_vehicles <= MAX_SYSTEMS
