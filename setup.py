"""The compiled parts of quadcosim, built by ``pip install -e .`` (the Makefile's install).

Everything else is in pyproject.toml; this file only adds the C extensions and the step that
writes their MAVLink headers: pymavlink's own generator (``pymavlink.generator.mavgen``,
language C, wire protocol 2.0) run on the ``common.xml`` that pymavlink ships, into
``build/mavlink_c`` (never committed). The extensions are compiled without floating-point
contraction or reassociation, so they compute what the Python reference computes, bit for bit.
"""

from __future__ import annotations

import os
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent
NATIVE = ROOT / "native"
GENERATED = ROOT / "build" / "mavlink_c"


def generate_mavlink_headers(out: Path = GENERATED) -> Path:
    """Write the MAVLink 2 C headers of pymavlink's ``common.xml`` into ``out`` (once per
    pymavlink version: a stamp file names the version they came from); return ``out``."""
    import pymavlink
    from pymavlink.generator import mavgen

    version = getattr(pymavlink, "__version__", "") or _distribution_version("pymavlink")
    xml = Path(pymavlink.__file__).resolve().parent / "dialects" / "v20" / "common.xml"
    stamp = out / "GENERATED_FROM"
    wanted = f"pymavlink {version} {xml.name}\n"
    if (out / "common" / "mavlink.h").is_file() and stamp.is_file() and stamp.read_text() == wanted:
        return out
    out.mkdir(parents=True, exist_ok=True)
    opts = mavgen.Opts(str(out), wire_protocol="2.0", language="C",
                       validate=False)
    if not mavgen.mavgen(opts, [str(xml)]):
        raise RuntimeError(f"pymavlink's generator failed on {xml}")
    stamp.write_text(wanted)
    return out


def _distribution_version(name: str) -> str:
    from importlib.metadata import version

    return version(name)


class BuildWithMavlink(build_ext):
    """build_ext that first generates the MAVLink headers the extensions include."""

    def run(self) -> None:
        generate_mavlink_headers()
        super().run()


FLAGS = ["-O2", "-ffp-contract=off", "-fno-fast-math", "-Wno-address-of-packed-member", "-Wno-unused-function"]
if os.name == "nt":  # MSVC: strict floating point, no contraction
    FLAGS = ["/O2", "/fp:strict"]
INCLUDE = [str(NATIVE), str(GENERATED)]


def _ext(name: str, *sources: str) -> Extension:
    return Extension(name, sources=[str((NATIVE / s).relative_to(ROOT)) for s in sources], include_dirs=INCLUDE,
                     extra_compile_args=FLAGS, libraries=[] if os.name == "nt" else ["m"])


setup(
    ext_modules=[
        _ext("quadcosim.core.link._codec", "codec_module.c", "hil_codec.c"),
        _ext("quadcosim.gateway._gateway", "gateway_module.c", "hil_codec.c"),
        _ext("quadcosim.controller.laws._cascade", "cascade_module.c", "cascade.c"),
        _ext("quadcosim.controller.autopilot._team", "team_module.c", "hil_codec.c"),
        _ext("quadcosim.controller.groundstation._gcs", "gcs_module.c", "hil_codec.c"),
    ],
    cmdclass={"build_ext": BuildWithMavlink},
)
