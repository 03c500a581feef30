"""The run's port plan: no two links of a team share a port, and no vehicle sends into another's link."""

from __future__ import annotations

import pytest

from quadcosim.core import ports
from quadcosim.core.schema.scenario import MAX_VEHICLES


@pytest.mark.parametrize("offset", [0, 1234])
def test_no_vehicle_sends_into_another_vehicles_link(offset):
    n = MAX_VEHICLES
    locals_ = [ports.offboard_ports(i, offset)[0] for i in range(n)] + [ports.gcs_local_port(i, offset) for i in range(n)]
    remotes = [ports.offboard_ports(i, offset)[1] for i in range(n)]
    listening = [ports.hil_port(i, offset) for i in range(n)] + [ports.gcs_port(offset), ports.traffic_port(offset)]
    assert len(set(locals_)) == len(locals_)  # every link its own local port
    assert not set(remotes) & set(locals_)  # a vehicle's offboard stream reaches no other vehicle's link
    assert len(set(remotes)) == n and not set(remotes) & set(listening)
    assert ports.offboard_ports(0, offset) == (14580 + offset, 14540 + offset)  # PX4's for the first ten
    assert set(p for _, p in ports.run_ports(n, offset)) >= set(locals_ + remotes)
