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


@pytest.mark.parametrize("n", [3, 100, MAX_VEHICLES, 1000])
def test_a_free_offset_keeps_every_port_out_of_the_ephemeral_range(n):
    # an outgoing connection (the controller's clients retrying while their gateway starts)
    # takes its local port from that range: it could take a port the run is about to listen on
    import random

    rng = random.Random(n)
    for _ in range(20):
        offset = ports.free_offset(n, rng=rng)
        assert ports.outside_ephemeral(n, offset), offset
