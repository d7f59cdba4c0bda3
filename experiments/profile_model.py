"""Where the time goes: a stage profile and an XLA kernel profile of the traction model.

Stage profile (--stages, the default): CPU time of the static balance per geometry and of the
dynamic traction per (geometry, slip) point, on a slip x width x diameter grid (one JAX
device, float64), with compile times and the Newton step counts of the static solve.

Kernel profile (--kernels): the XLA kernels (fusions) of the dynamic stage that take the most
time, from a `jax.profiler` trace (best of --repeats), each with the operations it contains.

Only the physics API is used (`solve_static`, `traction_from_static`), so the same script
runs on earlier versions of the library (e.g. to measure a before/after).

Examples:
    python experiments/profile_model.py
    python experiments/profile_model.py --grid 32 --model equilibrium
    python experiments/profile_model.py --kernels --top 12
    python experiments/profile_model.py --micro
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import re
import resource
import sys
import tempfile
import time


def parse_args(argv=None):
    from flexwheel_jax import script_arguments as arg

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    parser.add_argument("--grid", type=arg.count(1), default=32, help="points per axis (default 32)")
    parser.add_argument("--model", default="lyasko", choices=("lyasko", "equilibrium"), help="sinkage model")
    parser.add_argument("--load", type=arg.quantity("load"), default=3750.0, help="wheel load (N)")
    parser.add_argument("--kernels", action="store_true", help="also print the kernel profile of the dynamic stage")
    parser.add_argument("--top", type=arg.count(1), default=15, help="kernels to list (default 15)")
    parser.add_argument("--repeats", type=arg.count(1), default=5, help="timed repeats (best kept)")
    parser.add_argument("--json", action="store_true", help="print the stage profile as JSON")
    parser.add_argument("--micro", action="store_true",
                        help="also time single operations on a (16384, 32) node array (XLA CPU codegen effects)")
    return parser.parse_args(argv)


ARGS = parse_args() if __name__ == "__main__" else None

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

import flexwheel_jax as fw  # noqa: E402
from flexwheel_jax.static import solve_static  # noqa: E402
from flexwheel_jax.traction import traction_from_static  # noqa: E402


def _cpu() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_utime


def stage_functions(n, model, load):
    f64 = lambda tree: jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), tree)
    soil, load = f64(fw.JLU_M1), jnp.asarray(load, jnp.float64)
    slips = jnp.linspace(0.0, 0.8, n)
    diameters, widths = jnp.meshgrid(jnp.linspace(0.4, 2.0, n), jnp.linspace(0.1, 0.8, n), indexing="ij")
    diameters, widths = diameters.ravel(), widths.ravel()
    wheel = lambda d, b: f64(fw.Wheel(diameter=d, width=b))
    # The flexible wheel with this sinkage model (before `fw.Model`, the sinkage model's name).
    model = fw.Model(sinkage=model) if hasattr(fw, "Model") else model

    def static(d, b):
        return solve_static(wheel(d, b), soil, load)

    def dynamic(state, d, b):
        run = lambda slip: traction_from_static(state, wheel(d, b), soil, load, slip, model).drawbar_pull
        return jax.vmap(run)(slips)

    static_fn = jax.jit(lambda D, B: jax.lax.map(lambda x: static(*x), (D, B), batch_size=256))
    dynamic_fn = jax.jit(lambda S, D, B: jax.lax.map(lambda x: dynamic(*x), (S, D, B), batch_size=64))
    return static_fn, dynamic_fn, (diameters, widths)


def timed(fn, args, repeats):
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    inner = max(1, int(0.2 / max(time.perf_counter() - t0, 1e-6)))   # >= ~0.2 s per sample (CPU clock ticks)
    best = float("inf")
    for _ in range(repeats):
        c0 = _cpu()
        for _ in range(inner):
            jax.block_until_ready(compiled(*args))
        best = min(best, (_cpu() - c0) / inner)
    return out, compile_s, best, compiled


def kernel_profile(compiled, args, top, repeats):
    """Total time per XLA thunk (best of `repeats` traces), with the ops each fusion contains."""
    best = None
    for _ in range(max(1, min(repeats, 3))):
        with tempfile.TemporaryDirectory() as directory:
            with jax.profiler.trace(directory, create_perfetto_trace=True):
                jax.block_until_ready(compiled(*args))
            path = glob.glob(f"{directory}/**/*.trace.json.gz", recursive=True)[0]
            events = json.load(gzip.open(path))["traceEvents"]
        totals, counts = collections.Counter(), collections.Counter()
        for event in events:
            if event.get("ph") == "X":
                totals[event["name"]] += event["dur"]
                counts[event["name"]] += 1
        if best is None or sum(totals.values()) < sum(best[0].values()):
            best = (totals, counts)
    totals, counts = best
    text = compiled.as_text()
    computations = {}
    for block in re.split(r"\n\n", text):
        m = re.match(r"\s*(?:ENTRY )?%?([\w.\-]+) ", block)
        if m:
            computations[m.group(1)] = block
    skip = ("ThunkExecutor", "$", "PjitFunction", "CommonPjRt", "SlinkyThreadPool", "ThreadpoolListener", "Handle ",
            "ParseArguments", "Allocate", "Wait ", "end:", "PythonRef", "while")
    rows = []
    for name, us in totals.most_common():
        if name.startswith(skip):
            continue
        m = re.search(r"%" + re.escape(name) + r" = (\S+) [^\n]*", text)
        shape, ops = "", ""
        if m:
            shape = m.group(1)
            called = re.search(r"calls=%([\w.\-]+)", m.group(0))
            body = computations.get(called.group(1), "") if called else m.group(0)
            found = collections.Counter(re.findall(r"= \w+\[[^\]]*\][^ ]* (\w[\w-]*)\(", body))
            ops = " ".join(f"{op}:{c}" for op, c in found.most_common(8)
                           if op not in ("parameter", "constant", "broadcast", "bitcast"))
        rows.append((us, counts[name], name, shape, ops))
        if len(rows) >= top:
            break
    return rows, sum(us for us, *_ in rows)


def micro_benchmarks(repeats):
    """ns per element of the operations that decide the node-loop cost on XLA's CPU backend."""
    import numpy as np

    from flexwheel_jax.soil_mechanics import positive_power, safe_power

    rows = 16384
    s = jnp.asarray(np.linspace(0.02, 0.98, 32))
    x = jnp.asarray(np.random.default_rng(0).uniform(0.5, 1.0, rows))
    n = jnp.full(rows, 1.03)
    contact = sys.modules["flexwheel_jax.contact"]
    series = getattr(contact, "_log_near_one", None)
    cases = {
        "exp": lambda x, n: jnp.exp(-x[:, None] * s),
        "log (jnp.log, float64)": lambda x, n: jnp.log(x[:, None] * s + 0.3),
        "log (series near one, contact._log_near_one)": (lambda x, n: series(x[:, None] * (1 - 0.5 * s))) if series else None,
        "expm1": lambda x, n: jnp.expm1(-x[:, None] * s),
        "power, double-where guard (safe_power)": lambda x, n: safe_power(x[:, None] * s, n[:, None]),
        "power, clamp guard (positive_power)": lambda x, n: positive_power(x[:, None] * s, n[:, None]),
    }
    out = {}
    for name, fn in cases.items():
        if fn is None:
            continue
        compiled = jax.jit(fn).lower(x, n).compile()
        jax.block_until_ready(compiled(x, n))
        best = float("inf")
        for _ in range(repeats):
            c0 = _cpu()
            for _ in range(20):
                jax.block_until_ready(compiled(x, n))
            best = min(best, (_cpu() - c0) / 20)
        out[name] = best / (rows * 32) * 1e9
        print(f"  {out[name]:6.2f} ns/element  {name}")
    return out


def main(args):
    static_fn, dynamic_fn, (diameters, widths) = stage_functions(args.grid, args.model, args.load)
    states, static_compile, static_cpu, _ = timed(static_fn, (diameters, widths), args.repeats)
    dyn_args = (states, diameters, widths)
    _, dynamic_compile, dynamic_cpu, compiled = timed(dynamic_fn, dyn_args, args.repeats)
    geometries, points = args.grid**2, args.grid**3
    steps = jax.device_get(states.steps)
    result = dict(library=fw.__file__, model=args.model, grid=args.grid, devices=1,
                  static_us_per_geometry=static_cpu / geometries * 1e6,
                  static_ns_per_point=static_cpu / points * 1e9,
                  dynamic_ns_per_point=dynamic_cpu / points * 1e9,
                  static_compile_s=static_compile, dynamic_compile_s=dynamic_compile,
                  static_newton_steps_mean=float(steps.mean()), static_newton_steps_max=int(steps.max()))
    if args.json:
        print(json.dumps(result))
    else:
        total = result["static_ns_per_point"] + result["dynamic_ns_per_point"]
        print(f"{fw.__file__}: {args.model}, {args.grid}^3 grid, 1 device, CPU time")
        print(f"  static balance : {result['static_us_per_geometry']:9.1f} us/geometry = {result['static_ns_per_point']:7.0f} ns/point "
              f"({100 * result['static_ns_per_point'] / total:4.1f} %), Newton steps mean {result['static_newton_steps_mean']:.2f} "
              f"max {result['static_newton_steps_max']}, compile {static_compile:.1f} s")
        print(f"  dynamic        : {result['dynamic_ns_per_point']:9.0f} ns/point ({100 * result['dynamic_ns_per_point'] / total:4.1f} %), "
              f"compile {dynamic_compile:.1f} s")
        print(f"  total          : {total:9.0f} ns/point -> {1e9 / total:,.0f} evaluations/s per core")
    if args.micro:
        print("\nsingle operations on a (16384, 32) float64 array (CPU time per element):")
        result["micro_ns_per_element"] = micro_benchmarks(args.repeats)
    if args.kernels:
        rows, shown = kernel_profile(compiled, dyn_args, args.top, args.repeats)
        print(f"\nkernels of the dynamic stage (wall time in the trace, {points} points):")
        for us, count, name, shape, ops in rows:
            print(f"  {us / 1e3:8.2f} ms {us / points * 1e3:6.0f} ns/pt {count:5d}x  {shape[:22]:22s} {ops[:90]}")
    return result


if __name__ == "__main__":
    sys.exit(0 if main(ARGS) else 1)
