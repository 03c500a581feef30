"""Benchmark of whole runs: the speed-and-scale targets, each figure with the load it ran under,
the compiled paths and the Python reference side by side.

Every flight is flown twice, by the compiled paths (the default: the MAVLink codec, the
gateway's step, the cascades in C) and by the pure Python reference (``QUADCOSIM_NATIVE=0`` in
every process of the run), so each speed-up is a ratio from one run of this script. Printed per
flight: the real-time factor (simulated time over the flight's wall time, as ``timing.json``
gives it), the machine's load while it flew (the CPU the other processes of the machine used,
from ``/proc/stat``, besides the flight's own, and the load average), the controller's cost per
team step by part, and the waits (how often they spun, blocked, lost the core).

Figures (the issue's table):

1. scenario 1: 3 vehicles, ANFIS, lockstep, 60 s, on the machine as it is (median of 3);
2. the same with one CPU-bound process beside it (this script starts it);
3. a 100-vehicle triangle formation, lockstep;
4. a 1000-vehicle formation, lockstep (MAVLink system ids repeat across the HIL links, see the
   README's performance section): real-time factor and memory per vehicle;
5. scenario 1 in real time with ground links: the CPU of every process of the run, summed, over
   a 20 s window (``/proc/<pid>/stat``), in % of one core;
6. 100 vehicles in real time with ground links: whether the gateway took every step before the
   next one was due (its late steps), and the CPU;
7. RotorPy (``pip install rotorpy``, the bench extra) flying the same length, for scale.

Run: ``python bench/run.py [--quick]`` (``--quick``: shorter flights, one of each).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NATIVE_ENV = "QUADCOSIM_NATIVE"
TICKS = os.sysconf("SC_CLK_TCK")


# -- the machine's load -------------------------------------------------------------------------


def _cpu_times() -> tuple[float, float]:
    """(busy, total) CPU seconds of the whole machine since boot, all cores (/proc/stat)."""
    with open("/proc/stat", encoding="ascii") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    idle = v[3] + (v[4] if len(v) > 4 else 0)
    total = sum(v[:8])
    return (total - idle) / TICKS, total / TICKS


def _own_cpu() -> float:
    """CPU seconds of this process and its finished children (the runs' processes)."""
    s, c = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


class Load:
    """The CPU other processes used while a flight flew: machine busy time minus the flight's own."""

    def __enter__(self) -> "Load":
        self.busy0, self.total0 = _cpu_times()
        self.own0 = _own_cpu()
        self.wall0 = time.monotonic()
        self.loadavg = os.getloadavg()[0]
        return self

    def __exit__(self, *exc: object) -> None:
        busy, _total = _cpu_times()
        wall = max(1e-9, time.monotonic() - self.wall0)
        own = _own_cpu() - self.own0
        self.own = own / wall  # cores
        self.others = max(0.0, (busy - self.busy0) - own) / wall  # cores

    def text(self) -> str:
        return f"[load: others {100 * self.others:4.0f}% of a core, load avg {self.loadavg:4.2f}]"


def _hog() -> None:
    while True:
        pass


# -- flights ------------------------------------------------------------------------------------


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


def _fly(sc, out: Path, native: bool, **kwargs) -> dict:
    """Fly in lockstep (in this process's runner) with the compiled paths or the reference."""
    from quadcosim.flight.runner import run_scenario

    from quadcosim.flight.runner import RunError

    os.environ[NATIVE_ENV] = "1" if native else "0"
    try:
        for attempt in range(4):  # a shared machine: another run may take the free ports between probe and bind
            name = f"{sc.name}_{'c' if native else 'r'}_{time.monotonic_ns()}"
            try:
                with Load() as load:
                    t0 = time.monotonic()
                    r = run_scenario(sc, out, progress=False, write_results=False, folder_name=name, figures=False, **kwargs)
                    total = time.monotonic() - t0
                break
            except RunError as exc:
                if "already in use" not in str(exc) or attempt == 3:
                    raise
    finally:
        os.environ.pop(NATIVE_ENV, None)
    t = dict(r.timing)
    t["total_s"] = total
    t["load"] = load
    t["gateways"] = [json.loads(p.read_text()) for p in sorted((r.folder / ".run").glob("gateway*.summary.json"))]
    shutil.rmtree(r.folder, ignore_errors=True)
    return t


def _per_step(t: dict) -> dict[str, float]:
    c = t.get("controller", {})
    steps = max(1, int(c.get("steps", 0) or 1))
    parts = ("wall", "wait", "receive", "traffic", "planner", "cascades", "io", "team", "cpu")
    return {k: 1e6 * float(c.get(k, 0.0)) / steps for k in parts}


def _waits(t: dict) -> str:
    c = t.get("controller", {}).get("waiting", {})
    g = [s.get("waiting", {}) for s in t.get("gateways", [])]
    gw = {k: sum(x.get(k, 0) for x in g) for k in ("waits", "caught", "blocked", "back_offs")}
    return (f"waits: controller {c.get('caught', 0)}/{c.get('waits', 0)} caught spinning, {c.get('back_offs', 0)} back-offs; "
            f"gateway {gw['caught']}/{gw['waits']}, {gw['back_offs']} back-offs")


def _line(label: str, t: dict) -> str:
    p = _per_step(t)
    return (f"{label:<22} x{t['real_time_factor']:7.2f} real time  {t['wall_time_s']:6.2f} s for {t['sim_time_s']:g} s  "
            f"per step {p['wall']:6.0f} us (wait {p['wait']:5.0f}, planner {p['planner']:4.0f}, cascades {p['cascades']:4.0f}, "
            f"I/O {p['io']:4.0f}, team call {p['team']:4.0f}; controller CPU {p['cpu']:5.0f} us)  {t['rss_mb_per_vehicle']:5.1f} MB/vehicle  "
            f"{t['load'].text()}\n{'':<22} {_waits(t)}")  # fmt: skip


def _pair(label: str, sc, tmp: Path, repeats: int = 1, **kwargs) -> dict[str, dict]:
    """The compiled and the reference flight (medians of ``repeats``), printed side by side."""
    out = {}
    for native in (True, False):
        runs = sorted((_fly(sc, tmp, native, **kwargs) for _ in range(repeats)), key=lambda r: r["real_time_factor"])
        t = runs[len(runs) // 2]
        key = "compiled" if native else "reference"
        out[key] = t
        print(_line(f"  {key}", t))
        if repeats > 1:
            print(f"  {'':<20} (median of {repeats}: " + ", ".join(f"x{r['real_time_factor']:.2f}" for r in runs) + ")")
    ratio = out["compiled"]["real_time_factor"] / max(1e-9, out["reference"]["real_time_factor"])
    print(f"  {label}: compiled / reference = {ratio:.2f}")
    return out


# -- real time: the CPU of a run's processes ------------------------------------------------------


def _ticks(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return int(fields[11]) + int(fields[12])  # utime + stime
    except (OSError, IndexError, ValueError):
        return None


def _descendants(root: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat", encoding="ascii") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            children.setdefault(ppid, []).append(int(d))
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        out.append(p)
        todo.extend(children.get(p, []))
    return out


def _realtime(sc, tmp: Path, native: bool, window: float, warmup: float = 6.0) -> dict:
    """Fly ``sc`` in real time with ground links (the ``quadcosim run`` command); the CPU of all
    its processes over ``window`` s after ``warmup`` s, and the gateways' late steps."""
    import tomli_w

    from quadcosim.core.schema.scenario import scenario_to_dict

    path = tmp / f"{sc.name}_rt.toml"
    path.write_text(tomli_w.dumps(scenario_to_dict(sc)), encoding="utf-8")
    out = tmp / f"rt_{'c' if native else 'r'}_{time.monotonic_ns()}"
    env = dict(os.environ, **{NATIVE_ENV: "1" if native else "0"})
    # the runner in a process of its own (its CPU counts), the results not written, so that the
    # work folder with the gateways' summaries (their late steps) stays
    code = ("import sys; from quadcosim.flight.runner import run_scenario; "
            "run_scenario(sys.argv[1], sys.argv[2], realtime=True, ground_links=True, progress=False, "
            "write_results=False, folder_name='run', figures=False)")  # fmt: skip
    cmd = [sys.executable, "-c", code, str(path), str(out)]
    with Load() as load:
        proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
        time.sleep(warmup)
        pids = _descendants(proc.pid)
        names = {}
        for q in pids:
            try:
                names[q] = Path(f"/proc/{q}/cmdline").read_bytes().split(b"\0")
            except OSError:
                names[q] = []
        a = {q: _ticks(q) for q in pids}
        t0 = time.monotonic()
        time.sleep(window)
        b = {q: _ticks(q) for q in pids}
        w = time.monotonic() - t0
        proc.wait()
    per = {}
    for q in pids:
        if a[q] is not None and b[q] is not None:
            args = [x.decode(errors="replace") for x in names[q]]
            kind = ("gateway" if any("gateway" in x for x in args) else "controller" if any("team_flight" in x for x in args)
                    else "runner")  # fmt: skip
            per[kind] = per.get(kind, 0.0) + (b[q] - a[q]) / TICKS / w
    late = []
    for s in out.rglob("gateway*.summary.json"):
        late.append(json.loads(s.read_text()).get("realtime", {}))
    timing = {}
    for tj in out.rglob("timing.json"):
        timing = json.loads(tj.read_text())
    shutil.rmtree(out, ignore_errors=True)
    return {"cpu": per, "total": sum(per.values()), "load": load, "late": late, "timing": timing}


def _rt_line(label: str, r: dict) -> str:
    parts = ", ".join(f"{k} {100 * v:4.1f}%" for k, v in sorted(r["cpu"].items()))
    late = r["late"]
    late_txt = (f"; late steps {sum(x.get('late_steps', 0) for x in late)}, latest "
                f"{1e3 * max((x.get('max_late_s', 0.0) for x in late), default=0.0):.1f} ms") if late else ""
    rtf = r["timing"].get("real_time_factor")
    c = r["timing"].get("controller") or {}
    steps = max(1, int(c.get("steps", 0)))
    split = (f"\n  {'':<20} controller per step: planner {1e6 * c.get('planner', 0.0) / steps:.0f} us, hooks and answers (io) "
             f"{1e6 * c.get('io', 0.0) / steps:.0f} us, compiled team calls {1e6 * c.get('team', 0.0) / steps:.0f} us, "
             f"Python cascades {1e6 * c.get('cascades', 0.0) / steps:.0f} us (wall clock, whole flight)") if c else ""
    return (f"  {label:<20} {100 * r['total']:5.1f}% of one core ({parts}){late_txt}"
            f"{'' if rtf is None else f'; x{rtf:.3f}'}  {r['load'].text()}{split}")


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


# -- the table ----------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter flights, one of each")
    ap.add_argument("--skip", default="", help="comma-separated figures to skip (1..7)")
    args = ap.parse_args(argv)
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    from quadcosim.core.schema.scenario import load_scenario, replace_in

    tmp = Path(tempfile.mkdtemp(prefix="quadcosim-bench-"))
    repeats = 1 if args.quick else 3
    print(f"# bench/run.py — {time.strftime('%Y-%m-%d %H:%M')} — {sys.platform}, {os.cpu_count()} CPU(s), load average "
          f"{os.getloadavg()[0]:.2f} at start; lockstep at dt = 4 ms (250 Hz); 'others' = CPU the machine's other "
          f"processes used while the flight flew (on a shared machine every wall-clock figure depends on it)")  # fmt: skip
    results: dict = {}
    s1 = load_scenario(ROOT / "scenarios" / "paper_scenario1.toml")
    if args.quick:
        s1 = replace_in(s1, duration=20.0)

    if "1" not in skip:
        print(f"\n## 1. scenario 1, 3 vehicles, ANFIS, lockstep, {s1.duration:g} s (target >= x50)")
        results["scenario1"] = _pair("scenario 1", s1, tmp, repeats, controller="anfis")
        print("  backstepping inner loop:")
        results["scenario1_backstepping"] = _pair("backstepping", s1, tmp, 1, controller="backstepping")
    if "2" not in skip:
        print("\n## 2. scenario 1 with one CPU-bound process beside it (target >= x25)")
        hog = mp.Process(target=_hog, daemon=True)
        hog.start()
        try:
            time.sleep(0.5)
            results["scenario1_loaded"] = _pair("scenario 1 loaded", s1, tmp, 1, controller="anfis")
        finally:
            hog.terminate()
            hog.join()
    if "3" not in skip:
        d = 2.0 if args.quick else 6.0
        print(f"\n## 3. 100-vehicle formation, lockstep, {d:g} s (target >= x5)")
        results["team100"] = _pair("100 vehicles", _team_scenario(100, d), tmp, 1)
    if "4" not in skip:
        d = 1.0 if args.quick else 4.0
        print(f"\n## 4. 1000-vehicle formation, lockstep, {d:g} s (target: completes, >= x0.5, <= 2 MB per vehicle)")
        try:
            sc = _team_scenario(1000, d)
        except ValueError as exc:
            print(f"  not flown: the scenario does not validate: {str(exc).splitlines()[0]} "
                  f"(see the README's performance section: the numbering of large teams)")
        else:
            t = _fly(sc, tmp, True)
            results["team1000"] = t
            print(_line("  compiled", t))
    if "5" not in skip:
        w = 10.0 if args.quick else 20.0
        sc = replace_in(s1, duration=w + 10.0)
        print(f"\n## 5. scenario 1 in real time with ground links: CPU of all its processes over {w:g} s (target <= 5 %)")
        for native in (True, False):
            r = _realtime(sc, tmp, native, w)
            results[f"realtime3_{'compiled' if native else 'reference'}"] = {k: v for k, v in r.items() if k != "load"}
            print(_rt_line("compiled" if native else "reference", r))
    if "6" not in skip:
        w = 8.0 if args.quick else 15.0
        sc = replace_in(_team_scenario(100, w + 12.0), mode="realtime")
        print(f"\n## 6. 100 vehicles in real time with ground links over {w:g} s (target: x1, no step taken after the next was due)")
        for native in (True, False):
            r = _realtime(sc, tmp, native, w, warmup=10.0)
            results[f"realtime100_{'compiled' if native else 'reference'}"] = {k: v for k, v in r.items() if k != "load"}
            print(_rt_line("compiled" if native else "reference", r))

    if "7" not in skip:
        print("\n## 7. RotorPy (same flight length, its SE3 controller, 250 Hz, one vehicle; times the team size)")
        rp = _rotorpy(s1.duration)
        if rp is None:
            print("  RotorPy is not installed (pip install -e '.[bench]', the bench extra): skipped")
        elif "scenario1" in results:
            ours = results["scenario1"]["compiled"]["wall_time_s"]
            print(f"  RotorPy: {rp:.2f} s for {s1.duration:g} s of one vehicle (x{s1.duration / rp:.1f}); 3 vehicles {3 * rp:.2f} s; "
                  f"quadcosim compiled (3 vehicles over MAVLink, FMU plant) {ours:.2f} s: ratio {ours / (3 * rp):.2f}")
        else:
            print(f"  RotorPy: {rp:.2f} s for {s1.duration:g} s of one vehicle (x{s1.duration / rp:.1f})")

    print("\n## what limits each figure")
    s = results.get("scenario1")
    if s:
        p = _per_step(s["compiled"])
        print(f"- scenario 1 compiled: per team step {p['wall']:.0f} us; the controller spends {p['planner']:.0f} us in the "
              f"planner (Python, controller/team), {p['team']:.0f} us in the compiled team calls (reading, decoding, cascades, "
              f"answers and control rows of the team: controller/autopilot/compiled_team.py), {p['cascades'] + p['io']:.0f} us "
              f"in the Python loop's cascades and answers (0 when the team call flies), {p['receive']:.0f} us reading in "
              f"Python; the rest is waiting for the gateway, whose step of the three vehicles is one compiled call. "
              f"`python bench/cascade.py` and `python bench/gateway.py` give the parts alone.")  # fmt: skip
    big = results.get("team100")
    if big:
        p = _per_step(big["compiled"])
        print(f"- 100 vehicles compiled: {p['wall'] / 100:.1f} us per vehicle and step: planner {p['planner'] / 100:.1f}, "
              f"compiled team calls {p['team'] / 100:.1f} (read, decode, cascade, answer, row), Python cascades "
              f"{p['cascades'] / 100:.1f}, answers {p['io'] / 100:.1f}, reading {p['receive'] / 100:.1f} us, waiting "
              f"{p['wait'] / 100:.1f} us (mostly the gateway's step).")
    (tmp / "bench_run.json").write_text(json.dumps(results, indent=1, default=str), encoding="utf-8")
    print(f"\nraw figures: {tmp / 'bench_run.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
