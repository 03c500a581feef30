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


def test_a_killed_process_leaves_no_extracted_fmu_behind(fmu_path, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import tempfile

    from quadcosim.gateway.plant import EXTRACT_ROOT

    temp = tempfile.gettempdir()
    before = set(os.listdir(temp))
    script = ("from quadcosim.gateway.plant import Plant\n"
              f"plants = [Plant({str(fmu_path)!r}) for _ in range(3)]\n"
              "print('ok', flush=True)\nimport time; time.sleep(60)\n")  # fmt: skip
    p = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "ok"
    p.send_signal(signal.SIGKILL)
    p.wait()
    new = set(os.listdir(temp)) - before - {EXTRACT_ROOT.name}
    assert not new, f"left in {temp}: {sorted(new)}"
    assert len([d for d in EXTRACT_ROOT.iterdir() if "." not in d.name]) >= 1  # the one shared extraction
