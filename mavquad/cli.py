"""Command line: ``mavquad paper``, ``sim``, ``demo``, ``sweep`` and ``stability``; a thin layer over the API.

Bad flags and files end with one readable line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path

from mavquad import demo, stability_cli, vehicle_cli
from mavquad.experiment import RunSpec
from mavquad.params import ParamsError
from mavquad.sweep import cli as sweep_cli
from mavquad.view import cli as view_cli

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    """argparse that reports a bad flag in one line (exit 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)


def _cmd_paper(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from mavquad.experiment import PAPER_DURATION_S, paper_runs, run, study_runs
    from mavquad.report import summarize, write_csv, write_figures, write_l2_isolation, write_summary

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    specs = paper_runs(args.controller, args.model2_controller, args.profile)
    if args.study:
        specs += study_runs(args.profile)
    if args.wind is not None:
        specs = [_in_wind(spec, args.wind, args.seed) for spec in specs]
    results = {}
    for spec in specs:
        with tqdm(total=PAPER_DURATION_S, desc=f"{spec.name:22s}", unit="sim s", leave=False,
                  bar_format="{desc} {bar} {n:.1f}/{total:.0f} s", disable=args.quiet) as bar:
            def progress(t: float, bar: tqdm = bar) -> None:
                bar.update(t - bar.n)

            results[spec.name] = run(spec, progress)
        write_csv(out / f"{spec.name}.csv", results[spec.name])
    figs = write_figures(out, results)
    if args.study:
        figs.append(write_l2_isolation(out, results))
    table = write_summary(out / "summary.md", [summarize(name, r) for name, r in results.items()])
    print(table, end="")
    print(f"wrote {len(results)} CSV files, {len(figs)} figures and summary.md to {out}")
    return 0


def _in_wind(spec: RunSpec, wind: tuple[float, ...], seed: int) -> RunSpec:
    """``spec`` in the wind SPEED,FROM_DEG[,TURB]; Model 1 then gets its rotor drag (K1 = K2 = Model 2's
    linearised flapping drag) so that the wind reaches it too (docs/realism.md)."""
    from mavquad.wind import WindParams

    speed, from_deg, *turb = wind
    try:
        params = WindParams(wind_spd=speed, wind_dir=from_deg, wind_turb=turb[0] if turb else 0.0, seed=seed)
    except ValueError as exc:
        raise ParamsError(f"--wind: {exc}") from None
    options = dataclasses.replace(spec.options, model1_rotor_drag=True) if spec.model == "simple" else spec.options
    return dataclasses.replace(spec, wind=params, options=options)


def _add_paper(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("paper", help="reproduce the paper's section-3 experiment (CSV, PNG, summary)")
    p.add_argument("--out", type=Path, default=Path("mavquad-out/paper"), help="output folder")
    p.add_argument("--controller", default="paper_pd", help="Model 1's controller (params/controllers)")
    p.add_argument("--model2-controller", default="sl_quadrotor_cascade",
                   help="Model 2's controller (default: the toolbox's sl_quadrotor cascade)")
    p.add_argument("--profile", choices=("minjerk", "step"), default="minjerk", help="reference between waypoints")
    p.add_argument("--study", action="store_true", help="also the runs that isolate each finding's cause")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--wind", type=vehicle_cli.wind_arg, metavar="SPEED,FROM_DEG[,TURB]",
                   help="fly every run in this wind (m/s, deg it comes from, Dryden m/s); docs/realism.md")
    p.add_argument("--seed", type=vehicle_cli.seed_arg, default=0, help="random seed of the turbulence (default 0)")
    p.set_defaults(func=_cmd_paper)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="mavquad", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    _add_paper(sub)
    vehicle_cli.add_parser(sub)
    demo.add_parser(sub)
    sweep_cli.add_parser(sub)
    stability_cli.add_parser(sub)
    view_cli.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``mavquad`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ParamsError as exc:
        print(f"mavquad: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
