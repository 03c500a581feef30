"""Fly a scenario end to end: gateways, the controller process, the obstacles' pilot, results.

:func:`run_scenario` is what ``quadcosim run`` does:

1. load and validate the scenario (a malformed file raises :class:`~quadcosim.core.schema.scenario.ScenarioError`
   and nothing is started); apply the command line's overrides;
2. choose the port offset (given, the scenario's, or a free one from
   :func:`quadcosim.core.ports.free_offset`);
3. create the results folder (:func:`quadcosim.results.layout.create_run_folder`), write
   ``scenario.toml`` and, in the private work folder ``.run/``, one gateway config per gateway
   process and the run config of the controller process;
4. start the gateway process(es) (``python -m quadcosim.gateway.cli --config CONFIG``, each serving
   one or several vehicles, the moving obstacles included), wait for their ready files, then
   the controller process (``python -m quadcosim.controller.autopilot.team_flight``) and, with moving obstacles,
   their pilot (``python -m quadcosim.controller.autopilot.obstacle_pilots``);
5. show a progress bar while they fly; a process that dies ends the run with a clear error;
   Ctrl-C stops every process;
6. in every case, write what was recorded: merged telemetry, metrics, figures, report
   (:func:`quadcosim.results.finish.finish_run`) and ``timing.json``.

Every process runs in the results folder with relative paths, so two runs of one scenario
write identical folders except ``timing.json``; ``.run/`` (configs, logs, status) is removed
after a successful run and kept after a failed one, for diagnosis.

Real time, pause and speed
    With ``realtime=True`` the gateways pace the plant to the wall clock. Each is started with
    ``--control stdin`` and takes the lines ``pause``, ``resume`` and ``speed X`` (X > 0, sim
    seconds per wall second) on its standard input (see :mod:`quadcosim.gateway.control`).
    :func:`run_scenario` forwards keys from a terminal: space pauses/resumes, ``+`` doubles and
    ``-`` halves the speed.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from quadcosim.core import ports

from quadcosim.results import finish
from quadcosim.results import layout
from quadcosim.results import load

from quadcosim.core import waiting
from quadcosim.gateway.control import MAX_SPEED
from quadcosim.core.schema.scenario import Scenario, dump_scenario, load_scenario, replace_in

#: slowest real-time speed the terminal keys go down to [sim s per wall s]
MIN_SPEED = 1.0 / 1024.0

log = logging.getLogger(__name__)

WORK_DIR = ".run"
#: gateway settings of scenario runs: a long re-send wait keeps lockstep tlogs free of
#: timing-dependent repeats on a loaded machine (re-sends only cover lost answers)
RESEND_AFTER = 1.0
GIVE_UP_AFTER = 30.0
READY_TIMEOUT = 60.0


class RunError(RuntimeError):
    """A run failed after it started; ``folder`` holds what was recorded."""

    def __init__(self, message: str, folder: Path | None = None) -> None:
        super().__init__(message)
        self.folder = folder


@dataclass
class RunResult:
    """What a run produced: its ``folder``, ``timing`` (as in timing.json) and ``status``
    (``done``, ``interrupted`` or ``failed``)."""

    folder: Path
    timing: dict = field(default_factory=dict)
    status: str = "done"
    report: Path | None = None


# -- configs ----------------------------------------------------------------------------------


def _vehicle_table(scenario: Scenario, index: int) -> dict:
    """The gateway's [[vehicle]] table of scenario vehicle ``index`` (team first, then obstacles)."""
    v = scenario.vehicles[index]
    sysid = index + 1
    is_team = index < len(scenario.team)
    velocity, rates = [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]
    if is_team and v.initial is not None:
        # a start state off the reference: the references still come from position and yaw
        position = [float(a + b) for a, b in zip(v.position, v.initial.offset)]
        euler = [float(a) for a in v.initial.euler]
        velocity = [float(a) for a in v.initial.velocity]
        rates = [float(a) for a in v.initial.rates]
    elif is_team:
        position = list(v.position)
        euler = [0.0, 0.0, float(v.yaw)]
    else:
        x, y = v.waypoints[0]
        position = [float(x), float(y), -float(v.altitude)]
        euler = [0.0, 0.0, 0.0]
    table = {
        "instance": index,
        "sysid": sysid,
        "name": v.name,
        "vehicle": v.vehicle,
        "plant": {k: float(x) for k, x in v.plant},
        "initial": {"position": position, "euler": euler, "velocity": velocity, "rates": rates},
        "sensors": {"noise": bool(scenario.sensors.noise)},
        "telemetry": str(Path(layout.RAW_DIR) / f"{sysid}_{v.name}.plant.csv"),
        "tlog": str(Path(layout.MAVLINK_DIR) / f"{sysid}_{v.name}.tlog"),
        "telemetry_every": int(scenario.results.decimation),
        "disturbance": [
            {"kind": d.kind, "time": float(d.time), "duration": float(d.duration),
             "force": list(d.force), "torque": list(d.torque)}
            for d in scenario.disturbances if d.vehicle == v.name
        ],
    }  # fmt: skip
    return table


def gateway_configs(scenario: Scenario, offset: int, processes: int = 1, realtime: bool = False,
                    speed: float = 1.0) -> list[dict]:  # fmt: skip
    """One gateway config mapping per gateway process (vehicles dealt out in contiguous groups).

    Paths are relative to the results folder (the processes' working directory).
    """
    n = len(scenario.vehicles)
    processes = max(1, min(int(processes), n))
    groups = [list(range(n))[k * n // processes:(k + 1) * n // processes] for k in range(processes)]
    out = []
    for k, group in enumerate(groups):
        out.append({
            "gateway": {
                "mode": "realtime" if realtime else "lockstep",
                "speed": float(speed),
                "dt": float(scenario.dt),
                "port_offset": int(offset),
                "resend_after": RESEND_AFTER,
                "give_up_after": GIVE_UP_AFTER if not realtime else 3600.0,
                "connect_timeout": 120.0,
                "epoch_usec": int(round(scenario.epoch_unix * 1e6)),
                "seed": int(scenario.seed),
                "end_time": float(scenario.duration),
                "ready_file": f"{WORK_DIR}/gateway{k}.ready.json",
                "summary_file": f"{WORK_DIR}/gateway{k}.summary.json",
            },
            "home": {"lat": scenario.home.lat, "lon": scenario.home.lon, "alt": scenario.home.alt},
            "wind": {"velocity": list(scenario.wind.velocity), "gust_std": float(scenario.wind.gust_std),
                     "gust_tau": float(scenario.wind.gust_tau)},
            "vehicle": [_vehicle_table(scenario, i) for i in group],
        })  # fmt: skip
    return out


def lockstep_spin(processes: int) -> float:
    """Spin before a lockstep wait blocks [s] (:mod:`quadcosim.core.waiting`) for a run of ``processes``.

    Spinning pays only while every lockstep process has a core of its own; with more processes
    than cores a spinning process takes the core its peer needs, so the wait blocks at once.
    """
    return waiting.DEFAULT_SPIN if processes <= (os.cpu_count() or 1) else 0.0


def traffic_port(offset: int) -> int:
    """UDP port where the team hears the obstacles' broadcasts."""
    return ports.traffic_port(offset)


def resolve_offset(port_offset: int | str | None, scenario: Scenario) -> int:
    """The run's port offset: an integer as given; ``"auto"`` or None → a free one."""
    if isinstance(port_offset, int) and not isinstance(port_offset, bool):
        if port_offset < 0:
            raise ValueError(f"--port-offset must be >= 0 or 'auto', got {port_offset}")
        return port_offset
    if port_offset in (None, "auto"):
        return ports.free_offset(len(scenario.vehicles))  # the traffic port included
    raise ValueError(f"--port-offset must be an integer >= 0 or 'auto', got {port_offset!r}")


# -- processes ----------------------------------------------------------------------------------


@dataclass
class _Proc:
    name: str
    popen: subprocess.Popen
    log_path: Path
    peak_rss_kb: int = 0

    def tail(self, n: int = 15) -> str:
        try:
            lines = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])

    def sample_rss(self) -> None:
        try:
            with open(f"/proc/{self.popen.pid}/status", encoding="ascii") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        self.peak_rss_kb = max(self.peak_rss_kb, int(line.split()[1]))
                        break
        except (OSError, ValueError):
            pass


def _describe_exit(rc: int) -> str:
    if rc < 0:
        try:
            return f"was killed by signal {signal.Signals(-rc).name}"
        except ValueError:
            return f"was killed by signal {-rc}"
    return f"exited with status {rc}"


def _start(name: str, args: list[str], folder: Path, stdin: bool = False) -> _Proc:
    log_path = folder / WORK_DIR / f"{name}.log"
    logf = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 (the child holds it)
    env = dict(os.environ)
    env.setdefault("PYTHONUNBUFFERED", "1")
    try:
        p = subprocess.Popen(
            [sys.executable, *args], cwd=folder, stdout=logf, stderr=subprocess.STDOUT,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL, start_new_session=True, env=env,
            text=True,
        )  # fmt: skip
    finally:
        logf.close()
    return _Proc(name, p, log_path)


def _stop_all(procs: Sequence[_Proc], grace: float = 10.0) -> None:
    """SIGINT every live process (each writes what it holds and exits), then SIGKILL stragglers."""
    for p in procs:
        if p.popen.poll() is None:
            try:
                p.popen.send_signal(signal.SIGINT)
            except OSError:
                pass
    deadline = time.monotonic() + grace
    for p in procs:
        try:
            p.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            log.warning("%s did not stop within %.0f s; killed", p.name, grace)
            p.popen.kill()
            p.popen.wait()


def _read_json(path: Path) -> dict:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}


class _Keys:
    """Keys from a terminal stdin, without echo or line buffering (real-time control)."""

    def __init__(self) -> None:
        self.active = False
        if not sys.stdin.isatty():
            return
        import termios
        import tty

        self.fd = sys.stdin.fileno()
        self.saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        self.active = True

    def read(self) -> str:
        if not self.active:
            return ""
        import select

        out = ""
        while select.select([self.fd], [], [], 0)[0]:
            ch = os.read(self.fd, 1)
            if not ch:
                break
            out += ch.decode(errors="ignore")
        return out

    def close(self) -> None:
        if self.active:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self.saved)
            self.active = False


# -- the run ----------------------------------------------------------------------------------------


def prepare(scenario: Scenario | str | Path, controller: str | None = None, realtime: bool = False,
            speed: float | None = None) -> Scenario:  # fmt: skip
    """Load (if a path), validate and apply overrides; raises ScenarioError before anything starts."""
    sc = load_scenario(scenario) if not isinstance(scenario, Scenario) else scenario
    changes: dict[str, object] = {}
    if controller is not None:
        changes["controller"] = controller
    if realtime:
        changes["mode"] = "realtime"
    if speed is not None:
        changes["speed"] = float(speed)
    return replace_in(sc, **changes) if changes else sc


def run_scenario(
    scenario: Scenario | str | Path,
    out: str | Path = "results",
    controller: str | None = None,
    port_offset: int | str | None = "auto",
    realtime: bool = False,
    speed: float | None = None,
    progress: bool = True,
    gateway_processes: int = 1,
    folder_name: str | None = None,
    write_results: bool = True,
    ground_links: bool = False,
) -> RunResult:
    """Fly ``scenario`` and write its results folder under ``out``; see the module docstring.

    Parameters
    ----------
    scenario : Scenario or path
    out : path
        Parent of the results folder.
    controller : "anfis" | "backstepping", optional
        Inner loop (default: the scenario's).
    port_offset : int, "auto" or None
        Every port of the run moves by it; "auto"/None pick a free one.
    realtime : bool
        Pace to the wall clock (the scenario's ``speed``, or ``speed``).
    progress : bool
        Show the progress bar on stderr.
    gateway_processes : int
        Gateway processes to spread the vehicles over (1 = one process for all).
    folder_name : str, optional
        Exact name of the results folder under ``out`` (default: scenario name and time).
    write_results : bool
        Merge telemetry and write metrics, figures and report (False: raw files and
        ``timing.json`` only, for benchmarks).
    ground_links : bool
        Give every team vehicle its PX4-style ground-station link (UDP 18570 + i → 14550, and
        the offboard ports; all moved by the offset): ground stations see the team fly.

    Returns
    -------
    RunResult
        ``status`` is ``done``, or ``interrupted`` after Ctrl-C (the folder holds what was flown).

    Raises
    ------
    ScenarioError
        Malformed scenario (nothing started).
    RunError
        A process failed; ``.folder`` holds what was recorded.
    """
    sc = prepare(scenario, controller, realtime, speed)
    offset = resolve_offset(port_offset, sc)
    if folder_name:
        folder = Path(out) / folder_name
        if folder.exists():
            raise ValueError(f"results folder {folder} exists already; choose another name or remove it")
        for sub in (layout.TELEMETRY_DIR, layout.MAVLINK_DIR, layout.RAW_DIR, layout.FIGURES_DIR):
            (folder / sub).mkdir(parents=True)
    else:
        folder = layout.create_run_folder(out, sc.name)
    folder = folder.resolve()
    work = folder / WORK_DIR
    work.mkdir()
    (folder / layout.SCENARIO_FILE).write_text(dump_scenario(sc), encoding="utf-8")

    from quadcosim.controller.autopilot.run_config import RunConfig, dump_run_config
    from quadcosim.fmu.build import ensure_fmu
    from quadcosim.gateway.config import config_from_mapping, dump_config

    fmu = ensure_fmu()  # built once here, not by every gateway process at once
    gw_mappings = gateway_configs(sc, offset, gateway_processes, sc.mode == "realtime", sc.speed)
    # the gateways and the team spin when each has a core; the obstacle pilots (a small share of
    # the work, their UAVs stepped apart from the team's) only when every process has one
    spin = lockstep_spin(len(gw_mappings) + 1)
    pilot_spin = lockstep_spin(len(gw_mappings) + 1 + (1 if sc.moving_obstacles else 0))
    gw_files = []
    for k, mapping in enumerate(gw_mappings):
        mapping["gateway"]["fmu"] = str(fmu)
        mapping["gateway"]["spin_wait"] = spin
        cfg = config_from_mapping(mapping, f"gateway config {k}")
        path = work / f"gateway{k}.toml"
        path.write_text(dump_config(cfg), encoding="utf-8")
        gw_files.append(path)
    run_cfg = RunConfig(
        scenario=layout.SCENARIO_FILE, port_offset=offset, traffic_port=traffic_port(offset),
        controller=sc.controller, raw_dir=layout.RAW_DIR, status_file=f"{WORK_DIR}/status.json",
        frame_timeout=GIVE_UP_AFTER if sc.mode == "lockstep" else 3600.0, ground_links=ground_links,
        spin_wait=spin, pilot_spin_wait=pilot_spin,
    )  # fmt: skip
    (work / "run.toml").write_text(dump_run_config(run_cfg), encoding="utf-8")

    procs: list[_Proc] = []
    gateways: list[_Proc] = []
    status = "done"
    error: str | None = None
    bar = None
    keys = None
    t_start = time.monotonic()
    t_fly = t_start
    last: dict = {}
    unexpected = False
    try:
        for k, path in enumerate(gw_files):
            p = _start(f"gateway{k}", _gateway_command(path.relative_to(folder), sc.mode == "realtime"), folder,
                       stdin=sc.mode == "realtime")  # fmt: skip
            gateways.append(p)
            procs.append(p)
        _wait_ready(gateways, [work / f"gateway{k}.ready.json" for k in range(len(gw_files))])
        controller_p = _start("controller", ["-m", "quadcosim.controller.autopilot.team_flight", "--config", f"{WORK_DIR}/run.toml"], folder)
        procs.append(controller_p)
        pilots = []
        if sc.moving_obstacles:
            # the team must listen for broadcasts before the first one goes out
            _wait_status(controller_p, work / "status.json", ("connecting", "flying"))
            pilots.append(_start("obstacle_pilot", ["-m", "quadcosim.controller.autopilot.obstacle_pilots", "--config", f"{WORK_DIR}/run.toml"], folder))
            procs.extend(pilots)
        t_fly = time.monotonic()
        if progress:
            from quadcosim.run.progress import ProgressBar

            bar = ProgressBar(sc.duration, label=f"{sc.name} ({sc.controller})")
        if sc.mode == "realtime" and progress:
            keys = _Keys()
        error = _supervise(sc, procs, gateways, controller_p, pilots, work / "status.json", bar, keys, last)
    except _Failure as exc:
        error = str(exc)
    except KeyboardInterrupt:
        status = "interrupted"
    except BaseException:
        unexpected = True
        raise
    finally:
        if keys is not None:
            keys.close()
        wall = time.monotonic() - t_fly
        # a second Ctrl-C must not leave processes behind or the folder half written
        previous = _ignore_sigint()
        _stop_all(procs)
        if unexpected:
            _restore_sigint(previous)
        if bar is not None:
            bar.finish(float(last.get("t", 0.0)))
    if error is not None:
        status = "failed"
    st = _read_json(work / "status.json")
    sim_t = float(st.get("t", 0.0)) if st.get("phase") == "done" else float(last.get("t", st.get("t", 0.0)) or 0.0)
    report = None
    try:
        if write_results:
            report = finish.finish_run(folder, [(i + 1, v.name) for i, v in enumerate(sc.vehicles)])
    except Exception as exc:  # noqa: BLE001 - partial data must not hide the run's own error
        log.error("writing the results of %s failed: %s", folder, exc)
        if error is None and status == "done":
            error = f"the flight finished but its results could not be written: {exc}"
            status = "failed"
    timing = _timing(sc, st, wall, sim_t, procs, len(gw_files), time.monotonic() - t_start)
    # The real-time factor is that of the flight: from the controller's first exchange to its
    # last answer (as a simulator's is measured while it runs). Starting the processes,
    # connecting and writing the files are apart: process_wall_time_s (from starting the
    # controller process to its exit) and total_wall_time_s (the whole command).
    flight = st.get("timing", {}).get("wall") if isinstance(st.get("timing"), dict) else None
    flight_wall = float(flight) if isinstance(flight, (int, float)) and flight > 0 and status == "done" else wall
    layout.write_timing(folder, wall_time_s=flight_wall, sim_time_s=sim_t, process_wall_time_s=wall, **timing)
    if status == "done":
        shutil.rmtree(work, ignore_errors=True)
    _restore_sigint(previous)
    result = RunResult(folder, _read_json(folder / layout.TIMING_FILE), status, report)
    if error is not None:
        raise RunError(f"{error}\nresults so far (t = {sim_t:.2f} s of {sc.duration:g} s) are in {folder}", folder)
    return result


def _ignore_sigint():
    if threading.current_thread() is not threading.main_thread():
        return None
    return signal.signal(signal.SIGINT, signal.SIG_IGN)


def _restore_sigint(previous) -> None:
    if previous is not None:
        signal.signal(signal.SIGINT, previous)


def _wait_ready(gateways: Sequence[_Proc], ready_files: Sequence[Path]) -> None:
    deadline = time.monotonic() + READY_TIMEOUT
    while True:
        for p in gateways:
            rc = p.popen.poll()
            if rc is not None:
                raise _Failure(f"{p.name} {_describe_exit(rc)} before it was ready:\n{p.tail()}")
        if all(f.exists() for f in ready_files):
            return
        if time.monotonic() > deadline:
            raise _Failure(f"gateways not ready after {READY_TIMEOUT:g} s")
        time.sleep(0.02)


def _wait_status(p: _Proc, status_file: Path, phases: Sequence[str]) -> None:
    deadline = time.monotonic() + READY_TIMEOUT
    while _read_json(status_file).get("phase") not in phases:
        rc = p.popen.poll()
        if rc is not None:
            raise _Failure(f"{p.name} process {_describe_exit(rc)} before it was ready:\n{p.tail()}")
        if time.monotonic() > deadline:
            raise _Failure(f"{p.name} not ready after {READY_TIMEOUT:g} s")
        time.sleep(0.02)


class _Failure(Exception):
    """A process failed while starting (turned into the run's error)."""


def _supervise(sc: Scenario, procs, gateways, controller_p, pilots, status_file: Path, bar, keys, last: dict) -> str | None:
    """Wait for the flight to end; return an error message if a process failed."""
    rss_next = 0.0
    speed = sc.speed
    paused = False
    while True:
        now = time.monotonic()
        if now >= rss_next:
            rss_next = now + 0.5
            for p in procs:
                if p.popen.poll() is None:
                    p.sample_rss()
        st = _read_json(status_file)
        if st:
            last.update(st)
        for p in gateways:
            rc = p.popen.poll()
            if rc is not None and rc != 0:
                return f"{p.name} {_describe_exit(rc)} at t ≈ {float(last.get('t', 0.0)):.2f} s:\n{p.tail()}"
        for p in [controller_p, *pilots]:
            rc = p.popen.poll()
            if rc is not None and rc != 0:
                return f"{p.name} process {_describe_exit(rc)} at t ≈ {float(last.get('t', 0.0)):.2f} s:\n{p.tail()}"
        if controller_p.popen.poll() == 0 and all(p.popen.poll() is not None for p in pilots):
            return None
        if bar is not None:
            bar.update(float(last.get("t", 0.0)))
        if keys is not None:
            for ch in keys.read():
                cmd = None
                if ch == " ":
                    paused = not paused
                    cmd = "pause" if paused else "resume"
                elif ch == "+":
                    speed = min(speed * 2.0, MAX_SPEED)
                    cmd = f"speed {speed:g}"
                elif ch == "-":
                    speed = max(speed / 2.0, MIN_SPEED)
                    cmd = f"speed {speed:g}"
                if cmd:
                    for g in gateways:
                        try:
                            g.popen.stdin.write(cmd + "\n")
                            g.popen.stdin.flush()
                        except (OSError, ValueError):
                            pass
                    if bar is not None:
                        bar.note = "PAUSED" if paused else f"speed x{speed:g}"
        time.sleep(0.05)


def _timing(sc: Scenario, st: dict, wall: float, sim_t: float, procs: Sequence[_Proc], n_gw: int, total: float) -> dict:
    team = st.get("timing", {}) if isinstance(st.get("timing"), dict) else {}
    rss = {p.name: round(p.peak_rss_kb / 1024.0, 1) for p in procs}
    n = len(sc.vehicles)
    steps = int(team.get("steps", 0))
    return {
        "steps": steps,
        "n_vehicles": n,
        "gateway_processes": n_gw,
        "per_step_us": (1e6 * wall / steps) if steps else None,
        "controller": team,
        "peak_rss_mb": rss,
        "rss_mb_per_vehicle": round(sum(rss.values()) / n, 1) if n else None,
        "total_wall_time_s": total,
    }


def run_compare(scenario: Scenario | str | Path, out: str | Path = "results", **kwargs) -> tuple[list[RunResult], Path]:
    """Fly the scenario with both inner loops (ANFIS, then backstepping) and write a comparison report.

    Returns the two results and the comparison report's path (``<out>/<name>_compare_<time>/report.md``;
    the runs are its subfolders ``anfis`` and ``backstepping``).
    """
    import datetime as _dt

    from quadcosim.results.report import write_comparison

    sc = prepare(scenario)
    parent = Path(out) / layout.run_folder_name(f"{sc.name}_compare", _dt.datetime.now())
    parent.mkdir(parents=True, exist_ok=False)
    runs = []
    for inner in ("anfis", "backstepping"):
        runs.append(run_scenario(sc, parent, controller=inner, folder_name=inner, **kwargs))
    loaded = [load.load_run(r.folder) for r in runs]
    report = write_comparison(loaded, parent, labels=["anfis", "backstepping"])
    return runs, report


# -- gateway processes ---------------------------------------------------------------------------


def _gateway_command(config: Path, realtime: bool) -> list[str]:
    """Arguments after ``python`` of one gateway process (real time: control lines on stdin)."""
    args = ["-m", "quadcosim.gateway.cli", "--config", str(config)]
    if realtime:
        args += ["--control", "stdin"]
    return args
