"""quadcosim: co-simulation of cooperative quadrotors.

The Python interface (:mod:`quadcosim.api`)::

    import quadcosim
    run = quadcosim.run("scenarios/paper_scenario1.toml")   # fly it; a Run
    run.metrics, run.telemetry("leader"), run.figures        # dict, pandas DataFrame, paths
    quadcosim.load("results/paper_scenario1_20260101-120000").compare(run)

Subpackages
-----------
quadcosim.core        the kernel: MAVLink framing, the typed schema, geodesy, telemetry spools
quadcosim.fmu         the quadrotor plant as an FMI 2.0 co-simulation FMU (C), and its build
quadcosim.gateway     simulated vehicles on MAVLink (simulator side of PX4's HIL interface)
quadcosim.controller  control laws (pure numpy) and the autopilot processes around them
quadcosim.flight      flying a scenario end to end (the runner and its processes)
quadcosim.campaign    many runs of a scenario, varied, on Dask distributed, and their statistics
quadcosim.results     the results folder: telemetry, logs, metrics, figures, reports
quadcosim.scenarios   scenario and vehicle definitions (data)
"""

__version__ = "0.1.0"

#: names of the Python interface, imported on first use so that ``import quadcosim.core`` stays light
_API = ("Run", "run", "load", "load_scenario", "replace_in", "run_campaign")


def __getattr__(name: str):
    if name in _API:
        from quadcosim import api

        return getattr(api, name)
    raise AttributeError(f"module 'quadcosim' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])
