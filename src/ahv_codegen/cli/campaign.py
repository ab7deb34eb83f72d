"""`ahv campaign`: robustness sweeps of the closed loop over the uncertainty box (the campaign
itself: ahv_codegen.studies.campaign; exit codes: ahv_codegen.cli; a run that raised is 1,
finished runs are kept)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..core import controllers
from ..core.errors import InputError, ToolchainError, report
from ..core.scenario import model_of
from ..studies.campaign import RunFailed, dask_client, print_table, run_campaign, spec_from_args
from ..studies.spec import CampaignError
from . import entry
from .app import add_model_flag, command_parser

#: What an interrupted campaign leaves: every finished run's file.
INTERRUPTED = "finished runs are kept; rerun the same command to resume"


def parser() -> argparse.ArgumentParser:
    p = command_parser("campaign", "Robustness sweeps of the RBF-DSC closed loop over the "
                                   "uncertainty box: runs = deltas x controllers x t-switches x "
                                   "(corners + samples).")
    p.add_argument("--campaign", type=Path, metavar="FILE",
                   help="a campaign TOML file (keys: scenario, model, delta, controller, "
                        "t_switch, t_final, corners, samples, seed); flags override its keys")
    p.add_argument("--scenario", help="base scenario: builtin name or TOML file (default: paper)")
    add_model_flag(p)
    p.add_argument("--corners", action="store_true", default=None,
                   help="the 2^n sign corners of the model's n uncertainties (the AHV: 64)")
    p.add_argument("--samples", type=int, metavar="N", help="N random points in the box")
    p.add_argument("--seed", type=int, help="seed of the random samples (default 0)")
    p.add_argument("--delta", type=float, nargs="+", help="Delta value(s), e.g. 0.1 0.2")
    p.add_argument("--controller", nargs="+", help=f"of {', '.join(controllers.NAMES)}")
    p.add_argument("--t-switch", type=float, nargs="+",
                   help="switch time(s) of the uncertainty [s]")
    p.add_argument("--t-final", type=float, help="run length [s]")
    p.add_argument("--workers", type=int, help="worker processes (default: os.cpu_count())")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run on this Dask scheduler instead (needs ahv-codegen[dask])")
    p.add_argument("--out", type=Path, help="output folder (default: results/campaign)")
    p.add_argument("--lanes", type=int, metavar="L",
                   help="runs per batched rollout call (default: ahv_codegen.sim.batch."
                        "DEFAULT_LANES; 1: one run per call, the scalar rollout)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots (and re-runs)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    return p


def failure_exit(exc: BaseException) -> int | None:
    """Print the one line for a campaign command's failure and return its exit code (2 bad
    input, 1 a run or the toolchain failed, finished runs kept); None: not ours, re-raise."""
    if isinstance(exc, InputError):
        return report(exc)
    if isinstance(exc, (RunFailed, ToolchainError, OSError)):  # finished runs are kept
        return report(exc, then="; finished runs are kept, rerun to resume")
    return None


def run(args: argparse.Namespace) -> int:
    client = None
    try:
        if args.workers is not None and args.workers < 1:
            raise CampaignError(f"--workers: got {args.workers}; expected an integer >= 1")
        if args.workers is not None and args.scheduler:
            raise CampaignError("--workers: not with --scheduler (the cluster has its workers)")
        spec = spec_from_args(args)
        out = args.out or Path("results") / "campaign"
        if args.scheduler:
            client = dask_client(args.scheduler)
        result = run_campaign(spec, out, client, workers=args.workers, plots=not args.no_plots,
                              progress=not args.quiet and sys.stderr.isatty(), lanes=args.lanes)
    except Exception as exc:
        code = failure_exit(exc)
        if code is None:
            raise
        return code
    finally:
        if client is not None:
            client.close()
    if not args.quiet:
        print(print_table(result.summary, out, plots=not args.no_plots,
                          model=model_of(dict(spec.scenario))), flush=True)
    return 0


main = entry("campaign")
