"""tlogs replay in pymavlink, stamped epoch + simulation time."""

from __future__ import annotations

from collections import Counter

import pytest
from hover_autopilot import HoverAutopilot
from gateway_support import make_config
from pymavlink import mavutil

from quadcosim.gateway.tlog import TlogWriter


def test_tlog_of_a_flight_replays_in_pymavlink_with_scenario_time_stamps(gateway, port_offset, tmp_path):
    epoch = 1_700_000_000_000_000
    cfg = make_config(port_offset, tmp_path, end_time=0.5, epoch_usec=epoch)
    g = gateway(cfg)
    ap = HoverAutopilot(port=cfg.vehicles[0].port(cfg.port_offset))
    ap.connect()
    ap.fly(until_t=5.0)
    ap.close()
    g.join()
    log = mavutil.mavlink_connection(str(tmp_path / "link.tlog"))
    counts: Counter = Counter()
    while (msg := log.recv_match()) is not None:
        counts[msg.get_type()] += 1
        if msg.get_type() in ("HIL_SENSOR", "HIL_STATE_QUATERNION", "HIL_ACTUATOR_CONTROLS"):
            # every record is stamped with the sim time of the frame it belongs to
            assert msg._timestamp == pytest.approx((epoch + msg.time_usec) * 1e-6, abs=1e-6)
            assert msg.get_srcSystem() == 1
    assert counts == {"HIL_SENSOR": 126, "HIL_STATE_QUATERNION": 126, "HIL_ACTUATOR_CONTROLS": 125, "HIL_GPS": 6, "HEARTBEAT": 1}


def test_tlog_writer_records_are_stamp_then_frame(tmp_path):
    with TlogWriter(tmp_path / "sub" / "x.tlog", epoch_usec=5) as w:
        w.write(10, b"\xfd\x01")
    assert (tmp_path / "sub" / "x.tlog").read_bytes() == (15).to_bytes(8, "big") + b"\xfd\x01"
