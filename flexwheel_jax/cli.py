"""`flexwheel` command line: argument parsing and printing only.

    flexwheel predict --diameter 1.0 --width 0.3 --load 4000 --slip 0 0.1 0.2 [--gravity 1.62] [--json]
    flexwheel predict --model wong_reece --model wong_reece+lugs --lug-height 0.01

--model chooses the contact family (repeatable: flexible, rigid, wong_reece, wong_reece+lugs);
--sinkage the sinkage model of the source's contacts (repeatable); --bulldozing and --tread
override the family's default terms. Without --model it prints the flexible and rigid
wheels with both sinkage models, which is the reference wheel's traction table. --json prints
the same results as JSON (SI units; null where a slip is invalid, with its status and reasons).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import NoReturn

QUANTITIES = (
    ("sinkage", "sinkage", "mm", 1e3),
    ("entry_angle", "theta1", "deg", 180.0 / math.pi),
    ("exit_angle", "theta2", "deg", 180.0 / math.pi),
    ("deformation", "deform", "mm", 1e3),
    ("thrust", "H", "N", 1.0),
    ("tread_thrust", "F_p", "N", 1.0),
    ("compaction_resistance", "R_c", "N", 1.0),
    ("bulldozing_resistance", "R_b", "N", 1.0),
    ("drawbar_pull", "DP", "N", 1.0),
    ("torque", "T", "N·m", 1.0),
    ("vertical_force", "F_z", "N", 1.0),
)


#: --model names: the contact families, and Wong–Reece with the grouser-tip lug model.
MODEL_NAMES = ("flexible", "rigid", "wong_reece", "wong_reece+lugs")


def _models(args):
    """(title, fw.Model) for every requested combination of --model and --sinkage (ValueError on a bad one)."""
    import flexwheel_jax as fw

    out = []
    for name in args.model or ["flexible", "rigid"]:
        contact, _, lugs = name.partition("+")
        sinkages = [None] if contact == "wong_reece" else (args.sinkage or ["lyasko", "equilibrium"])
        for sinkage in sinkages:
            model = fw.Model(contact=contact, sinkage=sinkage, bulldozing=args.bulldozing,
                             tread="lugs" if lugs else args.tread, a0=args.a0, a1=args.a1)
            title = f"{contact} wheel, {sinkage} sinkage" if sinkage else f"{name.replace('+', ' + ')} (Wong–Reece)"
            extras = [f"{term} {getattr(model, term)}" for term in ("bulldozing", "tread")
                      if getattr(model, term) != getattr(fw.Model(contact=contact), term) and getattr(model, term) != "lugs"]
            out.append((title + "".join(f", {e}" for e in extras), model))
    return out


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flexwheel", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("predict", help="traction table of one wheel over slips",
                       description="Traction of a flexible metal wheel (and its rigid baseline) on JLU-M-1.")
    p.add_argument("--diameter", type=float, default=1.0, help="wheel diameter D (m) [1.0]")
    p.add_argument("--width", type=float, default=0.3, help="wheel width B (m) [0.3]")
    p.add_argument("--lam", type=float, default=0.75, help="equivalent-width coefficient lambda (-) [0.75]")
    p.add_argument("--lug-height", type=float, default=0.0015, help="tread height h_b (m) [0.0015]")
    p.add_argument("--rebound", type=float, default=0.3, help="rear rebound ratio rho (-) [0.3]")
    p.add_argument("--load", type=float, default=4000.0, help="vertical wheel load W (N) [4000]")
    p.add_argument("--slip", type=float, nargs="+", default=[0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8],
                   help="slip ratios in [0, 1) [0 0.1 ... 0.8]")
    p.add_argument("--gravity", type=float, default=9.81, help="gravity (m/s^2): 9.81 soil bin, 1.62 Moon [9.81]")
    p.add_argument("--model", choices=MODEL_NAMES, action="append",
                   help="contact family (repeatable) [flexible and rigid]")
    p.add_argument("--sinkage", choices=("lyasko", "equilibrium"), action="append",
                   help="sinkage model of the source's contacts (repeatable) [both]; Wong–Reece always balances")
    p.add_argument("--bulldozing", choices=("source", "none"), default=None,
                   help="bulldozing term R_b (Eq. 27) [source; wong_reece: none]")
    p.add_argument("--tread", choices=("source", "none"), default=None,
                   help="tread term F_p (Eq. 32) [source; wong_reece: none]")
    p.add_argument("--a0", type=float, default=0.4, help="Wong–Reece theta_m = (a0 + a1 i) theta_1: a0 (-) [0.4]")
    p.add_argument("--a1", type=float, default=0.2, help="Wong–Reece a1 (-) [0.2]")
    p.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    return parser


def _table(title: str, slips, result) -> str:
    """The table of one result: a row per slip, an invalid slip's reasons after its slip.

    Column widths come from the header and the valid rows only, so a reason never widens a column.
    """
    from .status import describe

    heads = ["slip"] + [f"{short} [{unit}]" for _, short, unit, _ in QUANTITIES]
    rows = []  # (cells, reason): an invalid slip has only its slip cell and a reason
    for index, slip in enumerate(slips):
        status = int(result.status[index])
        if status != 0:
            rows.append(([f"{slip:.2f}"], "invalid: " + "; ".join(describe(status))))
            continue
        rows.append(([f"{slip:.2f}"] + [f"{float(getattr(result, name)[index]) * scale:.2f}"
                                        for name, _, _, scale in QUANTITIES], ""))
    widths = [max([len(h)] + [len(cells[i]) for cells, _ in rows if len(cells) > i]) for i, h in enumerate(heads)]
    line = lambda cells: "  ".join(c.rjust(widths[i]) for i, c in enumerate(cells))
    body = [line(cells) + (f"  {reason}" if reason else "") for cells, reason in rows]
    return "\n".join([title, line(heads)] + body)


def predict(args) -> int:
    from .cache import enable_compilation_cache, use_fast_compile_options

    try:
        use_fast_compile_options()      # cheaper XLA compilation, before the first computation (=default: off)
    except ValueError as error:         # an unknown FLEXWHEEL_XLA_OPTIONS
        print(f"flexwheel: error: {error}", file=sys.stderr)
        return 2
    import jax

    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    enable_compilation_cache()          # $FLEXWHEEL_CACHE_DIR moves it, =off disables it

    import flexwheel_jax as fw

    soil = fw.JLU_M1.replace(gravity=args.gravity)
    slips = jnp.asarray(args.slip)
    wheel = fw.Wheel(diameter=args.diameter, width=args.width, lam=args.lam,
                     lug_height=args.lug_height, rebound=args.rebound)
    try:
        models = _models(args)
        for _, model in models:
            fw.validate_inputs(wheel, soil, args.load, slips, model)
    except ValueError as error:
        print(f"flexwheel: error: {error}", file=sys.stderr)
        return 2
    for _, model in models:             # every table's kernel loads in the background, side by side
        fw.prefetch_traction(wheel, soil, args.load, slips, model=model)
    out = [(title, model, fw.traction(wheel, soil, args.load, slips, model=model, check=False))
           for title, model in models]
    if args.json:
        print(json.dumps(_payload(args, out), indent=2, allow_nan=False))
        return _exit_status(out, "in the JSON")
    print(f"D = {args.diameter} m, B = {args.width} m, lambda = {args.lam}, W = {args.load} N, "
          f"JLU-M-1, g = {args.gravity} m/s^2")
    for title, _, result in out:
        print()
        print(_table(title, args.slip, result))
    return _exit_status(out)


def _payload(args, out) -> dict:
    """The JSON of `predict --json`: the inputs, and per model its slips, their validity, status
    bits and reasons (`status.describe`; an empty list for a valid slip), and every quantity in SI
    units, null at an invalid slip (the model's placeholder numbers never reach the output)."""
    from .status import describe

    def entry(title, model, result):
        valid = [bool(v) for v in result.valid]
        status = [int(s) for s in result.status]
        return {"title": title, "model": model.choices(), "slip": list(map(float, args.slip)), "valid": valid,
                "status": status, "reasons": [describe(s) if s else [] for s in status],
                **{name: [float(v) if ok else None for v, ok in zip(getattr(result, name), valid)]
                   for name, *_ in QUANTITIES}}

    return {"inputs": {k: v for k, v in vars(args).items() if k not in ("command", "json")},
            "results": [entry(*item) for item in out]}


def _exit_status(out, where: str = "in the table") -> int:
    """1 when some model has no valid slip (its reasons are `where`), else 0."""
    empty = [title for title, _, result in out if not any(map(bool, result.valid))]
    if empty:
        print(f"flexwheel: error: no valid slip for the {'; '.join(empty)} (reasons {where})", file=sys.stderr)
        return 1
    return 0


def main(argv=None) -> int:
    """The command line (`argv`: its arguments, default sys.argv[1:]); returns the exit status."""
    args = _parser().parse_args(argv)
    if args.command == "predict":
        return predict(args)
    return 2  # pragma: no cover


def run() -> NoReturn:
    """The `flexwheel` command: `main()`, then the process ends without the interpreter's teardown
    (`cache.run_entry_point`, `cache.exit_process`: 0.2-0.35 s of a warm `flexwheel predict`;
    a reader that closes the output early ends it quietly)."""
    from .cache import run_entry_point

    run_entry_point(main)


if __name__ == "__main__":
    run()
