"""The end of a results helper process (the drawing child, the tlog writer): its one JSON line, or
a clear error."""

from __future__ import annotations

import json
import subprocess

from quadcosim.results.layout import ResultsError


def child_result(proc: subprocess.Popen, timeout: float | None, doing: str) -> dict:
    """Wait for ``proc`` and return the JSON object of its last stdout line.

    Raises
    ------
    ResultsError
        The child took longer than ``timeout`` [s] (it is killed) or failed (its error output in
        the message); ``doing`` names its job ("drawing the figures").
    """
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()
        raise ResultsError(f"{doing} took more than {timeout:g} s; stopped") from None
    if proc.returncode != 0:
        raise ResultsError(f"{doing} failed (exit {proc.returncode}): {err.strip()[-2000:]}")
    return json.loads(out.strip().splitlines()[-1])


def stop_child(proc: subprocess.Popen) -> None:
    """Stop the child if it still runs (its stdin closed first: a waiting child then ends itself)."""
    if proc.stdin is not None:
        proc.stdin.close()
        proc.stdin = None
    if proc.poll() is None:
        proc.kill()
    proc.communicate()
