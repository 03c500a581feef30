"""Spoofed obstacle reports, reproduced for real: while paper scenario 2 (moving obstacles) flies,
another local process floods the team's traffic port with GLOBAL_POSITION_INT reports placing
both UAVs 10 km away, for every time stamp the team will ask for. The team takes reports only
from each obstacle's own socket, so it still keeps its distance, and says how many it dropped."""

from __future__ import annotations

import json
import socket
import threading
import time

from quadcosim.core import ports
from quadcosim.core.geo import Home
from quadcosim.core.link.framing import Encoder
from quadcosim.core.link.messages import encode_global_position_int
from quadcosim.core.schema.scenario import load_scenario
from quadcosim.flight.runner import run_scenario


def test_forged_obstacle_reports_do_not_blind_the_team(tmp_path, scenarios_dir):
    sc = load_scenario(scenarios_dir / "paper_scenario2_moving.toml")
    offset = ports.free_offset(len(sc.vehicles))
    home = Home(sc.home.lat, sc.home.lon, sc.home.alt)
    n_team = len(sc.team)
    forgers = {n_team + k + 1: Encoder(n_team + k + 1, 1) for k in range(len(sc.moving_obstacles))}
    stop = threading.Event()
    sent = [0]

    def spoof() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            stamps = range(0, int(sc.duration * 1000) + 1, 100)
            while not stop.is_set() and sent[0] < 200_000:  # bounded
                time.sleep(0.05)  # a sweep of every stamp 20 times a second
                for ms in stamps:
                    for sysid, enc in forgers.items():
                        s.sendto(encode_global_position_int(enc, ms * 1000, (10_000.0, 10_000.0, -10.0), (0, 0, 0), 0.0, home),
                                 ("127.0.0.1", ports.traffic_port(offset)))  # fmt: skip
                        sent[0] += 1
                    if stop.is_set():
                        return

    spoofer = threading.Thread(target=spoof, daemon=True)
    spoofer.start()
    try:
        result = run_scenario(sc, tmp_path, port_offset=offset, progress=False)
    finally:
        stop.set()
        spoofer.join(10.0)
    metrics = json.loads((result.folder / "metrics.json").read_text(encoding="utf-8"))
    assert result.status == "done" and sent[0] > 1000
    # the clean run keeps 11.5 m from the UAVs (protected distance 10 m); blinded, it came within 0.5 mm
    assert metrics["obstacles"]["min_distance_m"] > sc.avoidance.protected_distance
    assert result.timing["traffic"]["forged"] > 0
