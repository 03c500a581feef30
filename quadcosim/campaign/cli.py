"""``quadcosim campaign FILE``: run a campaign file on Dask distributed.

::

    quadcosim campaign scenarios/campaigns/smoke.toml                  # local cluster, sized to the machine
    quadcosim campaign FILE --workers 4 --out results                  # four local workers
    quadcosim campaign FILE --scheduler tcp://10.0.0.5:8786            # an existing Dask cluster
    quadcosim campaign --resume results/smoke_20260101-120000          # finish an interrupted campaign
    quadcosim campaign FILE --runs 10                                  # only the first 10 draws

Exit status: 0 every run done; 1 the campaign finished but some runs failed or timed out
(``failed.json``); 2 invalid campaign file, run or option (nothing flew); 130 interrupted
(what finished is in ``runs.parquet``; ``--resume`` finishes it).
"""

from __future__ import annotations

import argparse
import sys


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be an integer >= 1, got {value}")
    return value


def configure(parser: argparse.ArgumentParser) -> None:
    """Add the ``campaign`` subcommand's arguments."""
    parser.add_argument("file", nargs="?", metavar="FILE", help="campaign TOML file (see scenarios/README.md)")
    parser.add_argument("--scheduler", metavar="ADDRESS", default=None,
                        help="address of an existing Dask scheduler, e.g. tcp://HOST:8786 (default: a local cluster)")
    parser.add_argument("--workers", type=_positive, default=None, metavar="N",
                        help="workers of the local cluster (default: one per 2 cores, at least 1)")
    parser.add_argument("--out", default="results", metavar="DIR",
                        help="parent folder of the campaign's folder (default: results)")
    parser.add_argument("--resume", default=None, metavar="DIR",
                        help="finish the interrupted campaign in DIR (its finished runs are not flown again)")
    parser.add_argument("--runs", type=_positive, default=None, metavar="N",
                        help="fly the first N draws (default: the file's runs)")
    parser.add_argument("--no-progress", action="store_true", help="no progress line")


def main(args: argparse.Namespace) -> int:
    """Entry point of ``quadcosim campaign``."""
    from quadcosim.campaign.engine import run_campaign
    from quadcosim.campaign.schema import CampaignError

    if (args.file is None) == (args.resume is None):
        print("error: give a campaign FILE, or --resume DIR (not both)", file=sys.stderr)
        return 2
    try:
        result = run_campaign(args.file, out=args.out, scheduler=args.scheduler, workers=args.workers,
                              resume=args.resume, runs=args.runs, progress=not args.no_progress)  # fmt: skip
    except CampaignError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted before any run flew (nothing was written)", file=sys.stderr)
        return 130
    except OSError as exc:
        print(f"error: cannot write {exc.filename or args.out}: {exc.strerror or exc}; choose another --out",
              file=sys.stderr)
        return 2
    c = result.counts
    print(f"{result.folder}  ({result.status}: {c.get('done', 0)} done, {c.get('failed', 0)} failed, "
          f"{c.get('timeout', 0)} timed out)")
    if result.report is not None:
        print(result.report)
    if result.status == "interrupted":
        return 130
    return 1 if c.get("failed", 0) or c.get("timeout", 0) else 0


def validate_campaign_files(files: list[str], dump: bool = False) -> int:
    """``quadcosim validate`` of campaign files: 0 if every one (and every run it makes) is valid, else 2."""
    from quadcosim.campaign.plan import campaign_size, make_plan
    from quadcosim.campaign.schema import CampaignError, dump_campaign, load_campaign

    status = 0
    for name in files:
        try:
            campaign = load_campaign(name)
            plan = make_plan(campaign)
        except CampaignError as exc:
            print(str(exc), file=sys.stderr)
            status = 2
            continue
        varied = ", ".join(campaign.varied_keys) or "nothing"
        print(f"OK {name}: campaign {campaign.name}: {len(plan)} run(s) ({campaign.campaign.runs} draw(s)) of "
              f"{campaign.campaign.scenario}, varying {varied}; {len(campaign.metrics)} metric(s)")
        assert len(plan) == campaign_size(campaign)
        if dump:
            print(dump_campaign(campaign))
    return status
