"""Benchmark of whole runs: real-time factor of scenario 1 and its scaling with team size.

Prints, for this machine:

1. scenario 1 (3 vehicles, lockstep, full cascade, ANFIS and backstepping inner loops, 60 s):
   real-time factor = simulated time / wall time of the flight (from the controller's first
   exchange to its last answer, as ``timing.json`` gives it), and apart the seconds spent
   before and after it in the controller process (start-up, connecting, writing its files)
   and by the whole command (including the gateway's start and the results folder);
   the controller's per-step cost split into waiting for frames (and the part of it spent
   reading them), planner, cascades and answers; with one gateway process for all vehicles
   and with one per vehicle;
2. the same team flight with 3, 10, 30 and 100 vehicles in a triangle formation (shorter
   flights for the larger teams): real-time factor and per-step cost;
3. memory: peak resident set size of every process of a run, summed, per vehicle;
4. the same flight length (and number of vehicles) simulated by RotorPy (``pip install
   rotorpy``, optional) with its own SE3 controller at the same 250 Hz, as a ratio.

Targets (issue 5): scenario 1 ≥ 25× real time; 100 vehicles ≥ 1×; ≤ 50 MB per vehicle.

Run: ``python bench/run.py [--quick]`` (``--quick``: shorter flights, no 100-vehicle team).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: flights of scenario 1 per inner loop (the median is reported)
REPEATS = 3


def _team_scenario(n: int, duration: float):
    from quadcosim.core.schema.scenario import default_triangle_offsets, load_scenario, parse_scenario, scenario_to_dict

    base = load_scenario(ROOT / "scenarios" / "paper_scenario1.toml")
    data = scenario_to_dict(base)
    offsets = default_triangle_offsets(n - 1, 5.0)
    data["name"] = f"bench_team{n}"
    data["duration"] = duration
    data["formation"]["offsets"] = [list(o[:2]) for o in offsets]
    data["team"] = [{"name": "leader", "role": "leader", "position": [0.0, 0.0]}] + [
        {"name": f"follower{k + 1}", "role": "follower", "position": [o[0], o[1]]} for k, o in enumerate(offsets)
    ]
    return parse_scenario(data, f"team of {n}")


def _fly(sc, out: Path, **kwargs) -> dict:
    from quadcosim.flight.runner import run_scenario

    t0 = time.monotonic()
    r = run_scenario(sc, out, progress=False, write_results=False, **kwargs)
    total = time.monotonic() - t0
    t = dict(r.timing)
    t["total_s"] = total
    shutil.rmtree(r.folder, ignore_errors=True)
    return t


def _per_step(t: dict) -> dict[str, float]:
    """The controller's time per team step [µs] by part (wall clock), and its CPU time per step."""
    c = t.get("controller", {})
    steps = max(1, int(c.get("steps", 0) or 1))
    parts = ("wall", "wait", "receive", "traffic", "planner", "cascades", "io", "cpu")
    return {k: 1e6 * float(c.get(k, 0.0)) / steps for k in parts}


def _line(label: str, t: dict) -> str:
    p = _per_step(t)
    rss = sum(t.get("peak_rss_mb", {}).values())
    extra = t.get("process_wall_time_s", t["wall_time_s"]) - t["wall_time_s"]
    return (f"{label:<34} x{t['real_time_factor']:6.2f} real time  {t['wall_time_s']:6.2f} s wall for {t['sim_time_s']:g} s "
            f"(+ {extra:4.2f} s start-up and files; command {t.get('total_s', 0.0):5.2f} s)  "
            f"per step {p['wall']:7.0f} us = wait {p['wait']:5.0f} (receiving {p['receive']:4.0f}) + planner {p['planner']:5.0f} + cascades {p['cascades']:5.0f} "
            f"+ I/O {p['io']:5.0f} (+ rest {p['wall'] - p['wait'] - p['planner'] - p['cascades'] - p['io'] - p['traffic']:4.0f}); "
            f"controller CPU {p['cpu']:5.0f} us/step  "
            f"RSS {rss:6.1f} MB = {t['rss_mb_per_vehicle']:5.1f} MB/vehicle")  # fmt: skip


def _rotorpy(duration: float) -> float | None:
    """Wall seconds RotorPy takes for one vehicle flying ``duration`` s at 250 Hz, or None if absent."""
    try:
        import numpy as np
        from rotorpy.controllers.quadrotor_control import SE3Control
        from rotorpy.environments import Environment
        from rotorpy.trajectories.speed_traj import ConstantSpeed
        from rotorpy.vehicles.crazyflie_params import quad_params
        from rotorpy.vehicles.multirotor import Multirotor
        from rotorpy.world import World
    except ImportError:
        return None
    world = World.empty((-10, 200, -10, 10, -10, 30))
    traj = ConstantSpeed(np.array([0.0, 0.0, 10.0]), dist=75.0, speed=1.5, axis=0)
    x0 = {"x": np.array([0.0, 0.0, 10.0]), "v": np.zeros(3), "q": np.array([0, 0, 0, 1.0]), "w": np.zeros(3),
          "wind": np.zeros(3), "rotor_speeds": np.ones(4) * 1788.53}  # fmt: skip
    env = Environment(vehicle=Multirotor(quad_params, initial_state=x0), controller=SE3Control(quad_params),
                      trajectory=traj, world=world, sim_rate=250)  # fmt: skip
    t0 = time.perf_counter()
    env.run(t_final=duration, plot=False, animate_bool=False, verbose=False, use_mocap=False)
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short flights, teams up to 30")
    args = ap.parse_args(argv)
    from quadcosim.core.schema.scenario import load_scenario, replace_in

    tmp = Path(tempfile.mkdtemp(prefix="quadcosim-bench-"))
    print(f"# bench/run.py — {time.strftime('%Y-%m-%d %H:%M')} — machine: {sys.platform}, "
          f"{__import__('os').cpu_count()} CPU(s), load average {__import__('os').getloadavg()[0]:.2f} at start "
          f"(other processes' load slows every wall-clock figure; the controller's CPU time per step does not count it); "
          f"lockstep at dt = 4 ms (250 Hz)")  # fmt: skip
    s1 = load_scenario(ROOT / "scenarios" / "paper_scenario1.toml")
    d1 = 20.0 if args.quick else s1.duration
    s1 = replace_in(s1, duration=d1)
    results = {}
    print(f"\n## scenario 1: 3 vehicles, {d1:g} s (target >= 25x real time)")
    for inner in ("anfis", "backstepping"):
        # three flights, the median shown: on a shared 2-core machine one flight can be 10 % off
        runs = sorted((_fly(s1, tmp, controller=inner) for _ in range(REPEATS)), key=lambda r: r["real_time_factor"])
        t = runs[len(runs) // 2]
        results[f"scenario1_{inner}"] = t
        results[f"scenario1_{inner}_runs_rtf"] = [r["real_time_factor"] for r in runs]
        print(_line(f"{inner}, 1 gateway process", t))
        print(f"{'':<34} (median of {REPEATS} flights; real-time factors " + ", ".join(f"x{r['real_time_factor']:.2f}" for r in runs) + ")")
    t = _fly(s1, tmp, controller="anfis", gateway_processes=3)
    results["scenario1_anfis_3gw"] = t
    print(_line("anfis, 3 gateway processes", t))

    sizes = [3, 10, 30] if args.quick else [3, 10, 30, 100]
    durations = {3: 20.0, 10: 10.0, 30: 6.0, 100: 4.0}
    print("\n## team size scaling, triangle formation, anfis inner loop, 1 and 2 gateway processes (target >= 1x at 100)")
    for n in sizes:
        sc = _team_scenario(n, durations[n] / (2 if args.quick else 1))
        for gw in (1, 2):
            t = _fly(sc, tmp, gateway_processes=gw)
            results[f"team{n}_{gw}gw"] = t
            print(_line(f"{n} vehicles, {gw} gateway process(es)", t))

    print("\n## RotorPy (same flight length, SE3 controller, 250 Hz, one vehicle; multiplied by the team size)")
    rp = _rotorpy(d1)
    if rp is None:
        print("RotorPy is not installed (pip install -e '.[bench]', the bench extra): skipped")
    else:
        ours = results["scenario1_anfis"]["wall_time_s"]
        print(f"RotorPy: {rp:.2f} s wall for {d1:g} s of one vehicle -> x{d1 / rp:.1f} real time; for 3 vehicles "
              f"{3 * rp:.2f} s; quadcosim (3 vehicles over MAVLink, FMU plant) {ours:.2f} s: ratio "
              f"quadcosim / RotorPy = {ours / (3 * rp):.2f}")  # fmt: skip
        results["rotorpy_one_vehicle_wall_s"] = rp

    print("\n## what limits each figure")
    p = _per_step(results["scenario1_anfis"])
    print(f"- scenario 1 (per team step, wall clock): {p['wall']:.0f} us = waiting {p['wait']:.0f} us (of which reading and "
          f"decoding the frames {p['receive']:.0f} us), planner {p['planner']:.0f} us, 3 cascades {p['cascades']:.0f} us, "
          f"3 answers + control rows {p['io']:.0f} us; controller CPU {p['cpu']:.0f} us per step (it spins while it waits, "
          f"so CPU ~ wall). The lockstep is pipelined: a vehicle is answered as soon as its frames are in, so the step "
          f"costs about the larger of the controller's work and the gateway's (3 plant steps, codecs, sends), plus the "
          f"planner. 25x real time needs <= 160 us per step. `python bench/cascade.py` gives the parts alone; "
          f"`python bench/gateway.py` the gateway's.")  # fmt: skip
    big = results.get(f"team{sizes[-1]}_1gw")
    if big:
        pb = _per_step(big)
        n = sizes[-1]
        print(f"- {n} vehicles: per step {pb['wall']:.0f} us, i.e. {pb['wall'] / n:.0f} us per vehicle: wait {pb['wait'] / n:.0f} "
              f"(reading {pb['receive'] / n:.0f}), cascade {pb['cascades'] / n:.0f}, I/O {pb['io'] / n:.0f}, planner "
              f"{pb['planner'] / n:.0f} us per vehicle (controller CPU {pb['cpu'] / n:.0f} us per vehicle); 1x real time "
              f"needs <= {4000 / n:.0f} us per vehicle. Both processes do Python work per vehicle and step (the "
              f"controller: read, decode, cascade, encode, send; the gateway: read, plant step, sensors, encode, send, "
              f"log); with the pipeline they run side by side, so the slower of the two sets the pace.")  # fmt: skip
    print("- memory: each Python process costs ~25-50 MB (interpreter, numpy, fmpy); the FMU instance itself a few MB, "
          "so the per-vehicle figure falls with team size; one gateway process per vehicle costs ~50 MB each.")
    print("- gateway processes: one process for all vehicles is as fast or faster than several on 2 cores (the runner's default).")
    (tmp / "bench_run.json").write_text(json.dumps(results, indent=1), encoding="utf-8")
    print(f"\nraw figures: {tmp / 'bench_run.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
