"""Fixtures of the gateway tests: the real FMU, and a gateway served from a thread on loopback."""

from __future__ import annotations

import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))

from quadcosim.gateway.config import GatewayConfig, config_from_mapping  # noqa: E402
from quadcosim.gateway.server import serve  # noqa: E402


@pytest.fixture(scope="session")
def fmu_path() -> Path:
    from quadcosim.fmu.build import ensure_fmu

    return ensure_fmu()


class GatewayThread:
    """``serve(config)`` in a thread; ``join()`` returns its summary or re-raises its error."""

    def __init__(self, config: GatewayConfig, fmu_path: Path) -> None:
        self.config = config
        self.stop = threading.Event()
        self.ready = threading.Event()
        self.summary: dict | None = None
        self.error: BaseException | None = None
        self.thread = threading.Thread(target=self._run, args=(fmu_path,), daemon=True)
        self.thread.start()
        if not self.ready.wait(30.0) and self.error is None:
            raise RuntimeError("gateway did not become ready")
        if self.error is not None:
            raise self.error

    def _run(self, fmu_path: Path) -> None:
        try:
            self.summary = serve(self.config, fmu_path, stop=self.stop, on_ready=lambda info: self.ready.set())
        except BaseException as exc:  # handed to the test in join()
            self.error = exc
            self.ready.set()

    def join(self, timeout: float = 60.0) -> dict:
        self.thread.join(timeout)
        if self.thread.is_alive():
            self.stop.set()
            self.thread.join(10.0)
            raise AssertionError("gateway did not finish in time")
        if self.error is not None:
            raise self.error
        return self.summary


def make_config(port_offset: int, tmp: Path | None = None, end_time: float = 1.0, z0: float = -5.0, **gateway) -> GatewayConfig:
    """One vehicle hovering at ``z0`` [m NED], lockstep, ending at ``end_time`` [s]."""
    vehicle = {"instance": 0, "name": "v0", "initial": {"position": [0.0, 0.0, z0]}}
    if tmp is not None:
        vehicle["telemetry"] = str(tmp / "telemetry.csv")
        vehicle["tlog"] = str(tmp / "link.tlog")
    g = {"port_offset": port_offset, "end_time": end_time, "resend_after": 0.02, "give_up_after": 5.0, "connect_timeout": 20.0}
    g.update(gateway)
    return config_from_mapping({"gateway": g, "vehicle": [vehicle]})


@pytest.fixture
def gateway(fmu_path: Path) -> Iterator:
    """Factory: ``gateway(config)`` starts a served gateway; every one is stopped at the end."""
    started: list[GatewayThread] = []

    def start(config: GatewayConfig) -> GatewayThread:
        g = GatewayThread(config, fmu_path)
        started.append(g)
        return g

    yield start
    for g in started:
        g.stop.set()
        g.thread.join(10.0)
