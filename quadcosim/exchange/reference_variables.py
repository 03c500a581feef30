"""The one declaration of the reference FMU's (``FormationReference``) variables.

One instance per team vehicle gives that vehicle's reference of the paper's free flight
(scenario 1: a straight leader path, no obstacles), as
:class:`~quadcosim.controller.team.planner.TeamPlanner` computes it: the leader's straight
path flown with the smooth speed profile (:mod:`~quadcosim.controller.team.path`), each
follower's rigid formation slot about it, the followers' join from their start positions (the
polar blend about the leader, :class:`~quadcosim.controller.team.formation.Blend`), the climb
from the start heights to the formation altitude, and the start yaw. The start values are
those of scenario 1's leader. :func:`quadcosim.exchange.parameters.reference_parameters` gives
the values of any vehicle of a scenario the FMU can reproduce.

The outputs are named like the controller FMU's reference inputs (``x_ref … dpsi_ref``), plus
``t_ref``, the scenario time they are for.
"""

from __future__ import annotations

from quadcosim.fmu.variables import Variable

_PARAM, _OUTPUT = 0, 2000

#: units this FMU uses beyond quadcosim.fmu.build.UNITS (base-unit exponents, factor to SI)
UNITS: dict[str, dict[str, float]] = {"deg": {"rad": 1, "factor": 0.017453292519943295}}


def _params() -> list[Variable]:
    rows: list[tuple] = [  # name, type, member, unit, start, description, min, max
        ("t_start", "Real", "p.t_start", "s", 0.0,
         ("scenario time at the experiment's start: the references are those of t_start plus the time stepped "
         "since (set it to the master's startTime when that is not 0)"), None, None),
        ("path.x0", "Real", "p.x0", "m", 0.0, "start of the leader's straight path: the leader's start, north (NED)",
         None, None),
        ("path.y0", "Real", "p.y0", "m", 0.0, "start of the leader's straight path: the leader's start, east (NED)",
         None, None),
        ("path.heading", "Real", "p.heading", "deg", 0.0,
         "direction of the leader's path, clockwise from north (scenario path.heading)", None, None),
        ("path.length", "Real", "p.length", "m", 75.0, "length of the leader's path (>= 1e-6)", 1e-6, None),
        ("path.speed", "Real", "p.speed", "m/s", 1.5, "cruise speed along the path (> 0)", 0.0, None),
        ("path.acceleration", "Real", "p.accel", "m/s2", 0.3,
         "peak tangential acceleration of the speed profile's smoothstep ramps (> 0)", 0.0, None),
        ("path.start_time", "Real", "p.path_t0", "s", 0.0, "the leader holds its start until this time (>= 0)",
         0.0, None),
        ("altitude", "Real", "p.altitude", "m", 10.0, "formation altitude above home: z_ref = -altitude (NED)",
         None, None),
        ("leader", "Boolean", "p.leader", "", 1,
         "this vehicle is the leader: its reference is the path's own (offset and join are not used)", None, None),
        ("frame", "Integer", "p.frame", "", 0,
         ("frame of the slot offset: 0 = world (NED, the paper's), 1 = leader_heading (x along the path's "
         "heading, y to its right)"), 0, 1),
        ("offset_x", "Real", "p.offset[0]", "m", 0.0, "follower's slot offset from the leader, x of frame", None, None),
        ("offset_y", "Real", "p.offset[1]", "m", 0.0, "follower's slot offset from the leader, y of frame", None, None),
        ("offset_z", "Real", "p.offset[2]", "m", 0.0, "follower's slot offset from the leader, z of frame", None, None),
        ("start_x", "Real", "p.start[0]", "m", 0.0, "this vehicle's start position, north (NED)", None, None),
        ("start_y", "Real", "p.start[1]", "m", 0.0, "this vehicle's start position, east (NED)", None, None),
        ("start_z", "Real", "p.start[2]", "m", -10.0,
         "this vehicle's start position, down (NED): the climb starts here", None, None),
        ("join_start", "Real", "p.join_t0", "s", 0.0,
         ("start of the follower's join from its start position into its slot (the planner's: 0, or climb_time "
         "for a start on the ground)"), None, None),
        ("join_duration", "Real", "p.join_T", "s", 0.0,
         ("duration of the join (0: the vehicle is in its slot from the start); TeamPlanner finds it numerically "
         "(formation.join_time lengthened until every velocity component stays within the limit): "
         "quadcosim.exchange.parameters.reference_parameters computes it"), 0.0, None),
        ("climb_time", "Real", "p.climb_time", "s", 0.0,
         ("duration of the quintic blend of z from start_z to -altitude (0: none), the team's "
         "(TeamPlanner.climb_time)"), 0.0, None),
        ("yaw", "Real", "p.yaw", "rad", 0.0, "yaw reference: the vehicle's start yaw", None, None),
    ]
    return [Variable(name, _PARAM + k, typ, "parameter", member, unit, desc, start, lo, hi)
            for k, (name, typ, member, unit, start, desc, lo, hi) in enumerate(rows)]


#: outputs (name, unit, description), in PositionReference.values() order, then the time
OUTPUT_ROWS: tuple[tuple[str, str, str], ...] = (
    ("x_ref", "m", "reference north position (NED)"),
    ("y_ref", "m", "reference east position (NED)"),
    ("z_ref", "m", "reference down position (NED)"),
    ("vx_ref", "m/s", "reference north velocity (NED)"),
    ("vy_ref", "m/s", "reference east velocity (NED)"),
    ("vz_ref", "m/s", "reference down velocity (NED)"),
    ("ax_ref", "m/s2", "reference north acceleration (NED)"),
    ("ay_ref", "m/s2", "reference east acceleration (NED)"),
    ("az_ref", "m/s2", "reference down acceleration (NED)"),
    ("psi_ref", "rad", "reference yaw (ZYX Euler)"),
    ("dpsi_ref", "rad/s", "reference yaw rate"),
    ("t_ref", "s", "scenario time of these references (t_start plus the time stepped)"),
)


def _outputs() -> list[Variable]:
    return [Variable(name, _OUTPUT + k, "Real", "output", f"y.v[{k}]", unit, desc)
            for k, (name, unit, desc) in enumerate(OUTPUT_ROWS)]


#: every variable of the FMU, in modelDescription order
VARIABLES: tuple[Variable, ...] = tuple(_params() + _outputs())
#: parameter name -> Variable
PARAMETERS: dict[str, Variable] = {v.name: v for v in VARIABLES if v.causality == "parameter"}
#: output names in their declared order
OUTPUTS: tuple[str, ...] = tuple(v.name for v in VARIABLES if v.causality == "output")
