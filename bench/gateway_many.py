"""In-process CPU cost of one gateway vehicle-step in lockstep, without sockets.

What one lockstep step costs the gateway per vehicle, apart from ``poll``/``recv``/``send``:
one answer received (``VehicleSim.receive``), the plant stepped (``VehicleSim.step``: telemetry
row, rotor commands, ``fmi2DoStep``), the next frames encoded and tlog'd
(``VehicleSim.sensor_frames``: HIL_SENSOR + HIL_STATE_QUATERNION, HIL_GPS at 10 Hz, HEARTBEAT at
1 Hz). With 100 vehicles in one process at 250 Hz this sum must stay under ~35 µs for the
gateway to keep up with 1× real time on one core.

The answers (hover controls, armed, stamped with each step's time) are encoded beforehand so
their cost is not counted. Telemetry CSV and tlog are on, as in a real run (the CSV text is
written at close, outside the timing). Printed: the best of ``--repeats`` runs of ``--steps``
steps, in µs per vehicle-step, total and per part (the parts are timed in a separate run,
since reading the clock between them costs time of its own).

With ``--tcp N`` it also measures the gateway over real loopback TCP: one gateway process
serving N vehicles in lockstep (telemetry CSV and tlog on), one autopilot process that sends
every vehicle's answer (constant hover controls) as soon as that vehicle's frames arrive.
The gateway's ``spin_wait`` is 0 by default here, so that waiting for the autopilot costs no
CPU and what is counted is the gateway's work. Printed: the gateway process's CPU time (user + system, from ``/proc``, read from the moment
every vehicle is connected to the moment the last frames of the end time arrive, so start-up
and the CSV writing at exit are left out) per vehicle-step, and the team's steps/s.

Run: ``python bench/gateway_many.py [--steps N] [--repeats R] [--tcp VEHICLES --tcp-steps N]``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import select
import socket
import tempfile
import time
from pathlib import Path

from quadcosim.core.link import framing, messages
from quadcosim.fmu.build import ensure_fmu
from quadcosim.gateway.config import config_from_mapping
from quadcosim.gateway.vehicle import VehicleSim


def _sim(out: Path, fmu: Path) -> VehicleSim:
    vehicle = {"instance": 0, "name": "v0", "initial": {"position": [0.0, 0.0, -5.0]},
               "telemetry": str(out / "telemetry.csv"), "tlog": str(out / "link.tlog")}  # fmt: skip
    cfg = config_from_mapping({"gateway": {"end_time": 1e6}, "vehicle": [vehicle]})
    return VehicleSim(cfg.vehicles[0], cfg, fmu)


def _answers(sim: VehicleSim, steps: int) -> list[bytes]:
    """The autopilot's answer to each step's frames (hover controls), encoded beforehand."""
    enc = framing.Encoder(sim.sysid, messages.AUTOPILOT_COMPONENT_ID)
    u = sim.hover_omega / sim.omega_max
    return [messages.encode_hil_actuator_controls(enc, k * sim.dt_usec, [u, u, u, u]) for k in range(steps)]


def run_once(fmu: Path, steps: int) -> float:
    """Mean µs per vehicle-step of receive + step + sensor_frames over ``steps`` steps."""
    with tempfile.TemporaryDirectory() as tmp:
        sim = _sim(Path(tmp), fmu)
        answers = _answers(sim, steps)
        sim.sensor_frames()
        receive, step, frames = sim.receive, sim.step, sim.sensor_frames
        clock = time.monotonic
        t0 = time.perf_counter()
        for data in answers:
            receive(data, clock())  # the server reads the clock once per event, too
            step()
            frames()
        elapsed = time.perf_counter() - t0
        assert sim.counters["steps"] == steps and sim.counters["actuator_accepted"] == steps
        sim.close()
    return elapsed / steps * 1e6


def run_parts(fmu: Path, steps: int) -> dict[str, float]:
    """Mean µs per vehicle-step of each part (clock read between parts; its cost is included)."""
    with tempfile.TemporaryDirectory() as tmp:
        sim = _sim(Path(tmp), fmu)
        answers = _answers(sim, steps)
        sim.sensor_frames()
        pc = time.perf_counter
        parts = {"receive": 0.0, "step": 0.0, "sensor_frames": 0.0}
        for data in answers:
            t0 = pc()
            sim.receive(data, t0)
            t1 = pc()
            sim.step()
            t2 = pc()
            sim.sensor_frames()
            t3 = pc()
            parts["receive"] += t1 - t0
            parts["step"] += t2 - t1
            parts["sensor_frames"] += t3 - t2
        sim.close()
    return {k: v / steps * 1e6 for k, v in parts.items()}


def _cpu_seconds(pid: int) -> tuple[float, float]:
    """User and system CPU time of process ``pid`` so far [s] (Linux ``/proc``)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return int(fields[11]) / tick, int(fields[12]) / tick


def _serve(cfg, fmu: Path) -> None:  # noqa: ANN001
    from quadcosim.gateway.server import serve

    serve(cfg, fmu)


def run_tcp(fmu: Path, n_vehicles: int, steps: int, out: Path, spin_wait: float = 0.0) -> tuple[float, float, float]:
    """Gateway CPU per vehicle-step [µs] (user, system) and team steps/s of one lockstep run over loopback TCP."""
    from quadcosim.core.ports import free_offset

    offset = free_offset(n_vehicles)
    vehicles = [{"instance": i, "initial": {"position": [0.0, 3.0 * i, -5.0]},
                 "telemetry": str(out / f"{i}.csv"), "tlog": str(out / f"{i}.tlog")} for i in range(n_vehicles)]  # fmt: skip
    g = {"port_offset": offset, "end_time": steps * 0.004, "spin_wait": spin_wait}
    cfg = config_from_mapping({"gateway": g, "vehicle": vehicles})
    proc = mp.Process(target=_serve, args=(cfg, fmu))
    proc.start()
    links = {}
    for v in cfg.vehicles:
        for _ in range(3000):
            if not proc.is_alive():
                raise RuntimeError("the gateway process ended before it listened (see its error above)")
            try:
                s = socket.create_connection(("127.0.0.1", v.port(offset)))
                break
            except OSError:
                time.sleep(0.01)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        parser = framing.FrameParser(accept_sysid=v.sysid, accept_msgids=(messages.MSG_HIL_STATE_QUATERNION,))
        links[s.fileno()] = (s, parser, framing.Encoder(v.sysid, messages.AUTOPILOT_COMPONENT_ID))
    u = [0.35] * 4  # near hover; the flight itself does not matter here
    t_of = messages.LAYOUTS[messages.MSG_HIL_STATE_QUATERNION].unpack_from
    end_us = steps * 4000
    poller = select.epoll()
    for fd in links:
        poller.register(fd, select.EPOLLIN)
    finished = 0
    cpu0 = wall0 = None
    cpu1, wall1 = (0.0, 0.0), 0.0
    while finished < n_vehicles:
        for fd, _ in poller.poll(5.0):
            s, parser, enc = links[fd]
            data = s.recv(65536)
            if not data:
                poller.unregister(fd)
                continue
            for f in parser.feed(data):
                t_us = t_of(f.payload)[0]
                if t_us == 0 and cpu0 is None:
                    cpu0, wall0 = _cpu_seconds(proc.pid), time.perf_counter()
                if t_us >= end_us:
                    finished += 1
                    if finished == n_vehicles:
                        cpu1, wall1 = _cpu_seconds(proc.pid), time.perf_counter()
                    continue
                s.sendall(messages.encode_hil_actuator_controls(enc, t_us, u))
    for s, _, _ in links.values():
        s.close()
    proc.join()
    # cpu0 is read at the first frames of one vehicle: the others' first frames are in it
    per = 1e6 / (n_vehicles * steps)
    return (cpu1[0] - cpu0[0]) * per, (cpu1[1] - cpu0[1]) * per, steps / (wall1 - wall0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--tcp", type=int, default=0, metavar="VEHICLES", help="also run VEHICLES vehicles over loopback TCP")
    ap.add_argument("--tcp-steps", type=int, default=2000)
    ap.add_argument("--spin-wait", type=float, default=0.0, help="the gateway's spin_wait [s] (default 0: the CPU counted is work, not spinning)")
    args = ap.parse_args()
    fmu = ensure_fmu()
    runs = [run_once(fmu, args.steps) for _ in range(args.repeats)]
    parts = run_parts(fmu, args.steps)
    print(f"gateway vehicle-step, in process (receive + step + sensor_frames, telemetry + tlog on), {args.steps} steps:")
    print(f"  best of {args.repeats}: {min(runs):.2f} µs/step (all runs: {', '.join(f'{r:.2f}' for r in runs)})")
    print("  parts (one run, clock read between parts): " + ", ".join(f"{k} {v:.2f} µs" for k, v in parts.items()))
    if args.tcp:
        with tempfile.TemporaryDirectory() as tmp:
            user, system, rate = run_tcp(fmu, args.tcp, args.tcp_steps, Path(tmp), args.spin_wait)
        print(f"{args.tcp} vehicles in one gateway process over loopback TCP, lockstep, {args.tcp_steps} steps, telemetry + tlog on, "
              f"spin_wait {args.spin_wait:g} s:")
        print(f"  gateway CPU {user + system:.1f} µs per vehicle-step (user {user:.1f} + system {system:.1f}); team {rate:,.0f} steps/s = {rate * 0.004:.2f}x real time at 250 Hz")


if __name__ == "__main__":
    main()
