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

import logging
import os
import shutil
import signal
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from quadcosim.core import ports
from quadcosim.core.link.numbering import system_id

from quadcosim.results import finish
from quadcosim.results import layout
from quadcosim.results import load

from quadcosim.core import waiting
from quadcosim.gateway.control import MAX_SPEED
from quadcosim.flight.keys import TerminalKeys, key_command
from quadcosim.flight.processes import (
    Proc, StartFailure, describe_exit, read_json, start_process, stop_all, wait_ready, wait_status,
)
from quadcosim.core.schema.gateway import GatewayConfig, InitialState, SensorConfig, VehicleConfig, dump_config
from quadcosim.core.schema.run import RunConfig, dump_run_config
from quadcosim.core.schema.scenario import MAX_VEHICLES, Scenario, TeamVehicle, dump_scenario, load_scenario, replace_in

log = logging.getLogger(__name__)

WORK_DIR = layout.WORK_DIR
#: gateway settings of scenario runs: a long re-send wait keeps lockstep tlogs free of
#: timing-dependent repeats on a loaded machine (re-sends only cover lost answers)
RESEND_AFTER = 1.0
GIVE_UP_AFTER = 30.0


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


def _vehicle_config(scenario: Scenario, index: int) -> VehicleConfig:
    """The gateway's vehicle of scenario vehicle ``index`` (team first, then obstacles)."""
    v = scenario.vehicles[index]
    sysid = system_id(index)  # on the vehicle's HIL link; its files keep the vehicle's number, index + 1
    zero = (0.0, 0.0, 0.0)
    if isinstance(v, TeamVehicle) and v.initial is not None:
        # a start state off the reference: the references still come from position and yaw
        initial = InitialState(position=tuple(a + b for a, b in zip(v.position, v.initial.offset)),
                               euler=v.initial.euler, velocity=v.initial.velocity, rates=v.initial.rates)
    elif isinstance(v, TeamVehicle):
        initial = InitialState(position=v.position, euler=(0.0, 0.0, v.yaw), velocity=zero, rates=zero)
    else:
        x, y = v.waypoints[0]
        initial = InitialState(position=(x, y, -v.altitude), euler=zero, velocity=zero, rates=zero)
    return VehicleConfig(
        instance=index, sysid=sysid, name=v.name, vehicle=v.vehicle, plant=v.plant, initial=initial,
        sensors=SensorConfig(noise=scenario.sensors.noise), wind=scenario.wind,
        disturbances=tuple(d.event() for d in scenario.disturbances if d.vehicle == v.name),
        telemetry=layout.plant_part_path(".", index + 1, v.name),
        tlog=layout.tlog_path(".", index + 1, v.name) if scenario.results.hil_tlog else None,
        telemetry_every=scenario.results.decimation,
    )  # fmt: skip


def _groups(n: int, processes: int) -> list[list[int]]:
    """Vehicle indices dealt out to ``processes`` gateway processes in contiguous groups."""
    processes = max(1, min(int(processes), n))
    return [list(range(n))[k * n // processes:(k + 1) * n // processes] for k in range(processes)]


def gateway_configs(scenario: Scenario, offset: int, processes: int = 1, realtime: bool = False,
                    speed: float = 1.0, fmu: Path | None = None,
                    spin_wait: float = waiting.DEFAULT_SPIN) -> list[GatewayConfig]:  # fmt: skip
    """One :class:`~quadcosim.core.schema.gateway.GatewayConfig` per gateway process (vehicles
    dealt out in contiguous groups).

    Paths are relative to the results folder (the processes' working directory).
    """
    out = []
    for k, group in enumerate(_groups(len(scenario.vehicles), processes)):
        out.append(GatewayConfig(
            vehicles=tuple(_vehicle_config(scenario, i) for i in group),
            mode="realtime" if realtime else "lockstep", speed=speed, dt=scenario.dt, port_offset=offset,
            resend_after=RESEND_AFTER, give_up_after=GIVE_UP_AFTER if not realtime else 3600.0,
            connect_timeout=120.0, epoch_usec=int(round(scenario.epoch_unix * 1e6)), home=scenario.home,
            seed=scenario.seed, end_time=scenario.duration, spin_wait=spin_wait, fmu=fmu,
            odometry=scenario.state_source == "ground_truth",
            ready_file=Path(WORK_DIR) / f"gateway{k}.ready.json", summary_file=Path(WORK_DIR) / f"gateway{k}.summary.json",
            wind=scenario.wind,
        ))  # fmt: skip
    return out


#: the processes' stop grace: a base, plus an allowance per telemetry row flown for closing their
#: files (they only flush their spools now, well under 1 µs a row; 5 µs allowed for a loaded machine)
STOP_GRACE = 10.0
_GRACE_PER_ROW = 5e-6


def stop_grace(scenario: Scenario, flown: float) -> float:
    """Wall seconds the processes get to write their files and exit once asked to stop, for a
    flight of ``flown`` simulated seconds: a long flight's gateway must not be killed while it
    still writes its telemetry."""
    rows = max(0.0, flown) / scenario.dt / scenario.results.decimation * len(scenario.vehicles)
    return STOP_GRACE + _GRACE_PER_ROW * rows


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
        ports.check_offset(len(scenario.vehicles), port_offset)
        return port_offset
    if port_offset in (None, "auto"):
        return ports.free_offset(len(scenario.vehicles))  # the traffic port included
    raise ValueError(f"--port-offset must be an integer >= 0 or 'auto', got {port_offset!r}")


# -- processes ----------------------------------------------------------------------------------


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
    figures: bool = True,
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
        Merge telemetry and write logs, metrics, figures and reports (False: the telemetry
        spools in ``.run/`` and ``timing.json`` only, for benchmarks).
    ground_links : bool
        Give every team vehicle its PX4-style ground-station link (UDP 18570 + i → 14550, and
        the offboard ports; all moved by the offset): ground stations see the team fly.
    figures : bool
        Draw the figures and the animation (False: none; ``quadcosim report RUN`` draws them later).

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
    if ground_links and len(sc.team) > MAX_VEHICLES:
        raise ValueError(f"ground links for a team of {len(sc.team)} vehicles: ground stations tell {MAX_VEHICLES} "
                         f"systems apart on one network; fly at most {MAX_VEHICLES} with ground links, or none")
    offset = resolve_offset(port_offset, sc)
    t_start = time.monotonic()
    folder = _make_folder(Path(out), folder_name, sc)
    flight = _Flight(sc, folder)
    (folder / layout.SCENARIO_FILE).write_text(dump_scenario(sc), encoding="utf-8")
    gw_files = _write_configs(flight, offset, gateway_processes, ground_links)
    status = "done"
    error: str | None = None
    unexpected = False
    previous = _signals_interrupt()
    t_fly = time.monotonic()
    try:
        _launch(flight, gw_files)
        t_fly = time.monotonic()
        if write_results:
            _preload_results(figures)
            finish.prestart(flight.folder, figures)  # the tlog writer and, with figures, the drawing child
        if progress:
            from quadcosim.flight.progress import ProgressBar

            flight.bar = ProgressBar(sc.duration, label=f"{sc.name} ({sc.controller})")
            if sc.mode == "realtime":
                flight.keys = TerminalKeys()
        error = _supervise(flight)
    except StartFailure as exc:
        error = str(exc)
    except KeyboardInterrupt:
        status = "interrupted"
    except BaseException:
        unexpected = True
        finish.cancel_prestarted(flight.folder)
        raise
    finally:
        if flight.keys is not None:
            flight.keys.close()
        t_flown = time.monotonic()
        wall = t_flown - t_fly
        # a second Ctrl-C or a SIGTERM must not leave processes behind or the folder half written
        _ignore_signals()
        stop_all(flight.procs, stop_grace(flight.scenario, float(flight.last.get("t", flight.scenario.duration))))
        if unexpected:
            _restore_signals(previous)
        if flight.bar is not None:
            st = read_json(flight.status_file)
            sim_t, flight_wall = _flight_figures(st, flight.last, wall, "done" if st.get("phase") == "done" else "")
            flight.bar.finish(sim_t, sim_t / flight_wall if flight_wall > 0 else None)
    try:
        if error is not None:
            status = "failed"
        return _finish(flight, status, error, write_results and figures, write_results, wall,
                       (t_start, t_flown), len(gw_files))  # fmt: skip
    finally:
        _restore_signals(previous)


@dataclass
class _Flight:
    """The processes of one run's flight and what the supervisor has seen of it."""

    scenario: Scenario
    folder: Path
    gateways: list[Proc] = field(default_factory=list)
    controller: Proc | None = None
    pilots: list[Proc] = field(default_factory=list)
    #: the controller process's latest status (``t`` [s], ``steps``, ``phase`` …)
    last: dict = field(default_factory=dict)
    bar: object | None = None
    keys: TerminalKeys | None = None

    @property
    def work(self) -> Path:
        """The private work folder (configs, logs, status)."""
        return self.folder / WORK_DIR

    @property
    def status_file(self) -> Path:
        return self.work / "status.json"

    @property
    def procs(self) -> list[Proc]:
        return [*self.gateways, *([self.controller] if self.controller is not None else []), *self.pilots]

    def start(self, name: str, args: list[str], stdin: bool = False) -> Proc:
        return start_process(name, args, self.folder, self.work / f"{name}.log", stdin=stdin)


def _make_folder(out: Path, folder_name: str | None, sc: Scenario) -> Path:
    """The run's results folder with its subfolders and its private work folder."""
    if folder_name:
        folder = out / folder_name
        if folder.exists():
            raise ValueError(f"results folder {folder} exists already; choose another name or remove it")
        for sub in layout.RESULT_DIRS:
            (folder / sub).mkdir(parents=True)
    else:
        folder = layout.create_run_folder(out, sc.name)
    folder = folder.resolve()
    (folder / WORK_DIR).mkdir()
    return folder


def _write_configs(flight: _Flight, offset: int, gateway_processes: int, ground_links: bool) -> list[Path]:
    """Write each gateway process's config and the controller processes' run config into the
    work folder; return the gateway configs' paths."""
    from quadcosim.fmu.build import ensure_fmu

    sc = flight.scenario
    fmu = ensure_fmu()  # built once here, not by every gateway process at once
    n_gateways = len(_groups(len(sc.vehicles), gateway_processes))
    # the gateways and the team spin when each has a core; the obstacle pilots (a small share of
    # the work, their UAVs stepped apart from the team's) only when every process has one
    spin = lockstep_spin(n_gateways + 1)
    pilot_spin = lockstep_spin(n_gateways + 1 + (1 if sc.moving_obstacles else 0))
    gw_files = []
    for k, cfg in enumerate(gateway_configs(sc, offset, gateway_processes, sc.mode == "realtime", sc.speed,
                                            fmu=Path(fmu), spin_wait=spin)):  # fmt: skip
        path = flight.work / f"gateway{k}.toml"
        path.write_text(dump_config(cfg), encoding="utf-8")
        gw_files.append(path)
    run_cfg = RunConfig(
        scenario=layout.SCENARIO_FILE, port_offset=offset, traffic_port=traffic_port(offset),
        controller=sc.controller, spool_dir=WORK_DIR, status_file=f"{WORK_DIR}/status.json",
        frame_timeout=GIVE_UP_AFTER if sc.mode == "lockstep" else 3600.0, ground_links=ground_links,
        spin_wait=spin, pilot_spin_wait=pilot_spin,
    )  # fmt: skip
    (flight.work / "run.toml").write_text(dump_run_config(run_cfg), encoding="utf-8")
    return gw_files


def _launch(flight: _Flight, gw_files: Sequence[Path]) -> None:
    """Start the gateways and the controller, wait until the gateways listen, then start the
    obstacle pilots.

    The controller starts with the gateways, not after them: its HIL clients retry until their
    gateway listens, so both processes' start-ups (interpreter, imports, the FMU) overlap.
    """
    realtime = flight.scenario.mode == "realtime"
    for k, path in enumerate(gw_files):
        flight.gateways.append(flight.start(f"gateway{k}", _gateway_command(path.relative_to(flight.folder), realtime),
                                            stdin=realtime))  # fmt: skip
    run_toml = f"{WORK_DIR}/run.toml"
    flight.controller = flight.start("controller", ["-m", "quadcosim.controller.autopilot.team_flight", "--config", run_toml])
    wait_ready(flight.gateways, [flight.work / f"gateway{k}.ready.json" for k in range(len(gw_files))])
    if flight.scenario.moving_obstacles:
        # the team must listen for broadcasts before the first one goes out
        wait_status(flight.controller, flight.status_file, ("connecting", "flying"))
        flight.pilots.append(flight.start("obstacle_pilot",
                                          ["-m", "quadcosim.controller.autopilot.obstacle_pilots", "--config", run_toml]))


def _finish(flight: _Flight, status: str, error: str | None, figures: bool, write_results: bool, wall: float,
            clock: tuple[float, float], n_gateways: int) -> RunResult:  # fmt: skip
    """After the processes have stopped: the results (also of a partial flight), ``timing.json``,
    the work folder removed after a good run; raises RunError for a failed one."""
    sc, folder = flight.scenario, flight.folder
    st = read_json(flight.status_file)
    sim_t, flight_wall = _flight_figures(st, flight.last, wall, status)
    report = None
    t_results = time.monotonic()
    try:
        if write_results:
            report = finish.finish_run(folder, [(i + 1, v.name) for i, v in enumerate(sc.vehicles)],
                                       status="failed" if error is not None else status, figures=figures)
    except Exception as exc:  # noqa: BLE001 - partial data must not hide the run's own error
        log.error("writing the results of %s failed: %s", folder, exc)
        if error is None and status == "done":
            error = f"the flight finished but its results could not be written: {exc}"
            status = "failed"
    done = time.monotonic()
    timing = _timing(sc, st, wall, sim_t, flight.procs, n_gateways, done - clock[0])
    timing["peak_rss_mb"].update(finish.helper_peak_rss(folder))  # the drawing process, if any
    # the end of a run as a user waits for it: the processes closing their files, then the results
    timing["stop_wall_time_s"] = t_results - clock[1]
    timing["results_wall_time_s"] = done - t_results
    layout.write_timing(folder, wall_time_s=flight_wall, sim_time_s=sim_t, process_wall_time_s=wall, **timing)
    if status == "done" and write_results:
        shutil.rmtree(flight.work, ignore_errors=True)
    if error is not None:
        raise RunError(f"{error}\npartial results (t = {sim_t:.2f} s of {sc.duration:g} s flown) are in {folder}", folder)
    return RunResult(folder, read_json(folder / layout.TIMING_FILE), status, report)


def _flight_figures(st: dict, last: dict, wall: float, status: str) -> tuple[float, float]:
    """Simulated time flown [s] and the flight's wall time [s], as ``timing.json`` and the
    progress bar's last line give them.

    The real-time factor is that of the flight: from the controller's first exchange to its
    last answer (as a simulator's is measured while it runs), from the controller's final
    status; for a flight that did not end as planned, the processes' wall time. Starting the
    processes, connecting and writing the files are apart: ``process_wall_time_s`` (from
    starting the controller process to its exit) and ``total_wall_time_s`` (the whole command).
    """
    done = st.get("phase") == "done"
    sim_t = float(st.get("t", 0.0)) if done else float(last.get("t", st.get("t", 0.0)) or 0.0)
    team = st.get("timing", {}).get("wall") if isinstance(st.get("timing"), dict) else None
    flight_wall = float(team) if isinstance(team, (int, float)) and team > 0 and status == "done" else wall
    return sim_t, flight_wall


#: what writing the results imports: loaded while the run flies, not after it
_RESULT_MODULES = ("pyarrow.parquet", "quadcosim.results.finish", "quadcosim.results.metrics",
                   "quadcosim.results.gcs_tlog", "quadcosim.results.ulog", "quadcosim.results.report")
_FIGURE_MODULES = ("quadcosim.results.figures", "quadcosim.results.animation")


def _preload_results(figures: bool) -> None:
    """Import the results' modules on a background thread while the run flies: the runner only
    watches then, and in lockstep the flying processes leave a core idle while they wait for
    each other, so the half second of imports leaves the end of the run."""
    import importlib

    names = _RESULT_MODULES + (_FIGURE_MODULES if figures else ())

    def load() -> None:
        for name in names:
            try:
                importlib.import_module(name)
            except Exception:  # noqa: BLE001 - the results step imports it again and reports
                return

    threading.Thread(target=load, name="preload-results", daemon=True).start()


def _on_term(signum, frame):  # noqa: ARG001
    raise KeyboardInterrupt


def _signals_interrupt():
    """During the flight SIGTERM stops the run as Ctrl-C does (main thread only); returns what to restore."""
    if threading.current_thread() is not threading.main_thread():
        return None
    return {signal.SIGINT: signal.getsignal(signal.SIGINT), signal.SIGTERM: signal.signal(signal.SIGTERM, _on_term)}


def _ignore_signals() -> None:
    """While the processes stop and the results are written, SIGINT and SIGTERM wait."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _restore_signals(previous) -> None:
    if previous is not None:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _supervise(flight: _Flight) -> str | None:
    """Wait for the flight to end, showing its progress and forwarding the terminal's keys;
    return an error message if a process failed."""
    rss_next = 0.0
    speed = flight.scenario.speed
    paused = False
    last = flight.last
    while True:
        now = time.monotonic()
        if now >= rss_next:
            rss_next = now + 0.5
            for p in flight.procs:
                if p.popen.poll() is None:
                    p.sample_rss()
        last.update(read_json(flight.status_file))
        for p in flight.procs:
            rc = p.popen.poll()
            if rc is not None and rc != 0:
                kind = "" if p in flight.gateways else " process"
                return f"{p.name}{kind} {describe_exit(rc)} at t ≈ {float(last.get('t', 0.0)):.2f} s:\n{p.tail()}"
        if flight.controller.popen.poll() == 0 and all(p.popen.poll() is not None for p in flight.pilots):
            return None
        if flight.bar is not None:
            flight.bar.update(float(last.get("t", 0.0)))
        if flight.keys is not None:
            for ch in flight.keys.read():
                cmd, speed, paused = key_command(ch, speed, paused, MAX_SPEED)
                if cmd is None:
                    continue
                for g in flight.gateways:
                    try:
                        g.popen.stdin.write(cmd + "\n")
                        g.popen.stdin.flush()
                    except (OSError, ValueError):
                        pass
                if flight.bar is not None:
                    flight.bar.note = "PAUSED" if paused else f"speed x{speed:g}"
        time.sleep(0.05)


def _timing(sc: Scenario, st: dict, wall: float, sim_t: float, procs: Sequence[Proc], n_gw: int, total: float) -> dict:
    team = st.get("timing", {}) if isinstance(st.get("timing"), dict) else {}
    rss = {p.name: round(p.peak_rss_kb / 1024.0, 1) for p in procs}
    rss["runner"] = round(_own_peak_rss_kb() / 1024.0, 1)
    n = len(sc.vehicles)
    steps = int(team.get("steps", 0))
    flying = sum(v for k, v in rss.items() if k != "runner")
    return {
        "steps": steps,
        "n_vehicles": n,
        "gateway_processes": n_gw,
        "per_step_us": (1e6 * wall / steps) if steps else None,
        "controller": team,
        "peak_rss_mb": rss,
        "rss_mb_per_vehicle": round(flying / n, 1) if n else None,
        "total_wall_time_s": total,
        # the obstacles' traffic as the team received it (forged reports dropped, re-requests)
        "traffic": st.get("traffic", {}),
    }


def _own_peak_rss_kb() -> float:
    """This process's peak resident set size [kB] (Linux reports kB, macOS bytes)."""
    import resource
    import sys

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 1024.0 if sys.platform == "darwin" else float(peak)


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
