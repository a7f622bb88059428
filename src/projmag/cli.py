"""Command line: ``projmag simulate`` writes the simulated experiment that the book uses.

Exit codes: 0 success, 2 bad input (one-line message naming the problem), 1 internal failure.
"""

import argparse
import sys
import warnings
from pathlib import Path

from projmag import __version__, experiment, io, simulate

SIMULATED_FILES = ("thermal_chamber.csv", "turntable.csv", "flight.csv", "truth.json",
                   "experiment.toml")
TOML_HEADER = """Experiment description written by `projmag simulate` (see data/README.md).
Copy it next to your own CSV files and edit it to run the book on your data:
  PROJMAG_EXPERIMENT=path/to/experiment.toml make book"""


def _simulate(args):
    out = Path(args.out)
    targets = [out / name for name in SIMULATED_FILES]
    existing = [str(p) for p in targets if p.exists()]
    if existing and not args.force:
        raise io.InputError(f"refusing to overwrite {', '.join(existing)} (use --force)")
    config = simulate.SimulationConfig(reference=args.reference, date=args.date)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the extrapolation warning is recorded in truth.json
        exp = simulate.experiment(config, seed=args.seed)
    for name in ("thermal_chamber", "turntable", "flight"):
        io.write_record(exp[name], out / f"{name}.csv")
    io.write_json(exp["truth"], out / "truth.json")
    io.write_text(experiment.to_toml(experiment.simulated_settings(config, args.seed),
                                     TOML_HEADER), out / "experiment.toml")
    if not args.quiet:
        for p in targets:
            print(f"{io.sha256(p)}  {p.name}")


def build_parser():
    parser = argparse.ArgumentParser(prog="projmag", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"projmag {__version__}")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("simulate", help="write the simulated experiment (CSV records, truth.json)")
    p.add_argument("--out", default="data", help="output folder (default: data)")
    p.add_argument("--seed", type=int, default=2021, help="random seed (default: 2021)")
    p.add_argument("--reference", choices=simulate.REFERENCE_FIELDS, default="igrf",
                   help="reference field: IGRF-13 at the site and date, or the printed Table 2")
    p.add_argument("--date", type=float, default=simulate.SimulationConfig.date,
                   help="experiment date, decimal year (default: %(default)s)")
    p.add_argument("--force", action="store_true", help="overwrite existing outputs")
    p.add_argument("--quiet", action="store_true", help="print nothing on success")
    p.set_defaults(func=_simulate)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except ValueError as exc:  # InputError and validation errors: bad input
        if args.debug:
            raise
        print(f"projmag {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        if args.debug:
            raise
        print(f"projmag {args.command}: internal error: {exc!r} (rerun with --debug)",
              file=sys.stderr)
        return 1
    return 0
