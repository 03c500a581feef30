"""A UDP flood of the ground-link ports during a real-time flight, reproduced for real on loopback:
64 KB datagrams at every vehicle's ground-station and offboard ports for seconds. The team's
control loop keeps its pace (input per step is bounded), so no vehicle loses its commands and
the formation holds its altitude."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

from quadcosim.core import ports
from quadcosim.core.schema.scenario import load_scenario, replace_in
from quadcosim.results.load import load_run
from quadcosim.flight.runner import run_scenario


def test_a_flood_of_the_ground_links_does_not_starve_the_team(tmp_path, scenarios_dir):
    sc = replace_in(load_scenario(scenarios_dir / "paper_scenario1.toml"), duration=6.0)
    offset = ports.free_offset(len(sc.vehicles))
    targets = []
    for i in range(len(sc.team)):
        targets.append(ports.gcs_local_port(i, offset))
        targets.append(ports.offboard_ports(i, offset)[0])
    # another process on the host: a bounded loop of 64 KB datagrams at every ground-link port
    script = ("import os, socket, time\n"
              "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); payload = os.urandom(65000)\n"
              f"ports = {targets!r}; end = time.monotonic() + 30.0; n = 0\n"
              "while time.monotonic() < end and n < 2_000_000:\n"
              "    for p in ports:\n"
              "        try:\n"
              "            s.sendto(payload, ('127.0.0.1', p)); n += 1\n"
              "        except OSError:\n"
              "            pass\n")  # fmt: skip
    flooder = subprocess.Popen([sys.executable, "-c", script])
    try:
        result = run_scenario(sc, tmp_path, port_offset=offset, realtime=True, ground_links=True, progress=False)
    finally:
        flooder.kill()
        flooder.wait()
    assert result.status == "done"
    run = load_run(result.folder)
    for v in run.team():
        z = v.data["z"]
        # held at 10 m (NED z = -10) the whole flight: before, the motors were cut and the leader fell
        assert np.max(np.abs(z + 10.0)) < 0.5, (v.name, float(np.min(z)), float(np.max(z)))
