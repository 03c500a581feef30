"""Cost of one vehicle's control step in the controller process, piece by piece.

Prints, for this machine, in µs per call (wall clock, ``time.perf_counter``, best of several
repeats of many calls on a state that is flying: tilted, turning, off its reference):

1. ``Cascade.step`` (outer loop + inner loop + mixer, with its checks and output objects) for
   each inner loop (``anfis``, ``backstepping``), and the team's hot path
   ``Cascade.step_values`` (the same numbers as plain floats, no output objects);
2. the rest of a vehicle's step in the controller process: decoding its
   ``HIL_STATE_QUATERNION`` into a ``VehicleState``, the control CSV row (``ControlLog.write``
   and the hot path's ``write_values``), and the ``HIL_ACTUATOR_CONTROLS`` answer (normalise,
   encode, one ``send`` on a local socket pair whose peer is drained every 64 answers;
   ``send_controls`` and the hot path's ``send_rotor_speeds``).

Run: ``python bench/cascade.py [--calls N]``. Figures are printed, never asserted.
"""

from __future__ import annotations

import argparse
import math
import socket
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _best(fn, calls: int, repeats: int) -> float:
    """Best wall time of ``calls`` calls of ``fn`` over ``repeats`` repeats, per call [µs]."""
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, time.perf_counter() - t)
    return 1e6 * best / calls


def _state_and_ref():
    from quadcosim.controller.laws.types import PositionReference, VehicleState

    state = VehicleState(
        12.3,
        np.array((10.2, -4.9, -9.7)),
        np.array((1.4, 0.2, -0.1)),
        np.array((0.05, -0.08, 0.1)),
        np.array((0.2, -0.1, 0.05)),
    )
    ref = PositionReference(np.array((11.0, -5.0, -10.0)), np.array((1.5, 0.0, 0.0)), np.zeros(3), 0.0, 0.0)
    return state, ref


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--calls", type=int, default=20_000, help="calls per repeat (default 20000)")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    from quadcosim.core.link import framing, messages
    from quadcosim.controller.autopilot.hil_client import HilClient, controls_from_omega, state_from_payload
    from quadcosim.controller.autopilot.cascades import build_cascade
    from quadcosim.controller.autopilot.control_log import ControlLog
    from quadcosim.core.geo import Home

    n, r = args.calls, args.repeats
    state, ref = _state_and_ref()
    dt = 0.004
    print(f"# bench/cascade.py — {time.strftime('%Y-%m-%d %H:%M')} — µs per call, best of {r} × {n} calls")
    from quadcosim.controller.laws.cascade import Cascade
    from quadcosim.controller.laws.native import CompiledCascade

    s_floats, r_floats = state.values(), ref.values()
    for inner in ("anfis", "backstepping"):
        c = build_cascade("icra2005", inner)
        py = build_cascade("icra2005", inner)
        py.__class__ = Cascade  # the Python reference of the same laws (its state is its own)
        t_step = _best(lambda c=py: c.step(state, ref, dt), n, r)
        t_fast = _best(lambda c=py: c.step_floats(s_floats, r_floats, dt), n, r)
        line = f"Cascade.step, {inner:<12} {t_step:6.1f} us   Cascade.step_floats (team hot path) {t_fast:6.1f} us"
        if isinstance(c, CompiledCascade):
            t_c = _best(lambda c=c: c.step_floats(s_floats, r_floats, dt), n, r)
            t_o = _best(lambda c=c: c.step(state, ref, dt), n, r)
            line += f"   compiled: step_floats {t_c:6.2f} us, step {t_o:6.1f} us"
        print(line)

    home = Home()
    enc = framing.Encoder(1, 200)
    sample = messages.StateSample(
        time_usec=12_300_000, quaternion=np.array((0.99, 0.02, -0.04, 0.05)) / np.linalg.norm((0.99, 0.02, -0.04, 0.05)),
        rates=np.array((0.2, -0.1, 0.05)), position=np.array((10.2, -4.9, -9.7)), velocity=np.array((1.4, 0.2, -0.1)),
        accel=np.array((0.0, 0.0, -9.81)), ind_airspeed=1.4, true_airspeed=1.4,
    )  # fmt: skip
    frame = messages.encode_hil_state_quaternion(enc, sample, home)
    payload = next(iter(framing.FrameParser().feed(frame))).payload
    if payload is not None:
        print(f"state_from_payload (HIL_STATE_QUATERNION -> VehicleState)   {_best(lambda: state_from_payload(payload, home), n, r):6.1f} us")

    with tempfile.TemporaryDirectory() as tmp:
        lg = ControlLog(Path(tmp) / "x.control.csv")
        pos = ref.position
        att = np.array((0.05, -0.08, 0.0))
        cmds = (5.2, 0.01, -0.02, 0.001)
        om = np.array((401.2, 399.8, 402.3, 398.1))
        box = [0]

        def write():
            box[0] += 4000
            lg.write(box[0], pos, att, cmds, om, "formation")

        vals = (0.05, -0.08, 0.0, *cmds, *om.tolist())

        def write_values():
            box[0] += 4000
            lg.write_values(box[0], 11.0, -5.0, -10.0, vals, "formation")

        print(f"ControlLog.write (one CSV row)                              {_best(write, n, r):6.1f} us"
              f"   write_values (team hot path) {_best(write_values, n, r):6.1f} us")  # fmt: skip
        lg.close()

    a, b = socket.socketpair()
    a.setblocking(False)
    client = HilClient(1, 0, name="bench")
    client.sock = a
    client.time_usec = 4000
    omega = np.array((401.2, 399.8, 402.3, 398.1))
    sent = [0]

    def answer():
        client.time_usec += 4000
        u, _ = controls_from_omega(omega, 600.0)
        client.send_controls(u)
        sent[0] += 1
        if sent[0] % 64 == 0:
            while True:
                try:
                    b.recv(1 << 16, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    break

    def answer_fast():
        client.time_usec += 4000
        client.send_rotor_speeds(401.2, 399.8, 402.3, 398.1, 600.0)
        sent[0] += 1
        if sent[0] % 64 == 0:
            while True:
                try:
                    b.recv(1 << 16, socket.MSG_DONTWAIT)
                except BlockingIOError:
                    break

    print(f"answer (normalise + encode + send on a socket pair)        {_best(answer, n, r):6.1f} us"
          f"   send_rotor_speeds (team hot path) {_best(answer_fast, n, r):6.1f} us")  # fmt: skip
    a.close()
    b.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
