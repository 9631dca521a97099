"""`sami-ray reproduce`'s arguments and its run. Parsing imports only the claims (no pandas, no Ray)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sami_ray import stopping
from sami_ray.reproduce.claims import BUDGETS, CLAIMS, POLL_S, ROOT, budgets_of


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--claim", required=True, choices=sorted(CLAIMS), help="the paper's claim to test")
    p.add_argument(
        "--budget",
        default="small",
        choices=BUDGETS,
        help="smoke (minutes), small (a 2-core machine), medium, large (the paper's 1.6M env steps per run, "
        "generalisation only) or paper (the paper's networks too: a GPU cluster); default small",
    )
    p.add_argument("--address", default="", help="Ray address to join (e.g. auto); empty = Ray in-process")
    p.add_argument(
        "--root",
        type=Path,
        default=ROOT / "runs" / "reproduction",
        help="where the sweep's runs go (default runs/reproduction in the checkout)",
    )
    p.add_argument("--out", type=Path, help="default results/reproduction/<claim>/<budget> in the checkout")
    p.add_argument("--commit", action="store_true", help="git-commit the output folder after each finished run")


def reproduce_command(args: argparse.Namespace) -> int:
    """SIGTERM (``kill``; a command started in the background ignores SIGINT) and Ctrl-C stop it in any
    phase as the sweep does: what finished is kept, exit code 130."""
    from sami_ray.reproduce.running import run
    from sami_ray.reproduce.sitting import Reproduction

    if args.budget not in budgets_of(args.claim):
        print(
            f"sami-ray reproduce: error: --budget {args.budget}: the {args.claim} claim has no such budget "
            f"(it has {', '.join(budgets_of(args.claim))})",
            file=sys.stderr,
        )
        return 2
    out = (args.out or ROOT / "results" / "reproduction" / args.claim / args.budget).resolve()
    rep = Reproduction(args.claim, args.budget, args.root.resolve(), out, args.address, args.commit)
    try:
        code = run(rep, POLL_S[args.budget])
    except KeyboardInterrupt:
        code = stopping.EXIT_CODE
    if stopping.requested():  # also a stop that came while a child was stopping, or after the last run
        print(
            "sami-ray reproduce: stopped; what finished is in the report; run the same command again to continue",
            file=sys.stderr,
        )
        code = stopping.EXIT_CODE
    return code
