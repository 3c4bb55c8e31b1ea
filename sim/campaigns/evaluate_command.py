"""`nwps evaluate paper --out DIR [--quick] [--seeds N] [--jobs N] [--no-sitl]`: the command.

It runs sim.campaigns.evaluate's campaign and writes sim.campaigns.report's report (matplotlib
is imported here, in the command's process only, never in the campaign's workers).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

from companion.config import load_config
from companion.usage import UsageError
from sim.campaigns import evaluate, report
from sim.campaigns.evaluate import NWPS, PAPER_NWPS, QUICK, UWB, Plan, run_campaign, write_results
from sim.sitl import SitlError


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="nwps evaluate", description=evaluate.__doc__.splitlines()[0]
    )
    parser.add_argument("campaign", choices=("paper",), help="the campaign: the paper's section 5")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--quick", action="store_true", help="fewer samples and seeds, no SITL")
    parser.add_argument("--seeds", type=int, help="Monte Carlo seeds (default 5, quick 2)")
    parser.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), help="processes")
    parser.add_argument("--no-sitl", action="store_true", help="the in-process final test only")
    parser.add_argument("--config", help="vehicle configuration (default: sitl_configs/x930.toml)")
    args = parser.parse_args(argv)
    plan = QUICK if args.quick else Plan()
    if args.seeds is not None:
        if args.seeds < 1:
            raise UsageError(f"--seeds: expected at least 1, got {args.seeds}")
        plan = replace(plan, seeds=args.seeds)
    if args.no_sitl:
        plan = replace(plan, sitl=False)
    if args.jobs < 1:
        raise UsageError(f"--jobs: expected at least 1, got {args.jobs}")
    out = Path(args.out)
    started = time.monotonic()
    try:
        campaign = run_campaign(load_config(args.config), plan, out, args.jobs)
    except SitlError as e:
        print(
            f"nwps evaluate: the SITL final test failed: {e} (--no-sitl skips it)", file=sys.stderr
        )
        return 1
    meta = {
        "command": "nwps evaluate " + " ".join(argv),
        "plan": asdict(plan),
        "jobs": args.jobs,
        "elapsed_s": time.monotonic() - started,
        "estimators": {"nwps": NWPS, "paper_nwps": PAPER_NWPS, "uwb": UWB},
    }
    write_results(campaign, out / "results.json", meta)
    report.write_report(campaign, out, meta)
    print(report.headline_table(campaign.results, plan))
    print(f"\nreport.md, results.json and figures in {out}/")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
