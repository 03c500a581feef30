"""The one declaration of the plant FMU's variables.

``modelDescription.xml`` and the C table of value references (``model_variables.h``) are both
generated from :data:`VARIABLES` by :mod:`quadcosim.fmu.build`, so the two can never disagree.
Each entry names the C member of ``ModelData`` (see ``model_quadrotor.c``) that holds it.

Default parameter values are one published set of Bouabdallah's OS4 quadrotor:

* [OS4-sim] the OS4 simulator constants of S. Bouabdallah, *Design and control of quadrotors
  with application to autonomous flying*, PhD thesis no. 3727, EPFL, 2007 (ch. 2, tables of the
  OS4 simulator), also used in S. Bouabdallah and R. Siegwart, "Full control of a quadrotor",
  IEEE/RSJ IROS 2007: m, l, inertias, b, d, Jr (propeller 6e-5 plus motor 4e-7 over gear
  ratio 4), Omega_max, rotor radius, chord (solidity = 2 blades * 0.0394 m / (pi * 0.15 m)),
  pitch, twist, lift slope, blade drag coefficient, hub area Ac, drag coefficients Cx = Cy =
  Cz = 1.32, air density, hub height h = 0.058 m.
* [PX4-iris] motor time constant of PX4's simulated Iris (``timeConstantUp`` 0.0125 s of the
  PX4 Gazebo ``iris`` model), a motor of the same size class; OS4's thesis models the motor as a
  second-order electrical system and gives no single time constant.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: value reference blocks
_PARAM, _INPUT, _OUTPUT = 0, 1000, 2000


@dataclass(frozen=True)
class Variable:
    """One FMU variable.

    Attributes
    ----------
    name : str
        FMI name (the contract of DESIGN.md).
    vr : int
        value reference.
    type : str
        ``"Real"``, ``"Integer"`` or ``"Boolean"``.
    causality : str
        ``"parameter"``, ``"input"`` or ``"output"``.
    member : str
        C member designator in ``ModelData``.
    unit : str
        SI unit symbol ("" for dimensionless or Boolean).
    description : str
        what it is, frame and source.
    start : float | None
        start value (parameters and inputs); outputs have none.
    minimum, maximum : float | None
        declared range, written to ``modelDescription.xml`` (``min``/``max``). The lower bounds
        of the physical parameters are the checks of ``quad_check_params`` in ``quadrotor.c``
        (``tests/core/test_schema_limits.py`` reads them and compares); the maxima are physical
        envelopes (see ``_RANGES``), enforced by the scenario schema, not by the C code.
    minimum_exclusive : bool
        the lower bound itself is refused (the C code checks ``> minimum``); FMI 2.0's ``min``
        cannot say so, the schema does.
    """

    name: str
    vr: int
    type: str
    causality: str
    member: str
    unit: str
    description: str
    start: float | None = None
    minimum: float | None = None
    maximum: float | None = None
    minimum_exclusive: bool = False

    @property
    def variability(self) -> str:
        if self.causality == "parameter":
            return "fixed"
        if self.type == "Real":
            return "continuous"
        return "discrete"

    @property
    def initial(self) -> str | None:
        if self.causality == "parameter":
            return "exact"
        if self.causality == "output":
            return "calculated"
        return None


#: Declared range of each parameter: name -> (minimum, minimum exclusive, maximum); None: no bound.
#:
#: The zero lower bounds are what ``quad_check_params`` in ``quadrotor.c`` refuses at
#: initialisation: ``> 0`` (exclusive) where a zero would divide by zero or keep the vehicle
#: from flying (mass, inertias, arm, thrust factor, rotor speed limit and radius, sub-step),
#: ``>= 0`` elsewhere; ``tests/core/test_schema_limits.py`` reads those CHECK lines and compares.
#: The maxima are generous physical limits, enforced by the scenario schema, not by the C code:
#: far beyond the OS4 (0.53 kg), yet within the largest multirotors built (passenger drones of
#: ~600-900 kg). A value beyond one is a typo or a unit slip, never a vehicle, and only makes
#: the plant's numbers overflow. Parameters without a row here have no declared range.
_RANGES: dict[str, tuple[float | None, bool, float | None]] = {
    "m": (0.0, True, 1000.0),  # kg: a passenger multicopter's take-off mass (EHang 216 600 kg, VoloCity 900 kg)
    "Ixx": (0.0, True, 1e4),  # kg.m2: 1000 kg at a 3 m radius of gyration is 9000 kg.m2
    "Iyy": (0.0, True, 1e4),
    "Izz": (0.0, True, 1e4),
    "l": (0.0, True, 10.0),  # m: the arms of the largest multirotors are ~3 m
    "b": (0.0, True, 100.0),  # N.s2: a 2 m rotor lifting 5 kN at 30 rad/s has b ~ 6
    "d": (0.0, False, 100.0),  # N.m.s2: d is ~ b * rotor radius / 10, below b
    "Jr": (0.0, False, 100.0),  # kg.m2: a 10 kg, 2 m rotor is ~3 kg.m2
    "g": (0.0, False, 100.0),  # m/s2: Earth 9.81, Jupiter's cloud tops 24.8
    "tau_motor": (0.0, False, 10.0),  # s: motor lags are ms (small props) to ~0.5 s (large rotors)
    "omega_max": (0.0, True, 1e4),  # rad/s: ~95,000 rpm; micro propellers reach ~4000 rad/s
    "rho": (0.0, False, 10.0),  # kg/m3: sea level 1.225; 10 is air at ~8 bar
    "Cx": (0.0, False, 10.0),  # drag coefficients of bluff bodies are ~1-2
    "Cy": (0.0, False, 10.0),
    "Cz": (0.0, False, 10.0),
    "Ac": (0.0, False, 100.0),  # m2: the rotor disks of an 18-rotor 900 kg vehicle are ~75 m2
    "Az": (0.0, False, 100.0),
    "rotor_radius": (0.0, True, 10.0),  # m: helicopter rotors reach ~16 m, multirotors' ~1 m
    "rotor_solidity": (0.0, False, 1.0),  # the blades cover at most the whole disk (<= 1 in C too)
    "blade_pitch": (-math.pi / 2, False, math.pi / 2),  # rad: beyond a quarter turn the blade faces backwards
    "blade_twist": (-math.pi / 2, False, math.pi / 2),  # rad: as the pitch
    "blade_lift_slope": (0.0, False, 20.0),  # 1/rad: thin-airfoil theory gives 2*pi
    "blade_cd": (0.0, False, 5.0),  # a flat plate across the flow has ~2
    "hub_height": (-10.0, False, 10.0),  # m: within an arm's reach of the centre of mass (l <= 10 m)
    "z0": (None, False, 0.0),  # m, NED: the C code refuses a start below the ground (z0 <= 0)
    "omega0": (0.0, False, 1e4),  # rad/s: as omega_max (the C code checks omega0 <= omega_max)
    "dt_internal": (0.0, True, 0.1),  # s: the longest exchange step a scenario takes (dt <= 0.1 s)
}


def _params() -> list[Variable]:
    rows: list[tuple] = [
        # name, member, unit, start, description (range: _RANGES)
        ("m", "p.m", "kg", 0.53, "total mass [OS4-sim]"),
        ("Ixx", "p.Ixx", "kg.m2", 6.228e-3, "roll principal inertia about body x (FRD) [OS4-sim]"),
        ("Iyy", "p.Iyy", "kg.m2", 6.228e-3, "pitch principal inertia about body y (FRD) [OS4-sim]"),
        ("Izz", "p.Izz", "kg.m2", 1.121e-2, "yaw principal inertia about body z (FRD) [OS4-sim]"),
        ("l", "p.l", "m", 0.232, "arm length, centre of mass to rotor axis [OS4-sim]"),
        ("b", "p.b", "N.s2", 3.13e-5, "thrust factor, T = b*Omega^2 [OS4-sim]"),
        ("d", "p.d", "N.m.s2", 7.5e-7, "rotor drag-torque factor, Q = d*Omega^2 [OS4-sim]"),
        ("Jr", "p.Jr", "kg.m2", 6.01e-5, "rotor (propeller + geared motor) inertia about its axis [OS4-sim]"),
        ("g", "p.g", "m/s2", 9.81, "gravitational acceleration, +z NED (9.806 in [OS4-sim])"),
        ("tau_motor", "p.tau_motor", "s", 0.0125,
         "first-order rotor speed time constant, 0 = ideal rotors [PX4-iris]"),
        ("omega_max", "p.omega_max", "rad/s", 600.0, "rotor speed limit; commands are clamped to [0, omega_max] [OS4-sim]"),
        ("rho", "p.rho", "kg/m3", 1.293, "air density [OS4-sim]"),
        ("Cx", "p.Cx", "", 1.32, "translational drag coefficient along NED x [OS4-sim]"),
        ("Cy", "p.Cy", "", 1.32, "translational drag coefficient along NED y [OS4-sim]"),
        ("Cz", "p.Cz", "", 1.32, "translational drag coefficient along NED z [OS4-sim]"),
        ("Ac", "p.Ac", "m2", 0.005, "reference area of the x and y drag (centre hub area) [OS4-sim]"),
        ("Az", "p.Az", "m2", 4.0 * math.pi * 0.15**2 + 0.005,
         "reference area of the z drag: four rotor disks plus hub area, as the OS4 simulator does"),
        ("rotor_radius", "p.rotor_radius", "m", 0.15, "propeller radius R [OS4-sim]"),
        ("rotor_solidity", "p.rotor_solidity", "", 2.0 * 0.0394 / (math.pi * 0.15),
         "rotor solidity sigma = blades*chord/(pi*R) [OS4-sim]"),
        ("blade_pitch", "p.blade_pitch", "rad", 0.2618, "blade pitch of incidence theta_0 [OS4-sim]"),
        ("blade_twist", "p.blade_twist", "rad", 0.045, "blade twist theta_tw [OS4-sim]"),
        ("blade_lift_slope", "p.blade_lift_slope", "1/rad", 5.7, "blade section lift slope a [OS4-sim]"),
        ("blade_cd", "p.blade_cd", "", 0.052, "blade section drag coefficient [OS4-sim]"),
        ("hub_height", "p.hub_height", "m", 0.058,
         "height of the rotor plane above the centre of mass (along -z body) [OS4-sim]"),
        ("x0", "p.x0", "m", 0.0, "initial north position (NED)"),
        ("y0", "p.y0", "m", 0.0, "initial east position (NED)"),
        ("z0", "p.z0", "m", 0.0, "initial down position (NED, <= 0; 0 = on the ground)"),
        ("phi0", "p.phi0", "rad", 0.0, "initial roll (ZYX Euler)"),
        ("theta0", "p.theta0", "rad", 0.0, "initial pitch (ZYX Euler)"),
        ("psi0", "p.psi0", "rad", 0.0, "initial yaw (ZYX Euler)"),
        ("vx0", "p.vx0", "m/s", 0.0, "initial north velocity (NED)"),
        ("vy0", "p.vy0", "m/s", 0.0, "initial east velocity (NED)"),
        ("vz0", "p.vz0", "m/s", 0.0, "initial down velocity (NED)"),
        ("p0", "p.p0", "rad/s", 0.0, "initial roll rate (body FRD)"),
        ("q0", "p.q0", "rad/s", 0.0, "initial pitch rate (body FRD)"),
        ("r0", "p.r0", "rad/s", 0.0, "initial yaw rate (body FRD)"),
        ("omega0", "p.omega0", "rad/s", 0.0, "initial speed of every rotor"),
        ("dt_internal", "p.dt_internal", "s", 1e-3, "fixed RK4 sub-step inside each doStep"),
    ]
    out = []
    for i, (name, member, unit, start, desc) in enumerate(rows):
        lo, exclusive, hi = _RANGES.get(name, (None, False, None))
        out.append(Variable(name, _PARAM + i, "Real", "parameter", member, unit, desc, start, lo, hi, exclusive))
    out.append(
        Variable("layout", _PARAM + len(rows), "Integer", "parameter", "p.layout", "",
                 "rotor layout: 0 = plus (paper's mixer: 1 front CW, 2 right CCW, 3 rear CW, "
                 "4 left CCW), 1 = PX4 quad-X (1 front-right CCW, 2 rear-left CCW, "
                 "3 front-left CW, 4 rear-right CW)", 0, 0, 1)
    )
    return out


def _inputs() -> list[Variable]:
    out = []
    for j in range(4):
        out.append(Variable(f"omega_cmd_{j + 1}", _INPUT + j, "Real", "input", f"u.omega_cmd[{j}]",
                            "rad/s", f"speed command of rotor {j + 1} (clamped to [0, omega_max])", 0.0))
    for k, axis in enumerate("xyz"):
        out.append(Variable(f"f_ext_{axis}", _INPUT + 4 + k, "Real", "input", f"u.f_ext[{k}]",
                            "N", f"external force along NED {axis}, applied at the centre of mass", 0.0))
    for k, axis in enumerate("xyz"):
        out.append(Variable(f"tau_ext_{axis}", _INPUT + 7 + k, "Real", "input", f"u.tau_ext[{k}]",
                            "N.m", f"external torque about body (FRD) {axis}", 0.0))
    for k, axis in enumerate("xyz"):
        out.append(Variable(f"wind_{axis}", _INPUT + 10 + k, "Real", "input", f"u.wind[{k}]",
                            "m/s", f"wind velocity along NED {axis}", 0.0))
    return out


def _outputs() -> list[Variable]:
    rows = [
        ("x", "y.pos[0]", "m", "north position (NED)"),
        ("y", "y.pos[1]", "m", "east position (NED)"),
        ("z", "y.pos[2]", "m", "down position (NED)"),
        ("vx", "y.vel[0]", "m/s", "north velocity (NED)"),
        ("vy", "y.vel[1]", "m/s", "east velocity (NED)"),
        ("vz", "y.vel[2]", "m/s", "down velocity (NED)"),
        ("phi", "y.euler[0]", "rad", "roll (ZYX Euler)"),
        ("theta", "y.euler[1]", "rad", "pitch (ZYX Euler)"),
        ("psi", "y.euler[2]", "rad", "yaw (ZYX Euler)"),
        ("p", "y.rate[0]", "rad/s", "roll rate (body FRD)"),
        ("q", "y.rate[1]", "rad/s", "pitch rate (body FRD)"),
        ("r", "y.rate[2]", "rad/s", "yaw rate (body FRD)"),
        ("qw", "y.quat[0]", "", "attitude quaternion body to NED, scalar part"),
        ("qx", "y.quat[1]", "", "attitude quaternion body to NED, x part"),
        ("qy", "y.quat[2]", "", "attitude quaternion body to NED, y part"),
        ("qz", "y.quat[3]", "", "attitude quaternion body to NED, z part"),
        ("acc_x", "y.acc[0]", "m/s2", "specific force along body x (what an accelerometer reads)"),
        ("acc_y", "y.acc[1]", "m/s2", "specific force along body y (what an accelerometer reads)"),
        ("acc_z", "y.acc[2]", "m/s2", "specific force along body z (-g at rest)"),
        ("omega_1", "y.omega[0]", "rad/s", "actual speed of rotor 1"),
        ("omega_2", "y.omega[1]", "rad/s", "actual speed of rotor 2"),
        ("omega_3", "y.omega[2]", "rad/s", "actual speed of rotor 3"),
        ("omega_4", "y.omega[3]", "rad/s", "actual speed of rotor 4"),
    ]
    out = [
        Variable(name, _OUTPUT + i, "Real", "output", member, unit, desc)
        for i, (name, member, unit, desc) in enumerate(rows)
    ]
    out.append(Variable("on_ground", _OUTPUT + len(rows), "Boolean", "output", "y.on_ground", "",
                        "resting on the ground plane z = 0"))
    return out


#: every variable of the FMU, in modelDescription order
VARIABLES: tuple[Variable, ...] = tuple(_params() + _inputs() + _outputs())

#: parameter name -> Variable
PARAMETERS: dict[str, Variable] = {v.name: v for v in VARIABLES if v.causality == "parameter"}
#: the output names in their declared order (the order of the gateway's plant rows)
OUTPUTS: tuple[str, ...] = tuple(v.name for v in VARIABLES if v.causality == "output")
