"""The run's child processes: started in sessions of their own with their output in log files,
watched, and stopped (SIGINT, then SIGKILL after a grace); they end with the runner whatever
ends it (:mod:`quadcosim.core.lifeline`)."""

from __future__ import annotations

import json
import logging
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from quadcosim.core import lifeline

log = logging.getLogger(__name__)

#: longest wait for a process to be ready [s wall]
READY_TIMEOUT = 60.0


@dataclass
class Proc:
    """A child process of the run: its name, its ``Popen``, its log file and peak memory."""

    name: str
    popen: subprocess.Popen
    log_path: Path
    peak_rss_kb: int = 0

    def tail(self, n: int = 15) -> str:
        """The last ``n`` lines of its log."""
        try:
            lines = self.log_path.read_text(encoding="utf-8", errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(lines[-n:])

    def sample_rss(self) -> None:
        """Note its resident memory now (Linux /proc; elsewhere nothing)."""
        try:
            with open(f"/proc/{self.popen.pid}/status", encoding="ascii") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        self.peak_rss_kb = max(self.peak_rss_kb, int(line.split()[1]))
                        break
        except (OSError, ValueError):
            pass


def describe_exit(rc: int) -> str:
    """``exited with status N`` or ``was killed by signal NAME`` for a return code."""
    if rc < 0:
        try:
            return f"was killed by signal {signal.Signals(-rc).name}"
        except ValueError:
            return f"was killed by signal {-rc}"
    return f"exited with status {rc}"


def start_process(name: str, args: list[str], folder: Path, log_path: Path, stdin: bool = False) -> Proc:
    """Start ``python ARGS`` in ``folder`` (its own session, output to ``log_path``); it ends
    with this process (:mod:`quadcosim.core.lifeline`)."""
    logf = open(log_path, "w", encoding="utf-8")  # noqa: SIM115 (the child holds it)
    env = lifeline.child_environment()  # the child ends if this process dies
    env.setdefault("PYTHONUNBUFFERED", "1")
    try:
        p = subprocess.Popen(
            [sys.executable, *args], cwd=folder, stdout=logf, stderr=subprocess.STDOUT,
            stdin=subprocess.PIPE if stdin else subprocess.DEVNULL, start_new_session=True, env=env,
            text=True,
        )  # fmt: skip
    finally:
        logf.close()
    return Proc(name, p, log_path)


def stop_all(procs: Sequence[Proc], grace: float = 10.0) -> None:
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


def read_json(path: Path) -> dict:
    """A JSON file's content, or {} when it is missing or half written."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}




def wait_ready(gateways: Sequence[Proc], ready_files: Sequence[Path]) -> None:
    """Wait until every gateway has written its ready file (raises StartFailure when one dies)."""
    deadline = time.monotonic() + READY_TIMEOUT
    while True:
        for p in gateways:
            rc = p.popen.poll()
            if rc is not None:
                raise StartFailure(f"{p.name} {describe_exit(rc)} before it was ready:\n{p.tail()}")
        if all(f.exists() for f in ready_files):
            return
        if time.monotonic() > deadline:
            raise StartFailure(f"gateways not ready after {READY_TIMEOUT:g} s")
        time.sleep(0.02)


def wait_status(p: Proc, status_file: Path, phases: Sequence[str]) -> None:
    """Wait until process ``p``'s status file shows one of ``phases``."""
    deadline = time.monotonic() + READY_TIMEOUT
    while read_json(status_file).get("phase") not in phases:
        rc = p.popen.poll()
        if rc is not None:
            raise StartFailure(f"{p.name} process {describe_exit(rc)} before it was ready:\n{p.tail()}")
        if time.monotonic() > deadline:
            raise StartFailure(f"{p.name} not ready after {READY_TIMEOUT:g} s")
        time.sleep(0.02)


class StartFailure(Exception):
    """A process failed while starting (turned into the run's error)."""
