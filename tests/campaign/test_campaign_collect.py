"""Metrics read from a run's files: paths, '*' with a reduction, {scenario key} placeholders, and
NaN where a path leads nowhere."""

from __future__ import annotations

import json
import math

from quadcosim.campaign.collect import collect, lookup
from quadcosim.campaign.schema import Metric

METRICS = {
    "disturbances": [{"vehicle": "follower1", "rejection_time_s": 1.5, "peak_error_m": None}],
    "formation": {"followers": {"follower1": {"rmse_m": 0.1}, "follower2": {"rmse_m": 0.3}}},
    "vehicles": {"leader": {"control_effort": {"rotor": 10.0}}, "follower1": {"control_effort": {"rotor": 12.0}}},
}


def _metric(**kw) -> Metric:
    return Metric.model_validate(kw)


def test_paths_wildcards_and_placeholders(tmp_path):
    (tmp_path / "metrics.json").write_text(json.dumps(METRICS))
    (tmp_path / "timing.json").write_text(json.dumps({"real_time_factor": 31.5}))
    scenario = {"disturbances": [{"vehicle": "follower1"}]}
    got = collect(tmp_path, [
        _metric(name="rt", path="disturbances[0].rejection_time_s"),
        _metric(name="peak", path="disturbances[0].peak_error_m"),
        _metric(name="rmse", path="formation.followers.*.rmse_m", reduce="mean"),
        _metric(name="worst", path="formation.followers.*.rmse_m", reduce="max"),
        _metric(name="effort", path="vehicles.{disturbances[0].vehicle}.control_effort.rotor"),
        _metric(name="team_effort", path="vehicles.*.control_effort.rotor", reduce="sum"),
        _metric(name="rtf", path="real_time_factor", source="timing"),
        _metric(name="nothing", path="disturbances[3].rejection_time_s"),
    ], scenario)
    assert got["rt"] == 1.5 and got["rmse"] == 0.2 and got["worst"] == 0.3
    assert got["effort"] == 12.0 and got["team_effort"] == 22.0 and got["rtf"] == 31.5
    assert math.isnan(got["peak"]) and math.isnan(got["nothing"])  # null, and no such entry


def test_lookup_skips_what_is_not_a_number():
    assert lookup({"a": [1, True, "x", None, 2.5]}, "a.*") == [1.0, 2.5]
    assert lookup({"a": {"b": 1}}, "a.c") == []
