"""The controller and reference FMUs: their :class:`~quadcosim.fmu.build.ModelSpec`, their build,
and the repacking of a controller FMU with a user's own ANFIS systems.

Both are FMI 2.0 co-simulation FMUs built by the plant's builder (:func:`quadcosim.fmu.build.ensure_fmu`)
around the same generic FMI layer (``fmu/fmi2_cosim.c``); their C sources are copied into the
FMU's ``sources/`` folder, so each rebuilds from itself.

``QuadrotorController`` (:data:`CONTROLLER`)
    One vehicle's cascade, the paper's controller: ``native/cascade.c`` (the same file the
    Python controller flies compiled) bound by ``controller_model.c``; variables in
    :mod:`~quadcosim.exchange.controller_variables`. doStep(tc, h) runs one cascade step with
    dt = h on the inputs set before the call (the plant's state and the reference at tc); the
    rotor commands are the outputs after the call. A Gauss-Seidel master that steps the
    reference, then the controller, then the plant reproduces ``quadcosim run``'s lockstep
    loop; a Jacobi master (libcosim's fixed-step algorithm) delays the commands by one step.
``FormationReference`` (:data:`REFERENCE`)
    One vehicle's reference of the paper's free flight (scenario 1), TeamPlanner's numbers;
    variables in :mod:`~quadcosim.exchange.reference_variables`.

A user's own ANFIS systems: put ``anfis_roll``, ``anfis_pitch``, ``anfis_yaw`` files — MATLAB
``.fis`` text (:func:`quadcosim.controller.laws.fis_io.save_fis`, MATLAB's ``writefis``) or the
package's JSON (:func:`~quadcosim.controller.laws.fis_io.save_json`) — into the FMU's
``resources/`` folder: :func:`with_fis` writes such a copy (or unzip the FMU, add the files
under ``resources/``, zip it again). At instantiation they replace the parameters' start values
(the ``modelDescription.xml`` keeps the shipped ones); values the master sets still override
them. Any of the three may be left out (that channel keeps the shipped system); each must have
the FMU's ``anfis.n_mf`` MFs per input (initialization fails naming the file otherwise).

Example
-------
>>> from quadcosim.exchange.specs import ensure_exchange_fmus
>>> paths = ensure_exchange_fmus()  # builds them first if missing or stale (needs gcc)
>>> sorted(p.name for p in paths.values())
['FormationReference.fmu', 'QuadrotorController.fmu']
"""

from __future__ import annotations

import shutil
import tempfile
import zipfile
from pathlib import Path

from quadcosim.controller.laws.anfis_controller import CHANNELS, DEFAULT_DATA_DIR
from quadcosim.exchange import controller_variables, reference_variables
from quadcosim.fmu.build import ModelSpec, ensure_fmu

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent.parent
NATIVE = ROOT / "native"
LAWS = ROOT / "controller" / "laws"

#: the controller FMU of one vehicle (see the module docstring)
CONTROLLER = ModelSpec(
    identifier="QuadrotorController",
    description="One quadrotor's control cascade of the cooperative backstepping-ANFIS paper: integral-backstepping "
                "(PID-like) position loop, ANFIS or backstepping attitude loop (parameter inner), plus-layout mixer; "
                "NED world, FRD body, SI units",
    variables=controller_variables.VARIABLES,
    sources=(NATIVE / "cascade.c", HERE / "anfis_resources.c", HERE / "controller_model.c"),
    headers=(NATIVE / "cascade.h", NATIVE / "pyfloat.h", HERE / "anfis_resources.h"),
    # what the variable table's start values come from
    hashed=(HERE / "controller_variables.py", LAWS / "position.py", LAWS / "backstepping.py", LAWS / "attitude.py",
            LAWS / "params.py", *(DEFAULT_DATA_DIR / f"anfis_{ch}.json" for ch in CHANNELS)),
    units=controller_variables.UNITS,
    default_experiment=(0.0, 10.0, 0.004),
)

#: the free-flight formation reference of one vehicle (see the module docstring)
REFERENCE = ModelSpec(
    identifier="FormationReference",
    description="One vehicle's reference of the paper's free flight (scenario 1): the leader's straight path with "
                "the smooth speed profile, the follower's join into its formation slot and the slot, NED, SI units",
    variables=reference_variables.VARIABLES,
    sources=(HERE / "reference_model.c",),
    headers=(NATIVE / "pyfloat.h",),
    hashed=(HERE / "reference_variables.py",),
    units=reference_variables.UNITS,
    default_experiment=(0.0, 60.0, 0.004),
)


def ensure_exchange_fmus(force: bool = False) -> dict[str, Path]:
    """Up-to-date controller and reference FMUs, built first when missing or stale.

    Parameters
    ----------
    force : bool
        Rebuild even when up to date.

    Returns
    -------
    dict
        ``{"controller": QuadrotorController.fmu, "reference": FormationReference.fmu}``
        (in ``fmu/build/`` or the user cache folder, see :func:`quadcosim.fmu.build.build_dir`).

    Raises
    ------
    quadcosim.fmu.build.BuildError
        When no compiler is available or compilation fails.
    """
    return {"controller": ensure_fmu(force=force, spec=CONTROLLER),
            "reference": ensure_fmu(force=force, spec=REFERENCE)}


def with_fis(fmu: str | Path, folder: str | Path, out: str | Path) -> Path:
    """A copy of controller FMU ``fmu`` at ``out`` with the ANFIS systems of ``folder`` as resources.

    Parameters
    ----------
    fmu : path
        A ``QuadrotorController.fmu``.
    folder : path
        Holds ``anfis_roll``, ``anfis_pitch`` and/or ``anfis_yaw`` as ``.fis`` or ``.json``
        (at most one file per channel).
    out : path
        The FMU to write (replaced when it exists; may not be ``fmu`` itself).

    Returns
    -------
    pathlib.Path
        ``out``.

    Raises
    ------
    ValueError
        When ``folder`` holds none of the files, or both formats of one channel.
    """
    fmu, folder, out = Path(fmu), Path(folder), Path(out)
    if out.resolve() == fmu.resolve():
        raise ValueError(f"with_fis: out must differ from the FMU it copies ({fmu})")
    found: list[Path] = []
    for ch in CHANNELS:
        files = [folder / f"anfis_{ch}.{ext}" for ext in ("fis", "json") if (folder / f"anfis_{ch}.{ext}").is_file()]
        if len(files) > 1:
            raise ValueError(f"{folder} holds both anfis_{ch}.fis and anfis_{ch}.json: keep one")
        found += files
    if not found:
        raise ValueError(f"{folder} holds no anfis_roll/anfis_pitch/anfis_yaw .fis or .json file")
    replaced = {f"resources/anfis_{ch}.{ext}" for ch in CHANNELS for ext in ("fis", "json")}
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=out.parent, prefix=".fmu-", suffix=".tmp", delete=False) as tmp:
        partial = Path(tmp.name)
    try:
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                if info.filename not in replaced:
                    dst.writestr(info, src.read(info.filename))
            for path in found:
                dst.write(path, f"resources/{path.name}")
        shutil.move(partial, out)
    finally:
        partial.unlink(missing_ok=True)
    return out
