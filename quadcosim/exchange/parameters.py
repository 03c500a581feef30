"""The FMU parameter values that make a scenario's vehicle fly in the exchange FMUs as
``quadcosim run`` flies it.

:func:`controller_parameters` reads the cascade the team process builds for the vehicle
(:func:`quadcosim.controller.autopilot.cascades.build_cascade`: the vehicle definition's
nominal parameters, the default outer loop, the scenario's inner loop and, for ANFIS, the
shipped trained systems); :func:`reference_parameters` reads the
:class:`~quadcosim.controller.team.planner.TeamPlanner` of the scenario, including the join
duration it finds numerically and the climb time. Every value is the Python object's own
number, so the FMUs compute the Python's numbers.

Example
-------
>>> from quadcosim.core.schema.scenario import load_scenario
>>> from quadcosim.exchange.parameters import controller_parameters, reference_parameters
>>> sc = load_scenario("scenarios/paper_scenario1.toml")
>>> controller_parameters(sc, 0)["inner"]
1
>>> reference_parameters(sc, 1)["join_duration"]
15.0
"""

from __future__ import annotations

from quadcosim.controller.autopilot.cascades import build_cascade
from quadcosim.controller.laws.anfis_controller import CHANNELS, AnfisAttitudeController
from quadcosim.controller.laws.attitude import BacksteppingAttitude
from quadcosim.controller.team.formation import Blend
from quadcosim.controller.team.planner import TeamPlanner
from quadcosim.core.schema.scenario import Scenario
from quadcosim.exchange import controller_variables, reference_variables

_NOMINAL = ("m", "Ixx", "Iyy", "Izz", "l", "b", "d", "Jr", "g", "omega_max")


def _vehicle(scenario: Scenario, index: int):
    if not (isinstance(index, int) and 0 <= index < len(scenario.team)):
        raise IndexError(f"vehicle index {index!r}: the scenario's team has {len(scenario.team)} vehicles (0-based)")
    return scenario.team[index]


def controller_parameters(scenario: Scenario, index: int, inner: str | None = None) -> dict[str, float | int]:
    """Parameters of ``QuadrotorController`` for team vehicle ``index`` (0-based, scenario order).

    Parameters
    ----------
    scenario : Scenario
    index : int
        The vehicle's place in ``scenario.team``.
    inner : str, optional
        Inner loop (``"anfis"``, ``"backstepping"``); default: the scenario's ``controller``
        (what ``quadcosim run`` flies unless told otherwise).

    Returns
    -------
    dict
        Every parameter of the FMU by name (:data:`.controller_variables.PARAMETERS`): floats
        for Real [SI units as declared], int for Integer, bool for Boolean. The ANFIS systems
        are the cascade's (the shipped ones) also when the inner loop is backstepping.
    """
    vehicle = _vehicle(scenario, index)
    kind = inner or scenario.controller
    cascade = build_cascade(vehicle.vehicle, kind)  # its laws' objects (compiled or not, the same numbers)
    pos, att, nom = cascade.position, cascade.attitude, cascade.params
    g = pos.gains
    out: dict[str, float | int] = {}
    for axes, gains in (("xy", g.xy), ("z", g.z)):
        for k in ("k1", "k2", "c1", "c2"):
            out[f"position.{axes}.{k}"] = float(getattr(gains, k))
    for j, axis in enumerate("xyz"):
        out[f"position.v_max_{axis}"] = float(g.v_max[j])
    out["position.tilt_max"] = float(g.tilt_max)
    out["position.thrust_min_fraction"] = float(g.thrust_min_fraction)
    out["position.thrust_max_fraction"] = float(g.thrust_max_fraction)
    out["position.integral_limit"] = float(g.integral_limit)
    if isinstance(att, BacksteppingAttitude):
        alpha = att.gains
        gyro = att.gyro_compensation
        systems = AnfisAttitudeController(nom).systems
    elif isinstance(att, AnfisAttitudeController):
        alpha = BacksteppingAttitude(nom).gains
        gyro = BacksteppingAttitude(nom).gyro_compensation
        systems = att.systems
    else:  # pragma: no cover (the registry has these two)
        raise TypeError(f"inner loop {kind!r} has no controller FMU counterpart")
    for k in range(1, 7):
        out[f"attitude.alpha{k}"] = float(getattr(alpha, f"alpha{k}"))
    out["attitude.gyro_compensation"] = bool(gyro)
    for name in _NOMINAL:
        out[name] = float(getattr(nom, name))
    out["outer_divisor"] = int(cascade.outer_divisor)
    out["inner"] = 1 if isinstance(att, AnfisAttitudeController) else 0
    n = controller_variables.N_MF
    out["anfis.n_mf"] = n
    for ch, system in zip(CHANNELS, systems):
        model = getattr(system, "model", system)
        if model.n_mf != n:
            raise ValueError(f"the {ch} system has {model.n_mf} MFs per input; the controller FMU holds {n}")
        for i in range(2):
            for j in range(n):
                for v, name in enumerate("abc"):
                    out[f"anfis.{ch}.mf{i + 1}[{j + 1}].{name}"] = float(model.premise[i, j, v])
        for i in range(n):
            for j in range(n):
                for v, name in enumerate("pqr"):
                    out[f"anfis.{ch}.rule[{i + 1},{j + 1}].{name}"] = float(model.consequent[i * n + j, v])
    missing = set(controller_variables.PARAMETERS) - set(out)
    if missing:  # pragma: no cover (the table and this function are kept together)
        raise RuntimeError(f"controller_parameters misses {sorted(missing)}")
    return out


def reference_problems(scenario: Scenario) -> list[str]:
    """What in ``scenario`` the reference FMU cannot reproduce (empty: it reproduces the planner).

    The FMU implements the free flight: a straight path, no stationary or moving obstacles, a
    rigid formation (``triangle`` or ``custom`` offsets, ``world`` or ``leader_heading``
    frame), started in hover or on the ground, no ground-station commands.
    """
    found = []
    if scenario.path.kind != "straight":
        found.append(f"path.kind = {scenario.path.kind!r} (the FMU flies a straight path)")
    if scenario.obstacles:
        found.append(f"{len(scenario.obstacles)} stationary obstacle(s) (the FMU plans no bypass)")
    if scenario.moving_obstacles:
        found.append(f"{len(scenario.moving_obstacles)} moving obstacle(s) (the FMU plans no evasion)")
    if scenario.formation.shape == "line":
        found.append("formation.shape = 'line' (the FMU flies rigid slots)")
    return found


def reference_parameters(scenario: Scenario, index: int) -> dict[str, float | int]:
    """Parameters of ``FormationReference`` for team vehicle ``index`` (0-based, scenario order).

    Parameters
    ----------
    scenario : Scenario
        A free flight (see :func:`reference_problems`).
    index : int
        The vehicle's place in ``scenario.team``.

    Returns
    -------
    dict
        Every parameter of the FMU by name (:data:`.reference_variables.PARAMETERS`): floats
        [SI units as declared; ``path.heading`` in degrees], int for Integer, bool for Boolean.
        ``join_duration`` is the duration TeamPlanner found for this follower's join (0 for the
        leader and a follower that starts in its slot); ``climb_time`` is the team's climb.

    Raises
    ------
    ValueError
        When the scenario is not a free flight the FMU reproduces (names what is not).
    """
    problems = reference_problems(scenario)
    if problems:
        raise ValueError(f"scenario {scenario.name!r}: the reference FMU cannot reproduce " + "; ".join(problems))
    vehicle = _vehicle(scenario, index)
    planner = TeamPlanner(scenario)
    sc = scenario
    lead = sc.team[sc.leader_index]
    is_leader = index == sc.leader_index
    offset = (0.0, 0.0, 0.0)
    join_start, join_duration = 0.0, 0.0
    if not is_leader:
        k = list(sc.follower_indices).index(index)
        offset = tuple(float(v) for v in planner._offsets[k])
        fn = planner._fn[index]
        if isinstance(fn, Blend):
            join_start, join_duration = fn.t0, fn.duration
    out: dict[str, float | int] = {
        "t_start": 0.0,
        "path.x0": float(lead.position[0]),
        "path.y0": float(lead.position[1]),
        "path.heading": float(sc.path.heading),
        "path.length": float(sc.path.length),
        "path.speed": float(sc.path.speed),
        "path.acceleration": float(sc.path.acceleration),
        "path.start_time": float(sc.path.start_time),
        "altitude": float(sc.formation.altitude),
        "leader": is_leader,
        "frame": 1 if sc.formation.frame == "leader_heading" else 0,
        "offset_x": offset[0],
        "offset_y": offset[1],
        "offset_z": offset[2],
        "start_x": float(vehicle.position[0]),
        "start_y": float(vehicle.position[1]),
        "start_z": float(vehicle.position[2]),
        "join_start": float(join_start),
        "join_duration": float(join_duration),
        "climb_time": float(planner.climb_time),
        "yaw": float(vehicle.yaw),
    }
    missing = set(reference_variables.PARAMETERS) - set(out)
    if missing:  # pragma: no cover
        raise RuntimeError(f"reference_parameters misses {sorted(missing)}")
    return out
