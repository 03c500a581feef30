"""Lockstep throughput of the gateway over real loopback TCP, and where the time goes.

Prints (all measured here, now, on this machine):

1. the loopback TCP round-trip floor: two processes ping-ponging 100 bytes, blocking;
2. lockstep steps/s of one vehicle, gateway in this process, an autopilot that answers at
   once (the fast HIL codec, constant hover controls) in another process;
3. the share of the gateway's time in fmpy (plant step), in MAVLink encode/decode (sensor
   frames built, answers parsed) and in sockets (poll/recv/send), from a second, instrumented run;
4. three vehicles: one gateway process serving all three vs one process per vehicle, the
   autopilot of all three in one process (as the controller is), total steps/s;
5. scenario 1 as the runner configures it (3 vehicles, one gateway process, lockstep), with
   telemetry CSV and tlog on (as a real run has them) and off: an autopilot process gathers
   the three frame sets, "computes" for a fixed time (busy wait, like the controller's
   cascades), then sends the three answers; printed is its wait per team step (last answer
   sent → all three next frame sets in), i.e. what the gateway costs the controller.

Run: ``python bench/gateway.py [--steps N]``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import select
import socket
import statistics
import sys
import time
from quadcosim.gateway.config import replace
from pathlib import Path

from quadcosim.core.link import framing, messages

from quadcosim.core import waiting
from quadcosim.fmu.build import ensure_fmu
from quadcosim.gateway.config import config_from_mapping
from quadcosim.core.ports import free_offset


def _pong(port: int, n: int) -> None:
    srv = socket.create_server(("127.0.0.1", port))
    conn, _ = srv.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    for _ in range(n):
        data = conn.recv(4096)
        if not data:
            break
        conn.sendall(data)
    conn.close()
    srv.close()


def round_trip_floor(n: int = 20000) -> float:
    """Median-of-5 mean loopback TCP round trip between two blocking processes [µs]."""
    port = free_offset(1) + 4560
    p = mp.Process(target=_pong, args=(port, 5 * n))
    p.start()
    for _ in range(200):
        try:
            c = socket.create_connection(("127.0.0.1", port))
            break
        except OSError:
            time.sleep(0.01)
    c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    msg = b"x" * 100
    runs = []
    for _ in range(5):
        t = time.perf_counter()
        for _ in range(n):
            c.sendall(msg)
            c.recv(4096)
        runs.append((time.perf_counter() - t) / n * 1e6)
    c.close()
    p.join()
    return statistics.median(runs)


def _connect_links(ports: list[int], sysids: list[int]) -> list[tuple[socket.socket, framing.FrameParser, framing.Encoder]]:
    """Connect an autopilot link to each gateway port (retrying until it listens): socket, parser, encoder."""
    links = []
    for port, sysid in zip(ports, sysids):
        for _ in range(3000):  # the gateway process starts (loads the FMU) within 30 s
            try:
                s = socket.create_connection(("127.0.0.1", port))
                break
            except OSError:
                time.sleep(0.01)
        else:
            raise RuntimeError(f"no gateway listens on port {port} after 30 s")
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        parser = framing.FrameParser(accept_sysid=sysid, accept_msgids=(messages.MSG_HIL_STATE_QUATERNION,))
        links.append((s, parser, framing.Encoder(sysid, messages.AUTOPILOT_COMPONENT_ID)))
    return links


def _autopilot(ports: list[int], sysids: list[int], omega_frac: float) -> None:
    """Answer every HIL_STATE_QUATERNION at once with a constant command, on every link, until all close."""
    socks, parsers, encs = {}, {}, {}
    for s, parser, enc in _connect_links(ports, sysids):
        socks[s.fileno()], parsers[s.fileno()], encs[s.fileno()] = s, parser, enc
    poller = select.poll()
    for fd in socks:
        poller.register(fd, select.POLLIN)
    controls = [omega_frac] * 4
    unpack_time = messages.LAYOUTS[messages.MSG_HIL_STATE_QUATERNION].unpack_from
    while socks:
        for fd, _ in waiting.poll(poller, 1000):
            s = socks[fd]
            try:
                data = s.recv(65536)
            except ConnectionResetError:  # the gateway closed at its end time with our last answer unread
                data = b""
            if not data:
                poller.unregister(fd)
                socks.pop(fd).close()
                continue
            for f in parsers[fd].feed(data):
                s.sendall(messages.encode_hil_actuator_controls(encs[fd], unpack_time(f.payload)[0], controls))


def _config(n_vehicles: int, steps: int, offset: int, first: int = 0, out: str | None = None):
    vehicles = [{"instance": first + i, "initial": {"position": [0.0, 3.0 * i, -5.0]}} for i in range(n_vehicles)]
    if out is not None:
        for v in vehicles:
            v["telemetry"] = f"{out}/{v['instance']}.csv"
            v["tlog"] = f"{out}/{v['instance']}.tlog"
    return config_from_mapping({"gateway": {"port_offset": offset, "end_time": steps * 0.004}, "vehicle": vehicles})


def _serve(cfg, fmu) -> None:
    from quadcosim.gateway.server import serve

    serve(cfg, fmu)


class _Timer:
    """Accumulates wall time of wrapped callables by category."""

    def __init__(self) -> None:
        self.total: dict[str, float] = {}

    def wrap(self, category: str, fn):
        pc = time.perf_counter
        total = self.total
        total.setdefault(category, 0.0)

        def timed(*a, **k):
            t = pc()
            try:
                return fn(*a, **k)
            finally:
                total[category] += pc() - t

        return timed


def one_vehicle(fmu, steps: int, instrument: bool, out: str | None = None) -> tuple[float, dict[str, float]]:
    """Steps/s of one vehicle in this process; with ``instrument``, time by category [s];
    with ``out``, telemetry CSV and tlog written there."""
    from quadcosim.gateway import native
    from quadcosim.gateway import server as srv
    from quadcosim.gateway import vehicle as veh

    offset = free_offset(1)
    cfg = _config(1, steps, offset, out=out)
    hover = (0.53 * 9.81 / (4 * 3.13e-5)) ** 0.5 / 600.0
    ap = mp.Process(target=_autopilot, args=([4560 + offset], [1], hover))
    timer = _Timer()
    saved = []
    compiled = native.NATIVE
    if instrument:
        # the shares are those of the Python reference's step (the compiled one is one C call per event)
        native.NATIVE = False
        targets = [
            (veh.Plant, "step", "fmpy (plant step)"),
            (veh.VehicleSim, "sensor_frames", "MAVLink encode (+ sensor models)"),
            (veh.VehicleSim, "receive", "MAVLink decode"),
            (srv._Server, "_send", "sockets (send)"),
        ]
        for cls, name, cat in targets:
            saved.append((cls, name, getattr(cls, name)))
            setattr(cls, name, timer.wrap(cat, getattr(cls, name)))
        # recv and poll are C methods of socket/poll objects: time them through the loop's callers
        orig_read = srv._Server._read
        saved.append((srv._Server, "_read", orig_read))
        orig_receive = veh.VehicleSim.receive

        def read(self, link, now):
            t = time.perf_counter()
            ok = orig_read(self, link, now)
            timer.total["sockets (recv)"] = timer.total.get("sockets (recv)", 0.0) + time.perf_counter() - t
            return ok

        srv._Server._read = read
        orig_poll = select.poll

        class _TimedPoll:
            def __init__(self):
                self.p = orig_poll()

            def register(self, *a):
                return self.p.register(*a)

            def unregister(self, *a):
                return self.p.unregister(*a)

            def modify(self, *a):
                return self.p.modify(*a)

            def poll(self, *a):
                t = time.perf_counter()
                r = self.p.poll(*a)
                timer.total["sockets (poll: waiting for the autopilot)"] = (
                    timer.total.get("sockets (poll: waiting for the autopilot)", 0.0) + time.perf_counter() - t
                )
                return r

        srv.select.poll = _TimedPoll
        _ = orig_receive
    try:
        ap.start()
        t0 = time.perf_counter()
        from quadcosim.gateway.server import serve

        summary = serve(cfg, fmu)
        wall = time.perf_counter() - t0
    finally:
        for cls, name, fn in saved:
            setattr(cls, name, fn)
        native.NATIVE = compiled
        if instrument:
            srv.select.poll = orig_poll
        ap.join()
    n = summary["vehicles"][0]["counters"]["steps"]
    if instrument:
        # recv includes decode; report them apart
        timer.total["sockets (recv)"] = timer.total.get("sockets (recv)", 0.0) - timer.total.get("MAVLink decode", 0.0)
        timer.total["total wall"] = wall
    return n / wall, timer.total


def three_vehicles(fmu, steps: int, one_process: bool) -> float:
    """Total steps/s of three vehicles, one autopilot process for all."""
    offset = free_offset(3)
    hover = (0.53 * 9.81 / (4 * 3.13e-5)) ** 0.5 / 600.0
    cfg = _config(3, steps, offset)
    if one_process:
        gws = [mp.Process(target=_serve, args=(cfg, fmu))]
    else:
        gws = [mp.Process(target=_serve, args=(replace(cfg, vehicles=(v,)), fmu)) for v in cfg.vehicles]
    t0 = time.perf_counter()
    for g in gws:
        g.start()
    time.sleep(0.3)  # let every gateway listen (the autopilot retries anyway)
    t1 = time.perf_counter()
    ap = mp.Process(target=_autopilot, args=([4560 + offset + i for i in range(3)], [1, 2, 3], hover))
    ap.start()
    ap.join()
    wall = time.perf_counter() - t1
    for g in gws:
        g.join()
    _ = t0
    return 3 * steps / wall


def _team_autopilot(ports: list[int], sysids: list[int], compute_s: float, omega_frac: float, result) -> None:
    """Gather every vehicle's frame set, busy-wait ``compute_s``, answer all; report the waits."""
    socks, parsers, encs = (list(x) for x in zip(*_connect_links(ports, sysids)))
    index = {s.fileno(): k for k, s in enumerate(socks)}
    poller = select.poll()
    for s in socks:
        poller.register(s.fileno(), select.POLLIN)
    unpack_time = messages.LAYOUTS[messages.MSG_HIL_STATE_QUATERNION].unpack_from
    controls = [omega_frac] * 4
    pc = time.perf_counter
    waits, steps, sent_at = 0.0, 0, None
    stamps: list[int | None] = [None] * len(socks)
    alive = len(socks)
    while alive:
        for fd, _ in waiting.poll(poller, 1000):
            k = index[fd]
            try:
                data = socks[k].recv(65536)
            except ConnectionResetError:
                data = b""
            if not data:
                poller.unregister(fd)
                alive -= 1
                continue
            for f in parsers[k].feed(data):
                stamps[k] = unpack_time(f.payload)[0]
        if alive and all(t is not None for t in stamps):
            if sent_at is not None:
                waits += pc() - sent_at
                steps += 1
            end = pc() + compute_s
            while pc() < end:
                pass
            for k, s in enumerate(socks):
                s.sendall(messages.encode_hil_actuator_controls(encs[k], stamps[k], controls))
            stamps = [None] * len(socks)
            sent_at = pc()
    result.send((waits, steps))


def _serve_in(cfg, fmu, folder: str, result) -> None:
    """Serve in ``folder``; send back the process's CPU time [s] from ready to the end (files closed)."""
    import os

    from quadcosim.gateway.server import serve

    os.chdir(folder)
    ready = []
    summary = serve(cfg, fmu, on_ready=lambda info: ready.append(time.process_time()))
    result.send((time.process_time() - ready[0], summary["vehicles"][0]["counters"]["steps"]))


def team_wait(fmu, steps: int, telemetry: bool, compute_us: float) -> tuple[float, float]:
    """Scenario 1's gateway config (one process, 3 vehicles): the autopilot's wait per team step
    [µs] and the gateway process's CPU time (user + system) per team step [µs]."""
    import tempfile

    from quadcosim.flight.runner import gateway_configs
    from quadcosim.core.schema.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[1] / "scenarios" / "paper_scenario1.toml")
    offset = free_offset(len(sc.vehicles))
    from quadcosim.core.schema import replace

    (cfg,) = gateway_configs(sc, offset, fmu=Path(fmu))
    cfg = replace(cfg, end_time=steps * sc.dt, ready_file=None, summary_file=None,
                  vehicles=cfg.vehicles if telemetry else tuple(replace(v, telemetry=None, tlog=None) for v in cfg.vehicles))
    hover = (0.53 * 9.81 / (4 * 3.13e-5)) ** 0.5 / 600.0
    with tempfile.TemporaryDirectory() as folder:
        gw_mine, gw_theirs = mp.Pipe()
        gw = mp.Process(target=_serve_in, args=(cfg, fmu, folder, gw_theirs))
        gw.start()
        mine, theirs = mp.Pipe()
        ports = [v.port(offset) for v in cfg.vehicles]
        _team_autopilot(ports, [v.sysid for v in cfg.vehicles], compute_us * 1e-6, hover, theirs)
        waits, n = mine.recv()
        cpu, gw_steps = gw_mine.recv()
        gw.join()
    return 1e6 * waits / max(1, n), 1e6 * cpu / max(1, gw_steps)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=10000, help="lockstep steps per run (default 10000 = 40 s sim)")
    args = ap.parse_args(argv)
    mp.set_start_method("fork")
    fmu = ensure_fmu()
    print(f"machine: {mp.cpu_count()} cores; python {sys.version.split()[0]}")
    rtt = round_trip_floor()
    print(f"loopback TCP round trip, two blocking processes, 100 B: {rtt:.1f} µs  -> floor {1e6 / rtt:,.0f} round trips/s")
    rates = [one_vehicle(fmu, args.steps, False)[0] for _ in range(3)]
    best = max(rates)
    print(
        f"lockstep, 1 vehicle, autopilot answering at once in another process: {best:,.0f} steps/s "
        f"(best of 3 runs of {args.steps} steps: {', '.join(f'{r:,.0f}' for r in rates)}); "
        f"{best * 0.004:.1f}x real time at 250 Hz; target 7,500; "
        f"{1e6 / best:.1f} µs per step vs {rtt:.1f} µs round-trip floor"
    )
    import tempfile

    with tempfile.TemporaryDirectory() as out:
        rates_on = [one_vehicle(fmu, args.steps, False, out)[0] for _ in range(3)]
    best_on = max(rates_on)
    print(f"  the same with telemetry CSV and tlog on: {best_on:,.0f} steps/s (best of 3: {', '.join(f'{r:,.0f}' for r in rates_on)}); "
          f"{1e6 / best_on:.1f} µs per step")
    _, shares = one_vehicle(fmu, args.steps, True)
    wall = shares.pop("total wall")
    print(f"where the Python reference gateway's time goes (instrumented run, {wall:.2f} s wall, {args.steps} steps; instrumentation adds overhead; the compiled step is one C call):")
    accounted = 0.0
    for k, v in sorted(shares.items(), key=lambda kv: -kv[1]):
        accounted += v
        print(f"  {k:45s} {100 * v / wall:5.1f} %  {v / args.steps * 1e6:6.1f} µs/step")
    print(f"  {'loop, checks, telemetry off, the rest':45s} {100 * (wall - accounted) / wall:5.1f} %  {(wall - accounted) / args.steps * 1e6:6.1f} µs/step")
    one = three_vehicles(fmu, args.steps // 2, True)
    many = three_vehicles(fmu, args.steps // 2, False)
    print(f"3 vehicles, one gateway process: {one:,.0f} steps/s total; one process per vehicle: {many:,.0f} steps/s total")
    print(f"faster: {'one process for all vehicles' if one >= many else 'one process per vehicle'}")
    team_steps = min(args.steps, 5000)
    print(f"scenario 1 gateway (runner's config: 3 vehicles, one process), autopilot gathering all frame sets, "
          f"then answering all; its wait per team step, median of 3 runs of {team_steps} steps:")
    for compute_us in (0.0, 400.0):
        for telemetry in (True, False):
            runs = [team_wait(fmu, team_steps, telemetry, compute_us) for _ in range(3)]
            w = sorted(r[0] for r in runs)
            cpu = sorted(r[1] for r in runs)
            print(f"  autopilot compute {compute_us:3.0f} µs, telemetry CSV + tlog {'on ' if telemetry else 'off'}: "
                  f"wait {w[1]:6.1f} µs per team step (runs: {', '.join(f'{x:.0f}' for x in w)}); "
                  f"gateway CPU {cpu[1]:6.1f} µs per team step (runs: {', '.join(f'{x:.0f}' for x in cpu)})")
    print(f"  (wait floor: one loopback round trip, {rtt:.1f} µs here, plus the gateway's work for 3 vehicles; "
          "gateway CPU = user + system time of its process from ready to exit, files closed, over the team steps; "
          "it includes the kernel's loopback work in send)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
