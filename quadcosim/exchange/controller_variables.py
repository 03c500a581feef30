"""The one declaration of the controller FMU's (``QuadrotorController``) variables.

``modelDescription.xml`` and the C table (``model_variables.h``) are generated from
:data:`VARIABLES` by :mod:`quadcosim.fmu.build`; each entry names the C member of ``ModelData``
in ``controller_model.c`` that holds it. The start values are the Python defaults
(:class:`~quadcosim.controller.laws.position.PositionGains`,
:class:`~quadcosim.controller.laws.attitude.AttitudeGains`,
:class:`~quadcosim.controller.laws.params.NominalParams`) and the shipped trained ANFIS
systems (``controller/data/anfis_{roll,pitch,yaw}.json``, the files the Python controller
loads; the ``.fis`` exports beside them hold the same numbers), read when this module is
imported, i.e. when the FMU is built.

Naming (FMI structured names, indices 1-based):

* inputs ``x, y, z`` [m], ``vx, vy, vz`` [m/s] (NED), ``phi, theta, psi`` [rad] (ZYX Euler),
  ``p, q, r`` [rad/s] (body FRD) — the plant FMU's outputs of the same names;
  ``x_ref … az_ref`` (NED m, m/s, m/s²), ``psi_ref`` [rad], ``dpsi_ref`` [rad/s];
* outputs ``omega_cmd_1..4`` [rad/s] (the plant's inputs of the same names), and for
  inspection ``U1..U4`` [N, N, N, N·m], ``phi_d, theta_d, psi_d`` [rad];
* parameters ``position.xy.k1 …`` (the outer loop's
  :class:`~quadcosim.controller.laws.backstepping.AxisGains` of the x/y and the z axes),
  ``position.v_max_x …``, ``position.tilt_max``, ``position.thrust_min_fraction``,
  ``position.thrust_max_fraction``, ``position.integral_limit``; ``attitude.alpha1..6``,
  ``attitude.gyro_compensation``; the nominal vehicle ``m, Ixx, Iyy, Izz, l, b, d, Jr, g,
  omega_max`` (the plant's parameter names); ``outer_divisor``; ``inner`` (0 backstepping,
  1 ANFIS); ``anfis.n_mf``; and per channel ``ch`` in roll, pitch, yaw:
  ``anfis.ch.mf1[j].a|b|c`` (MF j of input 1, the angle error), ``anfis.ch.mf2[j].a|b|c``
  (MF j of input 2, the error rate) of ``1/(1 + |(x − c)/a|^(2b))``, and
  ``anfis.ch.rule[i,j].p|q|r`` of rule (MF i of input 1, MF j of input 2),
  ``f = p·x1 + q·x2 + r``.

The number of MFs per input is fixed by the table: ``anfis.n_mf`` is declared with the shipped
systems' count as start, minimum and maximum; the C code refuses any other value, and a user
system (resource file) of another size, naming the count the FMU was built for.
"""

from __future__ import annotations

import math

from quadcosim.controller.laws.anfis_controller import CHANNELS, load_default_systems
from quadcosim.controller.laws.attitude import AttitudeGains
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.position import PositionGains
from quadcosim.fmu.variables import Variable

#: value reference blocks (as the plant's)
_PARAM, _INPUT, _OUTPUT = 0, 1000, 2000

#: units this FMU uses beyond quadcosim.fmu.build.UNITS (base-unit exponents)
UNITS: dict[str, dict[str, int]] = {
    "1/s": {"s": -1},
    "m.s": {"m": 1, "s": 1},
    "N/rad": {"kg": 1, "m": 1, "s": -2, "rad": -1},
    "N.s/rad": {"kg": 1, "m": 1, "s": -1, "rad": -1},
    "N.m/rad": {"kg": 1, "m": 2, "s": -2, "rad": -1},
    "N.m.s/rad": {"kg": 1, "m": 2, "s": -1, "rad": -1},
}

#: per channel: (error unit, error-rate unit, output unit, p unit, q unit, what the output is)
_CHANNEL_UNITS = {
    "roll": ("rad", "rad/s", "N", "N/rad", "N.s/rad", "U2 [N] (tau_x = l*U2)"),
    "pitch": ("rad", "rad/s", "N", "N/rad", "N.s/rad", "U3 [N] (tau_y = l*U3)"),
    "yaw": ("rad", "rad/s", "N.m", "N.m/rad", "N.m.s/rad", "U4 [N.m] (tau_z = U4)"),
}
_ERRORS = {
    "roll": ("e_phi = phi - phi_d", "de_phi = dphi - dphi_d (Euler rates)"),
    "pitch": ("e_theta = theta - theta_d", "de_theta = dtheta - dtheta_d (Euler rates)"),
    "yaw": ("e_psi = wrap(psi - psi_d)", "de_psi = dpsi - dpsi_d (Euler rates)"),
}


def shipped_systems() -> tuple:
    """The shipped roll, pitch and yaw systems (``FisFile``), the FMU's ANFIS start values."""
    return load_default_systems()


def _params() -> list[Variable]:
    pg, ag, nom = PositionGains(), AttitudeGains(), NominalParams()
    rows: list[tuple] = []  # name, type, member, unit, start, description, min, max
    axis_doc = {
        "k1": ("", "weight of the position error in g1 = k1*e + k2*int(e) (> 0)"),
        "k2": ("1/s", "weight of the error integral in g1 (>= 0; 0 removes the integral action)"),
        "c1": ("1/s", "decay rate of g1 under the virtual velocity (> 0)"),
        "c2": ("1/s", "decay rate of the velocity error g2 (> 0)"),
    }
    for axes, gains, what in (("xy", pg.xy, "north and east axes (NED x, y)"), ("z", pg.z, "down axis (NED z)")):
        for k, (unit, doc) in axis_doc.items():
            rows.append((f"position.{axes}.{k}", "Real", f"p.{axes}[{list(axis_doc).index(k)}]", unit,
                         getattr(gains, k), f"outer loop, {what}: {doc}", 0.0, None))
    for j, axis in enumerate("xyz"):
        rows.append((f"position.v_max_{axis}", "Real", f"p.v_max[{j}]", "m/s", pg.v_max[j],
                     f"outer loop: velocity limit along NED {axis} (> 0)", 0.0, None))
    rows += [
        ("position.tilt_max", "Real", "p.tilt_max", "rad", pg.tilt_max,
         "outer loop: largest tilt of the thrust axis from the vertical, in (0, 80 deg)", 0.0, math.radians(80.0)),
        ("position.thrust_min_fraction", "Real", "p.thrust_min_fraction", "", pg.thrust_min_fraction,
         "outer loop: lower thrust limit as a fraction of the hover thrust m*g, in [0, 1)", 0.0, 1.0),
        ("position.thrust_max_fraction", "Real", "p.thrust_max_fraction", "", pg.thrust_max_fraction,
         "outer loop: upper thrust limit as a fraction of the rotors' full thrust 4*b*omega_max^2, in (0, 1]",
         0.0, 1.0),
        ("position.integral_limit", "Real", "p.integral_limit", "m.s", pg.integral_limit,
         "outer loop: bound of each axis' error integral (>= 0)", 0.0, None),
    ]
    for k in range(1, 7):
        role = ("roll", "roll", "pitch", "pitch", "yaw", "yaw")[k - 1]
        kind = "angle error" if k % 2 else "rate error"
        rows.append((f"attitude.alpha{k}", "Real", f"p.alpha[{k - 1}]", "1/s", getattr(ag, f"alpha{k}"),
                     f"backstepping inner loop: decay rate of the {role} {kind} (> 0)", 0.0, None))
    rows.append(("attitude.gyro_compensation", "Boolean", "p.gyro_compensation", "", 1,
                 ("backstepping inner loop: compensate the rotors' gyroscopic torque with the residual "
                 "speed of the last commanded rotor speeds"), None, None))
    nominal = (
        ("m", "kg", "mass"),
        ("Ixx", "kg.m2", "roll principal inertia about body x (FRD)"),
        ("Iyy", "kg.m2", "pitch principal inertia about body y (FRD)"),
        ("Izz", "kg.m2", "yaw principal inertia about body z (FRD)"),
        ("l", "m", "arm length, centre of mass to rotor axis"),
        ("b", "N.s2", "thrust factor, T = b*Omega^2"),
        ("d", "N.m.s2", "rotor drag-torque factor, Q = d*Omega^2"),
        ("Jr", "kg.m2", "rotor inertia about its axis"),
        ("g", "m/s2", "gravitational acceleration, +z NED"),
        ("omega_max", "rad/s", "rotor speed limit (the mixer's commands stay in [0, omega_max])"),
    )
    for name, unit, doc in nominal:
        rows.append((name, "Real", f"p.{name}", unit, getattr(nom, name),
                     f"controller's nominal vehicle: {doc}", 0.0, None))
    systems = shipped_systems()
    n = systems[0].model.n_mf
    rows += [
        ("outer_divisor", "Integer", "p.outer_divisor", "", 1,
         ("run the outer (position) loop every this many steps, with step outer_divisor*h, holding its "
         "thrust and attitude reference in between (>= 1)"), 1, None),
        ("inner", "Integer", "p.inner", "", 1,
         ("inner (attitude) loop: 0 = backstepping (Bouabdallah & Siegwart), 1 = ANFIS (the three trained "
         "systems anfis.*)"), 0, 1),
        ("anfis.n_mf", "Integer", "p.n_mf", "", n,
         (f"generalised-bell MFs per input of every ANFIS system: fixed at {n} by this FMU's variable table "
         "(the shipped systems')"), n, n),
    ]
    for c, ch in enumerate(CHANNELS):
        model = systems[c].model
        e_unit, de_unit, out_unit, p_unit, q_unit, out_doc = _CHANNEL_UNITS[ch]
        e_doc, de_doc = _ERRORS[ch]
        for i, (unit, doc) in enumerate(((e_unit, e_doc), (de_unit, de_doc))):
            for j in range(n):
                a, b, cc = (float(v) for v in model.premise[i, j])
                base = f"anfis.{ch}.mf{i + 1}[{j + 1}]"
                what = f"ANFIS {ch}: MF {j + 1} of input {i + 1} ({doc})"
                rows.append((f"{base}.a", "Real", f"p.premise[{c}][{i}][{j}][0]", unit, a, f"{what}: width a (> 0)",
                             0.0, None))
                rows.append((f"{base}.b", "Real", f"p.premise[{c}][{i}][{j}][1]", "", b, f"{what}: slope b (> 0)",
                             0.0, None))
                rows.append((f"{base}.c", "Real", f"p.premise[{c}][{i}][{j}][2]", unit, cc, f"{what}: centre c",
                             None, None))
        for i in range(n):
            for j in range(n):
                pv, qv, rv = (float(v) for v in model.consequent[i * n + j])
                base = f"anfis.{ch}.rule[{i + 1},{j + 1}]"
                what = (f"ANFIS {ch}: rule (MF {i + 1} of input 1, MF {j + 1} of input 2), output {out_doc} "
                        "f = p*x1 + q*x2 + r")
                rows.append((f"{base}.p", "Real", f"p.consequent[{c}][{i}][{j}][0]", p_unit, pv, f"{what}: p",
                             None, None))
                rows.append((f"{base}.q", "Real", f"p.consequent[{c}][{i}][{j}][1]", q_unit, qv, f"{what}: q",
                             None, None))
                rows.append((f"{base}.r", "Real", f"p.consequent[{c}][{i}][{j}][2]", out_unit, rv, f"{what}: r",
                             None, None))
    return [
        Variable(name, _PARAM + k, typ, "parameter", member, unit, desc, start, lo, hi)
        for k, (name, typ, member, unit, start, desc, lo, hi) in enumerate(rows)
    ]


#: the plant state the controller reads: (name, unit, description); index k is s[k + 1]
STATE_INPUTS: tuple[tuple[str, str, str], ...] = (
    ("x", "m", "measured north position (NED)"),
    ("y", "m", "measured east position (NED)"),
    ("z", "m", "measured down position (NED)"),
    ("vx", "m/s", "measured north velocity (NED)"),
    ("vy", "m/s", "measured east velocity (NED)"),
    ("vz", "m/s", "measured down velocity (NED)"),
    ("phi", "rad", "measured roll (ZYX Euler)"),
    ("theta", "rad", "measured pitch (ZYX Euler)"),
    ("psi", "rad", "measured yaw (ZYX Euler)"),
    ("p", "rad/s", "measured roll rate (body FRD)"),
    ("q", "rad/s", "measured pitch rate (body FRD)"),
    ("r", "rad/s", "measured yaw rate (body FRD)"),
)

#: the reference the controller tracks, in PositionReference.values() order
REFERENCE_INPUTS: tuple[tuple[str, str, str], ...] = (
    ("x_ref", "m", "reference north position (NED)"),
    ("y_ref", "m", "reference east position (NED)"),
    ("z_ref", "m", "reference down position (NED)"),
    ("vx_ref", "m/s", "reference north velocity (NED), feed-forward"),
    ("vy_ref", "m/s", "reference east velocity (NED), feed-forward"),
    ("vz_ref", "m/s", "reference down velocity (NED), feed-forward"),
    ("ax_ref", "m/s2", "reference north acceleration (NED), feed-forward"),
    ("ay_ref", "m/s2", "reference east acceleration (NED), feed-forward"),
    ("az_ref", "m/s2", "reference down acceleration (NED), feed-forward"),
    ("psi_ref", "rad", "reference yaw (ZYX Euler)"),
    ("dpsi_ref", "rad/s", "reference yaw rate"),
)

#: the outputs in Cascade.step_floats order: (name, unit, description)
OUTPUT_ROWS: tuple[tuple[str, str, str], ...] = (
    ("phi_d", "rad", "desired roll the inner loop tracked in this step (outer loop's output)"),
    ("theta_d", "rad", "desired pitch the inner loop tracked in this step (outer loop's output)"),
    ("psi_d", "rad", "desired yaw the inner loop tracked in this step (the reference's, held with the outer loop)"),
    ("U1", "N", "requested total thrust (before the mixer's saturation)"),
    ("U2", "N", "requested roll control, tau_x = l*U2 (before the mixer's saturation)"),
    ("U3", "N", "requested pitch control, tau_y = l*U3 (before the mixer's saturation)"),
    ("U4", "N.m", "requested yaw torque (before the mixer's saturation)"),
    ("omega_cmd_1", "rad/s", "speed command of rotor 1 (front, CW), in [0, omega_max]"),
    ("omega_cmd_2", "rad/s", "speed command of rotor 2 (right, CCW), in [0, omega_max]"),
    ("omega_cmd_3", "rad/s", "speed command of rotor 3 (rear, CW), in [0, omega_max]"),
    ("omega_cmd_4", "rad/s", "speed command of rotor 4 (left, CCW), in [0, omega_max]"),
)


def _inputs() -> list[Variable]:
    out = [Variable(name, _INPUT + k, "Real", "input", f"u.s[{k + 1}]", unit, desc, 0.0)
           for k, (name, unit, desc) in enumerate(STATE_INPUTS)]
    out += [Variable(name, _INPUT + 100 + k, "Real", "input", f"u.ref[{k}]", unit, desc, 0.0)
            for k, (name, unit, desc) in enumerate(REFERENCE_INPUTS)]
    return out


def _outputs() -> list[Variable]:
    order = [7, 8, 9, 10, 3, 4, 5, 6, 0, 1, 2]  # rotor commands first, then controls, then attitude
    return [Variable(OUTPUT_ROWS[k][0], _OUTPUT + i, "Real", "output", f"y.v[{k}]", OUTPUT_ROWS[k][1],
                     OUTPUT_ROWS[k][2]) for i, k in enumerate(order)]


#: every variable of the FMU, in modelDescription order
VARIABLES: tuple[Variable, ...] = tuple(_params() + _inputs() + _outputs())
#: parameter name -> Variable
PARAMETERS: dict[str, Variable] = {v.name: v for v in VARIABLES if v.causality == "parameter"}
#: input names: the plant state (as the plant FMU's outputs), then the reference
INPUTS: tuple[str, ...] = tuple(v.name for v in VARIABLES if v.causality == "input")
#: output names in their declared order
OUTPUTS: tuple[str, ...] = tuple(v.name for v in VARIABLES if v.causality == "output")
#: MFs per input the table holds
N_MF: int = PARAMETERS["anfis.n_mf"].start  # type: ignore[assignment]
