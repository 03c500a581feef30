"""Campaigns: hundreds of runs of a scenario, varied, on Dask distributed, with their statistics.

``quadcosim campaign FILE`` (:mod:`quadcosim.campaign.cli`) runs a campaign file
(:mod:`~quadcosim.campaign.schema`; ``scenarios/campaigns/*.toml``, documented in
``scenarios/README.md``): every run it makes (:mod:`~quadcosim.campaign.plan`) is one Dask task
(:mod:`~quadcosim.campaign.task`), a whole lockstep co-simulation whose gateway and controller
are processes on the worker that runs it; the client (:mod:`~quadcosim.campaign.engine`) records
each run as it finishes (:mod:`~quadcosim.campaign.records`) and writes ``runs.parquet``, the
figures (:mod:`~quadcosim.campaign.figures`) and ``report.md`` with the statistics
(:mod:`~quadcosim.campaign.stats`, :mod:`~quadcosim.campaign.report`).

Design
------
Ports
    A run holds a per-host port slot for its whole life (:mod:`~quadcosim.campaign.portslots`):
    an exclusive ``flock`` on ``slot-<k>.lock`` in a shared folder of the host; slot k's offset
    comes from a fixed table in which no two slots' port sets overlap for any team size up to
    254 vehicles. The kernel drops a lock when its holder dies, so a killed run never leaves a
    stale reservation. A random free offset (``quadcosim.core.ports.free_offset``) alone is not
    enough: two runs starting together can both find the same ports free before either binds.
Time limit
    The task flies the run in a child process (``python -m quadcosim.campaign.flyer``); past the
    campaign's ``time_limit`` it sends SIGTERM (the runner stops its gateway and controller and
    writes what was flown) and after a grace kills that process and everything under it. A hung
    run therefore never hangs its worker, and the worker itself starts only ``subprocess``
    children (allowed from a daemonic process; the local cluster's workers are not daemonic
    anyway).
Failures
    A failed or timed-out run, or one whose worker died (``distributed.KilledWorker``; the local
    cluster's scheduler does not retry such a task itself, ``allowed-failures = 0``), is recorded
    with its error and flown again at most once; it never ends the campaign.
Resume
    Every finished run is appended to ``runs.jsonl`` in the campaign's folder and flushed to disk
    at once, so a campaign process killed at any moment loses nothing that finished; ``--resume
    DIR`` re-reads ``DIR/campaign.toml``, re-makes the same plan (the draws are seeded by the
    campaign's seed and the draw's index), checks the recorded runs against it, and flies the
    others.
Sizing
    The local cluster has ``max(1, cores // 2)`` worker processes with one thread each
    (:func:`~quadcosim.campaign.engine.default_workers`): a lockstep run keeps two processes busy,
    its gateway and its controller, so more concurrent runs than half the cores would make them
    starve each other (on a 2-core machine: one run at a time). ``--workers N`` overrides it; on
    an existing cluster (``--scheduler``) the cluster's own workers decide, and the same rule
    applies to how many threads each host should offer.
"""
