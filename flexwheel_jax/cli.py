"""`flexwheel` command line: argument parsing and printing only.

    flexwheel predict --diameter 1.0 --width 0.3 --load 4000 --slip 0 0.1 0.2 [--gravity 1.62] [--json]

Without --model/--rigid/--flexible it prints every combination of sinkage model and
wheel kind (flexible and rigid), which is the reference wheel's traction table.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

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
    p.add_argument("--model", choices=("lyasko", "equilibrium"), action="append",
                   help="sinkage model (repeatable) [both]")
    kind = p.add_mutually_exclusive_group()
    kind.add_argument("--rigid", action="store_true", help="only the rigid-rim baseline")
    kind.add_argument("--flexible", action="store_true", help="only the flexible wheel")
    p.add_argument("--float32", action="store_true", help="run in float32 (default float64)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    return parser


def _table(title: str, slips, result) -> str:
    heads = ["slip"] + [f"{short} [{unit}]" for _, short, unit, _ in QUANTITIES]
    rows = []
    for index, slip in enumerate(slips):
        if int(result.status[index]) != 0:
            from .status import describe
            rows.append([f"{slip:.2f}", "invalid: " + "; ".join(describe(int(result.status[index])))])
            continue
        rows.append([f"{slip:.2f}"] + [f"{float(getattr(result, name)[index]) * scale:.2f}"
                                       for name, _, _, scale in QUANTITIES])
    widths = [max(len(h), *(len(r[i]) for r in rows if len(r) > i)) for i, h in enumerate(heads)]
    line = lambda cells: "  ".join(c.rjust(widths[i]) if i < len(widths) and len(cells) == len(heads) else c
                                   for i, c in enumerate(cells))
    return "\n".join([title, line(heads)] + [line(r) for r in rows])


def predict(args) -> int:
    import jax

    if not args.float32:
        jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    import flexwheel_jax as fw

    soil = fw.JLU_M1.replace(gravity=args.gravity)
    models = args.model or ["lyasko", "equilibrium"]
    kinds = [False] if args.flexible else [True] if args.rigid else [False, True]
    slips = jnp.asarray(args.slip)
    out = []
    try:
        for rigid in kinds:
            wheel = fw.Wheel(diameter=args.diameter, width=args.width, lam=args.lam,
                             lug_height=args.lug_height, rebound=args.rebound, rigid=rigid)
            fw.validate_inputs(wheel, soil, args.load, slips)
            for model in models:
                result = fw.traction(wheel, soil, args.load, slips, sinkage_model=model, check=False)
                out.append((("rigid" if rigid else "flexible"), model, result))
    except ValueError as error:
        print(f"flexwheel: error: {error}", file=sys.stderr)
        return 2
    if args.json:
        payload = {
            "inputs": {k: v for k, v in vars(args).items() if k not in ("command", "json")},
            "results": [
                {"wheel": kind, "sinkage_model": model, "slip": list(map(float, args.slip)),
                 "valid": [bool(v) for v in result.valid],
                 **{name: [float(v) for v in getattr(result, name)] for name, *_ in QUANTITIES}}
                for kind, model, result in out
            ],
        }
        print(json.dumps(payload, indent=2))
        return 0
    print(f"D = {args.diameter} m, B = {args.width} m, lambda = {args.lam}, W = {args.load} N, "
          f"JLU-M-1, g = {args.gravity} m/s^2")
    for kind, model, result in out:
        print()
        print(_table(f"{kind} wheel, {model} sinkage", args.slip, result))
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    if args.command == "predict":
        return predict(args)
    return 2  # pragma: no cover


if __name__ == "__main__":
    sys.exit(main())
