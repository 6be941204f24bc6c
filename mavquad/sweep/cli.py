"""``mavquad sweep``: a parameter study or Monte Carlo of the paper's mission on Dask (docs/sweeps.md)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import TYPE_CHECKING

from mavquad.params import ParamsError

if TYPE_CHECKING:
    from mavquad.sweep.keys import Setup
    from mavquad.sweep.spec import SweepSpec

MODEL_NAMES = ("simple", "full")  # --model; the sweep's modules load only when it runs (mavquad's other commands
#                                   do not pay for pyarrow and dask)

__all__ = ["add_parser", "plan"]


def _text(value: object) -> str:
    """A default as it is typed on the command line (true/false, "-" for a gain table the controller lacks)."""
    return "-" if value is None else str(value).lower() if isinstance(value, bool) else str(value)


def _list_keys(base: Setup) -> str:
    from mavquad.sweep.keys import KEYS, default

    rows = [(k.name, k.unit or "-", _text(default(base, k.name)),
             k.meaning + (f" ({' | '.join(k.choices)})" if k.choices else "")) for k in KEYS.values()]
    widths = [max(len(r[i]) for r in rows) for i in range(3)]
    return "".join(f"{r[0]:{widths[0]}}  {r[1]:{widths[1]}}  {r[2]:{widths[2]}}  {r[3]}\n" for r in rows)


def _identity(args: argparse.Namespace, spec: SweepSpec) -> dict[str, object]:
    """What makes two runs the same sweep (``--resume`` requires it unchanged)."""
    return {"model": args.model, "vehicle": args.vehicle, "controller": args.controller, "duration_s": args.duration,
            "controller_for": args.controller_for, "spec": json.loads(spec.to_json())}


def plan(args: argparse.Namespace) -> tuple[SweepSpec, Setup, list, list]:  # type: ignore[type-arg]
    """The spec, base, rows and flight configurations of the command line (every row validated)."""
    from mavquad.sweep.keys import apply, base_setup, flight_config
    from mavquad.sweep.spec import SweepSpec, parse_sample, parse_vary

    spec = SweepSpec(tuple(parse_vary(v) for v in args.vary), tuple(parse_sample(s) for s in args.sample),
                     (100 if args.samples is None else args.samples) if args.sample else (args.samples or 0),
                     args.seed)
    base = base_setup(args.model, args.vehicle, args.controller, args.duration)
    rows = spec.rows()
    configs = []
    for i, (values, _) in enumerate(rows):
        try:
            configs.append(flight_config(apply(base, values), base if args.controller_for == "base" else None))
        except (ParamsError, ValueError) as exc:
            at = ", ".join(f"{k}={v}" for k, v in values.items())
            raise ParamsError(f"flight {i} ({at}): {exc}") from None
    return spec, base, rows, configs


def _cmd_sweep(args: argparse.Namespace) -> int:
    import numpy as np

    from mavquad.batch import SUMMARY_DTYPE, pack
    from mavquad.sweep import report
    from mavquad.sweep.keys import KEYS, base_setup
    from mavquad.sweep.run import TASK_S, Journal, fly_sweep

    args.lost_m = report.LOST_M if args.lost_m is None else args.lost_m
    args.task_s = TASK_S if args.task_s is None else args.task_s
    if args.list_keys:
        print(_list_keys(base_setup(args.model, args.vehicle, args.controller, args.duration)), end="")
        return 0
    if args.out is None:
        raise ParamsError("--out: required (the folder for the results)")
    for flag, value in (("--lost-m", args.lost_m), ("--task-s", args.task_s)):
        if not 0 < value < float("inf"):
            raise ParamsError(f"{flag}: must be positive, got {value}")
    spec, base, rows, configs = plan(args)
    batch = pack(configs)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    ident = json.dumps(_identity(args, spec), indent=1)
    marker = out / "sweep.json"
    if args.resume and marker.exists() and marker.read_text() != ident:
        raise ParamsError(f"--resume: {out} holds a different sweep (see {marker}); use another --out")
    marker.write_text(ident)
    journal = Journal(out / "journal.csv")
    done = journal.read() if args.resume else {}
    done = {i: s for i, s in done.items() if 0 <= i < len(batch)}
    journal.start(keep=args.resume)
    flown = fly_sweep(batch, journal, done, scheduler=args.scheduler, task_s=args.task_s,
                       progress=not args.quiet)
    finished = journal.read()
    summary = np.array([finished[i] for i in range(len(batch))], dtype=SUMMARY_DTYPE)
    header = (f"Model {MODEL_NAMES.index(base.model_name) + 1} ({base.model_name}), vehicle {base.vehicle.name} "
              f"(layout {base.vehicle.frame.layout}), controller {base.controller.name} "
              f"(mixer {base.controller.mixer}, "
              f"rate {base.controller.rate_hz:g} Hz), {base.sim.duration_s:g} s at dt {base.sim.dt_s:g} s; "
              f"controller built for the {'base' if args.controller_for == 'base' else 'varied'} vehicle.")
    linear = None
    if args.boundary:
        from mavquad.sweep.overlay import predict

        linear = predict([values for values, _ in rows], configs)
    t = report.table(spec, KEYS, rows, summary, args.lost_m, linear)
    paths = report.write_all(out, t, spec, header, args.lost_m, figures=not args.no_figures)
    counts = {o: n for o in report.OUTCOMES if (n := t["outcome"].to_pylist().count(o))}
    print(f"flew {flown} flights ({len(batch) - flown} from the journal), {len(batch)} in all: "
          + ", ".join(f"{n} {o}" for o, n in counts.items()))
    print(f"wrote {', '.join(p.name for p in paths)} to {out}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Register ``mavquad sweep``."""
    p = sub.add_parser("sweep", help="parameter sweep / Monte Carlo of the paper's mission on Dask (docs/sweeps.md)")
    p.add_argument("--model", choices=MODEL_NAMES, default="full", help="simple (Model 1) or full (Model 2)")
    p.add_argument("--vehicle", default="paper_l1", help="base vehicle (params/vehicles name or path)")
    p.add_argument("--controller", default=None,
                   help="base controller (default: paper_pd for Model 1, sl_quadrotor_cascade for Model 2)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="flight length (default: the paper's 20 s)")
    p.add_argument("--vary", action="append", default=[], metavar="KEY=V1,V2,..|LO:HI:N",
                   help="a grid axis (repeatable: Cartesian product)")
    p.add_argument("--sample", action="append", default=[], metavar="KEY=LO:HI|normal:MEAN:SD",
                   help="a Monte Carlo key (repeatable)")
    p.add_argument("--samples", type=int, default=None, metavar="N", help="Monte Carlo draws (default 100)")
    p.add_argument("--seed", type=int, default=0, help="Monte Carlo seed (default 0)")
    p.add_argument("--controller-for", choices=("vehicle", "base"), default="vehicle",
                   help="build the controller and mixer for each flight's vehicle (default) or for the base "
                        "vehicle (robustness: the controller does not know the perturbation)")
    p.add_argument("--lost-m", type=float, default=None, metavar="M",
                   help="final error above which a completed flight is a lost mission (default 1 m)")
    p.add_argument("--out", type=Path, default=None, help="output folder")
    p.add_argument("--resume", action="store_true", help="keep the flights already in OUT/journal.csv")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="an existing Dask scheduler (default: an embedded LocalCluster, one worker per core)")
    p.add_argument("--task-s", type=float, default=None, metavar="S",
                   help="estimated compute per Dask task (default 1 s)")
    p.add_argument("--boundary", action="store_true",
                   help="add each flight's linear stability verdict (mavquad.stability) to the table and draw the "
                        "predicted boundary over the maps")
    p.add_argument("--no-figures", action="store_true", help="tables and summary only")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--list-keys", action="store_true", help="list every sweepable key and exit")
    p.set_defaults(func=_cmd_sweep)

