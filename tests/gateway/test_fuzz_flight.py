"""Property: garbage interleaved with the autopilot's frames never changes the flight."""

from __future__ import annotations

from hover_autopilot import HoverAutopilot, HoverLaw
from gateway_support import GatewayThread, make_config
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadcosim.core.ports import free_offset

END = 0.2  # s: 50 lockstep steps per example


def _flight(fmu_path, tmp, garbage=None):
    cfg = make_config(free_offset(1), tmp, end_time=END, resend_after=0.01)

    def rewrite(step, frame):
        if garbage is None or step not in garbage:
            return frame
        before, after = garbage[step]
        return before + frame + after

    g = GatewayThread(cfg, fmu_path)
    ap = HoverAutopilot(port=cfg.vehicles[0].port(cfg.port_offset), law=HoverLaw(z_ref=-5.3), before_answer=rewrite)
    ap.connect()
    ap.fly(until_t=10.0)
    ap.close()
    return g.join()["vehicles"][0], (tmp / "telemetry.csv").read_bytes()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(garbage=st.dictionaries(st.integers(0, 45), st.tuples(st.binary(max_size=120), st.binary(max_size=120)), max_size=12))
def test_garbage_between_frames_leaves_the_flight_bit_identical(fmu_path, tmp_path_factory, garbage):
    clean, clean_csv = _flight(fmu_path, tmp_path_factory.mktemp("clean"))
    fuzzed, fuzzed_csv = _flight(fmu_path, tmp_path_factory.mktemp("fuzz"), garbage)
    assert fuzzed["counters"]["steps"] == clean["counters"]["steps"] == 50
    assert fuzzed_csv == clean_csv
    assert fuzzed["state"] == clean["state"]
    if any(b or a for b, a in garbage.values()):
        p = fuzzed["parser"]
        assert p["bytes_skipped"] + p["bad_crc"] + p["truncated"] + p["unknown_id"] + p["bad_header"] > 0
