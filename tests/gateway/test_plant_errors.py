"""The FMU's own reason reaches the user: a parameter the FMU refuses raises PlantError with the
FMU's log line, not an unrelated exception of the wrapper."""

from __future__ import annotations

import pytest

from quadcosim.gateway.plant import Plant, PlantError


@pytest.mark.parametrize(("name", "value", "reason"), [
    ("m", 0.0, "the mass must be > 0"),
    ("dt_internal", 0.0, "dt_internal"),
])  # fmt: skip
def test_a_refused_parameter_raises_plant_error_with_the_fmus_reason(fmu_path, name, value, reason):
    with pytest.raises(PlantError, match=reason) as info:
        with Plant(fmu_path, {name: value}) as p:
            p.step(0.004)
    assert info.value.function.startswith("fmi2")  # the FMI call that failed is named
