"""Speed and accuracy benchmark of flexwheel_jax against a plain SciPy implementation.

Measures, in one run (float64 throughout):

* forward rate of `fw.sweep` on a slip x width x diameter grid (default 64^3 = 262,144 points),
  after compilation, best of --repeats runs, for the source's flexible wheel with the "lyasko"
  and "equilibrium" sinkage models and for the Wong–Reece wheel (`fw.Model(contact="wong_reece")`);
* the rate of the plain SciPy implementation (`experiments/scipy_model.py`: adaptive `quad`
  for every integral, `brentq` for every root) on a random sample of the same grid points,
  and the ratio of the two rates;
* accuracy of the fast path against that adaptive reference on random points of the design
  box (D 0.4-2.0 m, B 0.1-0.8 m, lambda 0.3-1.0, load 100-20000 N, slip 0-0.95, n 0.5-1.5,
  phi 20-45 deg): largest error of drawbar pull (relative to the load), torque (relative to
  load x radius) and sinkage (relative to itself), for both sinkage models and Wong–Reece;
* cost of the gradient of drawbar pull with respect to (diameter, width, lam) on the same
  grid (static balance once per geometry, vmapped over slip; forward mode `jacfwd` with the
  three tangents, and reverse mode with one `vjp` per point plus one vjp of the static solve
  per geometry), as a multiple of the forward cost of the same computation; and of
  `fw.sweep(..., gradients=("diameter", "width", "lam"))` as a multiple of the forward sweep.
  Each ratio's two computations are timed in alternation, best of --repeats each
  (`interleaved_best`), so that both see the same spells of the machine;
* compilation time of the forward (sweep) and gradient functions;
* peak memory (resident set size) of a process that runs the sweep once;
* full runs only: the default mission's optimum and 16-point front after compilation, and the
  whole-process wall times of `optimize/size_wheel.py` and `flexwheel predict`, each with a
  fresh cache directory (cold) and then three times again (warm: compilation cache and exported
  kernels; the median of the three, and their range).

Prints a table and writes <out>/benchmark.json.

The CPU cores are used as separate JAX devices (JAX_NUM_CPU_DEVICES, default: every core),
which `fw.sweep` and the gradient benchmark split the grid over; set --devices 1 for a
single device. Timings depend on what else runs on the machine: the JSON records the load
average before and after.

Examples:
    python experiments/benchmark.py                 # full benchmark (a few minutes on 2 cores)
    python experiments/benchmark.py --quick         # smoke test (small grid, few points)
    python experiments/benchmark.py --grid 32 --scipy-points 100 --out /tmp/bench
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def parse_args(argv=None):
    from flexwheel_jax import script_arguments as arg   # imports JAX, but does not start its backend

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    parser.add_argument("--quick", action="store_true",
                        help="smoke test: 8^3 grid, 2 repeats, 6 SciPy points, 10 accuracy points, no memory probe")
    parser.add_argument("--grid", type=arg.count(2), default=None, help="points per axis of the slip x width x diameter grid (default 64)")
    parser.add_argument("--repeats", type=arg.count(1), default=None, help="timed repeats of each measurement; the best is kept (default 5)")
    parser.add_argument("--scipy-points", type=arg.count(1), default=None, help="grid points evaluated with SciPy (default 100)")
    parser.add_argument("--accuracy-points", type=arg.count(1), default=None, help="random points of the accuracy check (default 200)")
    parser.add_argument("--load", type=arg.quantity("load"), default=3750.0, help="wheel load of the grid (N, default 3750)")
    parser.add_argument("--nodes", type=arg.count(2), default=None, help="quadrature nodes (default: the library default)")
    parser.add_argument("--devices", type=arg.count(1), default=None,
                        help="JAX CPU devices (default: JAX_NUM_CPU_DEVICES if set, else the number of cores)")
    parser.add_argument("--no-memory", action="store_true", help="skip the peak-memory subprocess")
    parser.add_argument("--seed", type=int, default=0, help="seed of the random samples")
    parser.add_argument("--out", type=arg.output_directory, default=HERE / "out", help="output directory (default experiments/out)")
    parser.add_argument("--memory-probe", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    defaults = dict(grid=8, repeats=2, scipy_points=6, accuracy_points=10) if args.quick else \
        dict(grid=64, repeats=5, scipy_points=100, accuracy_points=200)
    for name, value in defaults.items():
        if getattr(args, name) is None:
            setattr(args, name, value)
    if args.quick:
        args.no_memory = True
    return args


ARGS = parse_args() if __name__ == "__main__" else None
import jax  # noqa: E402

if ARGS is not None:        # before the first computation starts JAX's backend; children inherit the variable
    devices = ARGS.devices or int(os.environ.get("JAX_NUM_CPU_DEVICES", 0)) or os.cpu_count() or 1
    os.environ["JAX_NUM_CPU_DEVICES"] = str(devices)
    jax.config.update("jax_num_cpu_devices", devices)

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from jax.sharding import Mesh, NamedSharding  # noqa: E402
from jax.sharding import PartitionSpec as P  # noqa: E402

import flexwheel_jax as fw  # noqa: E402
from flexwheel_jax.static import solve_static  # noqa: E402
from flexwheel_jax.traction import traction_from_static  # noqa: E402

sys.path.insert(0, str(HERE))
import scipy_model  # noqa: E402

SWEEP = getattr(fw, "sweep", None)
#: The benchmarked models by name (the JSON keys).
MODELS = {"lyasko": fw.Model(), "equilibrium": fw.Model(sinkage="equilibrium"),
          "wong_reece": fw.Model(contact="wong_reece")}
GEOMETRY_CHUNK = 64          # geometries per chunk in the gradient benchmark (x grid slips points)


def grid_axes(n):
    """The benchmark grid: slip 0-0.8, width 0.1-0.8 m, diameter 0.4-2.0 m (n points each)."""
    return dict(slip=np.linspace(0.0, 0.8, n), width=np.linspace(0.1, 0.8, n), diameter=np.linspace(0.4, 2.0, n))


def best_of(fn, repeats):
    """(first call seconds, best of `repeats` further calls, last result)."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return first, best, out


def interleaved_best(calls: dict, repeats: int) -> dict:
    """Best seconds of each of `calls` (name -> function, compiled already: one call each first) over
    `repeats` rounds that call each once in turn. A ratio of two of them then compares times taken
    in the same spells of the machine, whose speed drifts by +-30 % over a run: measured apart,
    the gradient sweep's ratio to the forward sweep came out at 1.88x and 3.71x in two runs of
    the same code."""
    for fn in calls.values():
        jax.block_until_ready(fn())
    best = {name: math.inf for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            t0 = time.perf_counter()
            jax.block_until_ready(fn())
            best[name] = min(best[name], time.perf_counter() - t0)
    return best


def git_commit():
    """The checked-out commit (with "+changes" if the tree differs from it), or None outside git."""
    try:
        run = lambda *a: subprocess.run(["git", *a], cwd=HERE, capture_output=True, text=True, timeout=10)
        head = run("rev-parse", "--short", "HEAD")
        if head.returncode != 0:
            return None
        dirty = run("status", "--porcelain", "--untracked-files=no").stdout.strip()
        return head.stdout.strip() + ("+changes" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return None


def load_average():
    try:
        return list(os.getloadavg())
    except OSError:
        return None


# ----------------------------------------------------------------------------- forward (sweep)
def run_sweep(axes, load, model, nodes, gradients=()):
    kwargs = dict(model=MODELS[model], gradients=gradients)
    if nodes is not None:
        kwargs["nodes"] = nodes
    return SWEEP(fw.REFERENCE_WHEEL, fw.JLU_M1, load, **axes, **kwargs)


def _sweep_row(axes, first, best, result) -> dict:
    """The JSON row of a timed sweep: its first call, its best call (s) and what follows from them."""
    points = math.prod(len(v) for v in axes.values())
    return dict(points=points, first_call_s=first, best_s=best, rate_per_s=points / best,
                compile_s=max(first - best, 0.0), valid_fraction=float(np.mean(result.valid)))


def bench_forward(args, axes, model):
    first, best, result = best_of(lambda: run_sweep(axes, args.load, model, args.nodes), args.repeats)
    return _sweep_row(axes, first, best, result), result


def bench_gradient_sweep(args, axes, derivatives):
    """`fw.sweep(..., gradients=derivatives)` (lyasko): its first call, then --repeats calls in alternation
    with the forward sweep (`interleaved_best`); `cost_vs_forward` is the ratio of the two bests."""
    forward = lambda: run_sweep(axes, args.load, "lyasko", args.nodes)
    gradients = lambda: run_sweep(axes, args.load, "lyasko", args.nodes, derivatives)
    t0 = time.perf_counter()
    result = jax.block_until_ready(gradients())
    first = time.perf_counter() - t0
    paired = interleaved_best({"forward": forward, "gradients": gradients}, args.repeats)
    return dict(_sweep_row(axes, first, paired["gradients"], result), paired_best_s=paired,
                cost_vs_forward=paired["gradients"] / paired["forward"])


# ----------------------------------------------------------------------------- SciPy baseline
def scipy_wheel(diameter, width):
    return dict(scipy_model.REFERENCE_WHEEL, diameter=float(diameter), width=float(width))


def scipy_point(wheel, soil, load, slip, model):
    """The SciPy reference of one benchmarked model (dict of outputs; ValueError where it has no solution)."""
    if model == "wong_reece":
        return scipy_model.wong_reece(wheel, soil, load, slip)
    return scipy_model.traction(wheel, soil, load, slip, model)


def bench_scipy(args, axes, sweep_result, model="lyasko", points=None):
    """Rate of the SciPy reference on `points` (default --scipy-points) random points of the grid."""
    rng = np.random.default_rng(args.seed)
    shape = tuple(len(v) for v in axes.values())
    flat = rng.choice(math.prod(shape), size=min(points or args.scipy_points, math.prod(shape)), replace=False)
    index = np.unravel_index(flat, shape)
    slips, widths, diameters = (axes[k][i] for k, i in zip(("slip", "width", "diameter"), index))
    times, errors, rejected = [], [], 0
    for s, b, d, idx in zip(slips, widths, diameters, zip(*index)):
        t0 = time.perf_counter()
        try:
            ref = scipy_point(scipy_wheel(d, b), scipy_model.JLU_M1, args.load, float(s), model)
        except ValueError:
            ref = None
            rejected += 1
        times.append(time.perf_counter() - t0)
        if ref is not None and sweep_result.valid[idx]:
            errors.append(abs(float(sweep_result.drawbar_pull[idx]) - ref["drawbar_pull"]) / args.load)
    total = sum(times)
    return dict(model=model, points=len(times), rejected=rejected, seconds=total, rate_per_s=len(times) / total,
                max_drawbar_pull_error_vs_sweep=max(errors) if errors else None)


# ----------------------------------------------------------------------------- accuracy
def accuracy_points(count, seed):
    rng = np.random.default_rng(seed + 1)
    return dict(diameter=rng.uniform(0.4, 2.0, count), width=rng.uniform(0.1, 0.8, count),
                lam=rng.uniform(0.3, 1.0, count), load=np.exp(rng.uniform(np.log(100.0), np.log(20000.0), count)),
                slip=rng.uniform(0.0, 0.95, count), n=rng.uniform(0.5, 1.5, count),
                phi=np.radians(rng.uniform(20.0, 45.0, count)))


def bench_accuracy(args, model):
    pts = accuracy_points(args.accuracy_points, args.seed)
    wheel = fw.Wheel(diameter=jnp.asarray(pts["diameter"]), width=jnp.asarray(pts["width"]), lam=jnp.asarray(pts["lam"]))
    soil = fw.JLU_M1.replace(n=jnp.asarray(pts["n"]), phi=jnp.asarray(pts["phi"]))
    kwargs = {} if args.nodes is None else dict(nodes=args.nodes)
    fast = fw.traction(wheel, soil, jnp.asarray(pts["load"]), jnp.asarray(pts["slip"]), model=MODELS[model],
                       check=False, **kwargs)
    worst = dict(drawbar_pull=0.0, torque=0.0, sinkage=0.0)
    valid = rejected = disagree = 0
    seconds = 0.0
    for i in range(args.accuracy_points):
        w = dict(scipy_model.REFERENCE_WHEEL, diameter=pts["diameter"][i], width=pts["width"][i], lam=pts["lam"][i])
        s = dict(scipy_model.JLU_M1, n=pts["n"][i], phi=pts["phi"][i])
        t0 = time.perf_counter()
        try:
            ref = scipy_point(w, s, pts["load"][i], pts["slip"][i], model)
        except ValueError:
            ref = None
        seconds += time.perf_counter() - t0
        ok = int(fast.status[i]) == 0
        if ref is None:
            rejected += 1
            disagree += ok
            continue
        if not ok:
            disagree += 1
            continue
        valid += 1
        load, radius = pts["load"][i], 0.5 * pts["diameter"][i]
        worst["drawbar_pull"] = max(worst["drawbar_pull"], abs(float(fast.drawbar_pull[i]) - ref["drawbar_pull"]) / load)
        worst["torque"] = max(worst["torque"], abs(float(fast.torque[i]) - ref["torque"]) / (load * radius))
        worst["sinkage"] = max(worst["sinkage"], abs(float(fast.sinkage[i]) - ref["sinkage"]) / ref["sinkage"])
    return dict(model=model, points=args.accuracy_points, valid=valid, rejected_by_reference=rejected,
                validity_disagreements=disagree, reference_seconds=seconds,
                max_error={k: v for k, v in worst.items()})


# ----------------------------------------------------------------------------- gradient
def _grid_functions(slips, load, nodes):
    """Forward and gradient of drawbar pull on (geometry, slip) with one static solve per geometry."""
    soil = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), fw.JLU_M1)
    base = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float64), fw.REFERENCE_WHEEL)
    load = jnp.asarray(load, jnp.float64)
    kwargs = {} if nodes is None else dict(nodes=nodes)

    def drawbar_over_slips(params):
        diameter, width, lam = params[0], params[1], params[2]
        wheel = base.replace(diameter=diameter, width=width, lam=lam)
        static = solve_static(wheel, soil, load, **kwargs)
        traction = jax.vmap(lambda i: traction_from_static(static, wheel, soil, load, i, fw.Model(), **kwargs))(slips)
        return jnp.where(traction.status == 0, traction.drawbar_pull, 0.0)

    float_fields = [f.name for f in dataclasses.fields(fw.StaticState) if f.name not in ("status", "steps")]

    def reverse_mode(params):
        """Reverse mode per point, with the static solve differentiated once per geometry.

        The static state's Jacobian with respect to (D, B, lam) comes from one forward-mode
        pass (3 tangents) per geometry; each (geometry, slip) point then needs one reverse
        pass through `traction_from_static` and a 3 x (static fields) product.
        """
        wheel_of = lambda p: base.replace(diameter=p[0], width=p[1], lam=p[2])
        def floats_of(p):
            state = solve_static(wheel_of(p), soil, load, **kwargs)
            return {f: getattr(state, f) for f in float_fields}, state

        # One static solve per geometry: its values and its Jacobian (3 tangents, forward mode).
        static_jacobian, static = jax.jacfwd(floats_of, has_aux=True)(params)   # field -> (3,)

        def one(slip):
            def drawbar(floats, p):
                state = fw.StaticState(**floats, status=static.status, steps=static.steps)
                tr = traction_from_static(state, wheel_of(p), soil, load, slip, fw.Model(), **kwargs)
                return tr.drawbar_pull, tr.status

            # Invalid points are masked after the reverse pass (their gradients are finite
            # placeholders); a mask inside would be recomputed in every backward node loop.
            _, vjp, status = jax.vjp(drawbar, {f: getattr(static, f) for f in float_fields}, params, has_aux=True)
            cot_floats, cot_params = vjp(jnp.ones((), params.dtype))
            grad = cot_params + sum(cot_floats[f] * static_jacobian[f] for f in float_fields)
            return jnp.where(status == 0, grad, 0.0)

        return jax.vmap(one)(slips)                                 # (slips, 3)

    forward = lambda p: drawbar_over_slips(p)                       # (slips,)
    forward_mode = jax.jacfwd(drawbar_over_slips)                    # (slips, 3)

    def chunked(fn):
        def run(params):                                            # params (geometries, 3)
            return jax.lax.map(fn, params, batch_size=GEOMETRY_CHUNK)
        return run

    return {"forward": chunked(forward), "jacfwd": chunked(forward_mode), "vjp": chunked(reverse_mode)}


def bench_gradient(args, axes):
    devices = jax.devices()
    mesh = Mesh(np.array(devices), ("g",))
    sharding = NamedSharding(mesh, P("g"))
    widths, diameters = np.meshgrid(axes["width"], axes["diameter"], indexing="ij")
    params = np.stack([diameters.ravel(), widths.ravel(), np.full(widths.size, fw.REFERENCE_WHEEL.lam)], axis=-1)
    pad = (-len(params)) % len(devices)
    params = np.concatenate([params, np.repeat(params[-1:], pad, axis=0)])
    params = jax.device_put(jnp.asarray(params), sharding)
    points = widths.size * len(axes["slip"])
    fns = _grid_functions(jnp.asarray(axes["slip"]), args.load, args.nodes)
    out, compiled = {}, {}
    for name, fn in fns.items():
        # Each device maps over its own block of geometries (as fw.sweep does).
        block = jax.shard_map(fn, mesh=mesh, in_specs=P("g"), out_specs=P("g"), check_vma=False)
        jitted = jax.jit(block, in_shardings=sharding, out_shardings=sharding)
        t0 = time.perf_counter()
        compiled[name] = jitted.lower(params).compile()
        out[name] = dict(compile_s=time.perf_counter() - t0)
    best = interleaved_best({name: functools.partial(fn, params) for name, fn in compiled.items()}, args.repeats)
    for name, seconds in best.items():
        out[name].update(best_s=seconds, rate_per_s=points / seconds)
    for name in ("jacfwd", "vjp"):
        out[name]["cost_vs_forward"] = out[name]["best_s"] / out["forward"]["best_s"]
    best = min(("jacfwd", "vjp"), key=lambda k: out[k]["best_s"])
    out["best_mode"] = best
    out["points"] = points
    return out


# ----------------------------------------------------------------------------- memory
def _proc_status_mb(field):
    """VmRSS / VmHWM (peak resident set) of this process in MB, from /proc (Linux); ru_maxrss otherwise.

    (ru_maxrss of a child can report its parent's peak; VmHWM belongs to this address space.)
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith(field + ":"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def memory_probe(args):
    """Run in a subprocess: resident memory before and peak after one sweep (compile + run)."""
    axes = grid_axes(args.grid)
    jax.block_until_ready(jnp.zeros(1))                       # backend initialised before "before"
    before = _proc_status_mb("VmRSS")
    result = run_sweep(axes, args.load, "lyasko", args.nodes)
    peak = _proc_status_mb("VmHWM")
    print(json.dumps(dict(rss_before_mb=before, peak_rss_mb=peak, increase_mb=peak - before,
                          points=int(result.drawbar_pull.size),
                          output_mb=sum(np.asarray(getattr(result, f)).nbytes for f in fw.Traction.__dataclass_fields__) / 2**20)))


def bench_memory(args):
    command = [sys.executable, str(Path(__file__).resolve()), "--memory-probe", "--grid", str(args.grid),
               "--load", str(args.load), "--devices", str(len(jax.devices()))]
    if args.nodes is not None:
        command += ["--nodes", str(args.nodes)]
    proc = subprocess.run(command, capture_output=True, text=True, env=dict(os.environ), timeout=1800)
    if proc.returncode != 0:
        return dict(error=proc.stderr[-2000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


# ----------------------------------------------------------------------------- report
TARGETS = dict(forward_rate=1_000_000, scipy_ratio=1500, accuracy=1e-8, gradient_cost=3.0, compile_s=10.0,
               mission_optimum_s=2.0, pareto_front_s=10.0, size_wheel_cold_s=10.0, size_wheel_warm_s=3.0,
               predict_warm_s=2.0)

#: The whole-process runs of `bench_processes`: (label, command after the Python executable).
PROCESSES = (("size_wheel", [str(HERE.parent / "optimize" / "size_wheel.py"), "--quiet"]),
             ("predict", ["-m", "flexwheel_jax.cli", "predict"]))


#: Warm runs of each whole-process measurement after its cold one.
WARM_RUNS = 3


def bench_processes(args):
    """Whole-process wall times of `optimize/size_wheel.py` and `flexwheel predict`: a fresh cache
    directory (cold: compilation and export), then the same command `WARM_RUNS` times again (warm:
    both caches; the median, since one warm run varies by +-0.5 s on this machine). The processes
    run without ``JAX_NUM_CPU_DEVICES`` and ``PYTHONDONTWRITEBYTECODE`` (set in this project's
    sandbox), as a user's shell starts them: the cold run may find the library's bytecode written
    by an earlier run (0.2 s of its imports)."""
    import tempfile

    out = {}
    for label, command in PROCESSES:
        with tempfile.TemporaryDirectory() as cache, tempfile.TemporaryDirectory() as outputs:
            env = dict(os.environ, FLEXWHEEL_CACHE_DIR=cache, MPLBACKEND="Agg")
            # As a user starts them: one device, and Python's default of keeping the bytecode of the
            # modules it compiles (an editable install's own modules have none until a run writes
            # it; recompiling them from source costs every process 0.2 s of imports).
            env.pop("JAX_NUM_CPU_DEVICES", None)
            env.pop("PYTHONDONTWRITEBYTECODE", None)
            extra = ["--json", str(Path(outputs) / "r.json"), "--plot", str(Path(outputs) / "r.png")] \
                if label == "size_wheel" else []
            times = []
            for _ in range(1 + WARM_RUNS):
                started = time.perf_counter()
                proc = subprocess.run([sys.executable] + command + extra, capture_output=True, text=True, env=env,
                                      timeout=1800)
                times.append(time.perf_counter() - started)
                if proc.returncode != 0:
                    return dict(error=f"{label}: {proc.stderr[-2000:]}")
            out[label] = dict(cold_s=times[0], warm_s=float(np.median(times[1:])), warm_runs_s=times[1:])
    return out


MISSION = HERE.parent / "optimize" / "problems" / "pressurized_rover_mission.toml"


def bench_mission(args):
    """The default mission: its optimum (8 starts) and its 16-point front, timed after compilation."""
    import flexwheel_jax.design as fwd

    problem = fwd.load_problem(MISSION)
    options = fwd.Options(starts=8, lanes=14)          # one kernel for the optimum and the front
    started = time.perf_counter()
    fwd.warm_up(problem, options)
    compile_s = time.perf_counter() - started
    started = time.perf_counter()
    result = fwd.optimize(problem, options)
    optimum_s = time.perf_counter() - started
    started = time.perf_counter()
    front = fwd.pareto_front(problem, options, points=16)
    front_s = time.perf_counter() - started
    return dict(compile_s=compile_s, optimum_s=optimum_s, optimum_evaluations=result.evaluations,
                status=result.status, mission_energy=result.mission_energy, front_s=front_s,
                front_points=len(front.points), front_evaluations=front.evaluations)


def _warm_words(process: dict) -> str:
    """'median of 3 warm runs (2.8-3.1 s)' for a whole-process row (one run: 'second run')."""
    runs = process.get("warm_runs_s") or [process["warm_s"]]
    if len(runs) == 1:
        return "second run"
    return f"median of {len(runs)} warm runs ({min(runs):.1f}-{max(runs):.1f} s)"


def table(res) -> str:
    fwd, eq, sp, grad = res["forward"]["lyasko"], res["forward"]["equilibrium"], res["scipy"], res["gradient"]
    mark = lambda ok: "yes" if ok else "NO"
    acc = res["accuracy"]
    g = grad[grad["best_mode"]]
    rows = [
        ("forward, fw.sweep lyasko", f"{fwd['rate_per_s']:,.0f} evaluations/s ({fwd['points']:,} points in {fwd['best_s']:.3f} s)",
         f">= {TARGETS['forward_rate']:,}", mark(fwd["rate_per_s"] >= TARGETS["forward_rate"])),
        ("forward, fw.sweep equilibrium", f"{eq['rate_per_s']:,.0f} evaluations/s ({eq['best_s']:.3f} s)",
         f">= {TARGETS['forward_rate']:,}", mark(eq["rate_per_s"] >= TARGETS["forward_rate"])),
    ]
    if "wong_reece" in res["forward"]:
        wr = res["forward"]["wong_reece"]
        rows.append(("forward, fw.sweep wong_reece", f"{wr['rate_per_s']:,.0f} evaluations/s ({wr['best_s']:.3f} s)",
                     f">= {TARGETS['forward_rate']:,}", mark(wr["rate_per_s"] >= TARGETS["forward_rate"])))
    rows += [
        ("SciPy quad + brentq (lyasko)", f"{sp['rate_per_s']:,.1f} evaluations/s ({sp['points']} points)", "", ""),
        ("speed-up over SciPy", f"{res['speedup_vs_scipy']:,.0f}x", f">= {TARGETS['scipy_ratio']}x",
         mark(res["speedup_vs_scipy"] >= TARGETS["scipy_ratio"])),
    ]
    if "scipy_equilibrium" in res:
        spe = res["scipy_equilibrium"]
        rows += [
            ("SciPy quad + brentq (equilibrium)", f"{spe['rate_per_s']:,.1f} evaluations/s ({spe['points']} points)", "", ""),
            ("speed-up over SciPy, equilibrium", f"{res['speedup_vs_scipy_equilibrium']:,.0f}x", "", ""),
        ]
    if "scipy_wong_reece" in res:
        spw = res["scipy_wong_reece"]
        rows += [
            ("SciPy quad + brentq (wong_reece)", f"{spw['rate_per_s']:,.1f} evaluations/s ({spw['points']} points)", "", ""),
            ("speed-up over SciPy, wong_reece", f"{res['speedup_vs_scipy_wong_reece']:,.0f}x", "", ""),
        ]
    for model, a in acc.items():
        e = a["max_error"]
        rows.append((f"max error vs SciPy, {model}",
                     f"DP {e['drawbar_pull']:.1e}, T {e['torque']:.1e}, z {e['sinkage']:.1e} ({a['valid']} valid points)",
                     f"<= {TARGETS['accuracy']:.0e}", mark(max(e.values()) <= TARGETS["accuracy"])))
    if "gradient_sweep" in res:
        gs = res["gradient_sweep"]
        rows.append(("fw.sweep(gradients=(D, B, lam))",
                     f"{gs['cost_vs_forward']:.2f}x forward ({gs['rate_per_s']:,.0f} points/s, every output and its 3 "
                     f"derivatives; compile {gs['compile_s']:.1f} s)", f"<= {TARGETS['gradient_cost']:.0f}x",
                     mark(gs["cost_vs_forward"] <= TARGETS["gradient_cost"])))
    rows += [
        ("gradient d DP/d(D, B, lam)",
         f"{g['cost_vs_forward']:.2f}x forward ({grad['best_mode']}; {g['rate_per_s']:,.0f} gradients/s; "
         f"other mode {grad['vjp' if grad['best_mode'] == 'jacfwd' else 'jacfwd']['cost_vs_forward']:.2f}x)",
         f"<= {TARGETS['gradient_cost']:.0f}x", mark(g["cost_vs_forward"] <= TARGETS["gradient_cost"])),
        ("compile, forward (sweep)", f"{fwd['compile_s']:.1f} s", f"<= {TARGETS['compile_s']:.0f} s",
         mark(fwd["compile_s"] <= TARGETS["compile_s"])),
        ("compile, gradient", f"{g['compile_s']:.1f} s", f"<= {TARGETS['compile_s']:.0f} s",
         mark(g["compile_s"] <= TARGETS["compile_s"])),
    ]
    mission = res.get("mission")
    if mission:
        rows += [
            ("mission optimum (default mission, 8 starts)",
             f"{mission['optimum_s']:.2f} s after compilation ({mission['optimum_evaluations']} design evaluations; "
             f"compile {mission['compile_s']:.1f} s)", f"< {TARGETS['mission_optimum_s']:.0f} s",
             mark(mission["optimum_s"] < TARGETS["mission_optimum_s"])),
            ("Pareto front, 16 points", f"{mission['front_s']:.1f} s after compilation ({mission['front_points']} "
             f"points, {mission['front_evaluations']} design evaluations)", f"< {TARGETS['pareto_front_s']:.0f} s",
             mark(mission["front_s"] < TARGETS["pareto_front_s"])),
        ]
    processes = res.get("processes")
    if processes and "error" not in processes:
        sw, pr = processes["size_wheel"], processes["predict"]
        rows += [
            ("python optimize/size_wheel.py, cold", f"{sw['cold_s']:.1f} s whole process, fresh cache",
             f"<= {TARGETS['size_wheel_cold_s']:.0f} s", mark(sw["cold_s"] <= TARGETS["size_wheel_cold_s"])),
            ("python optimize/size_wheel.py, warm", f"{sw['warm_s']:.1f} s whole process, {_warm_words(sw)}",
             f"<= {TARGETS['size_wheel_warm_s']:.0f} s", mark(sw["warm_s"] <= TARGETS["size_wheel_warm_s"])),
            ("flexwheel predict, warm", f"{pr['warm_s']:.1f} s whole process, {_warm_words(pr)}, cold {pr['cold_s']:.1f} s",
             f"<= {TARGETS['predict_warm_s']:.0f} s", mark(pr["warm_s"] <= TARGETS["predict_warm_s"])),
        ]
    mem = res.get("memory")
    if mem and "peak_rss_mb" in mem:
        rows.append((f"peak memory, {res['config']['grid']}^3 sweep",
                     f"{mem['peak_rss_mb']:.0f} MB peak RSS of the process, +{mem['increase_mb']:.0f} MB over "
                     f"the idle process (outputs {mem['output_mb']:.0f} MB)", "", ""))
    widths = [max(len(r[i]) for r in rows + [("quantity", "measured", "target", "met")]) for i in range(4)]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"
    out = [line(("quantity", "measured", "target", "met")), "|" + "|".join("-" * (w + 2) for w in widths) + "|"]
    out += [line(r) for r in rows]
    return "\n".join(out)


def main(args):
    if SWEEP is None:
        raise SystemExit("flexwheel_jax.sweep is not available")
    args.out.mkdir(parents=True, exist_ok=True)
    axes = grid_axes(args.grid)
    res = dict(config=dict(grid=args.grid, repeats=args.repeats, load=args.load, nodes=args.nodes or fw.DEFAULT_NODES,
                           devices=len(jax.devices()), cores=os.cpu_count(), jax=jax.__version__,
                           python=platform.python_version(), machine=platform.processor() or platform.machine(),
                           command=" ".join([Path(sys.executable).name] + sys.argv), commit=git_commit()),
               load_average_before=load_average())
    t_start = time.perf_counter()
    print(f"benchmark: grid {args.grid}^3, {len(jax.devices())} device(s), nodes {res['config']['nodes']}, "
          f"commit {res['config']['commit']}", flush=True)
    res["forward"], sweeps = {}, {}
    for model in MODELS:
        res["forward"][model], sweeps[model] = bench_forward(args, axes, model)
        print(f"  sweep {model}: {res['forward'][model]['rate_per_s']:,.0f}/s", flush=True)
    res["gradient_sweep"] = bench_gradient_sweep(args, axes, ("diameter", "width", "lam"))
    print(f"  gradient sweep (D, B, lam): {res['gradient_sweep']['cost_vs_forward']:.2f}x forward", flush=True)
    res["scipy"] = bench_scipy(args, axes, sweeps["lyasko"])
    res["speedup_vs_scipy"] = res["forward"]["lyasko"]["rate_per_s"] / res["scipy"]["rate_per_s"]
    print(f"  scipy lyasko: {res['scipy']['rate_per_s']:,.1f}/s", flush=True)
    # The equilibrium reference is ~20x slower per point (a brentq around the contact): fewer points.
    res["scipy_equilibrium"] = bench_scipy(args, axes, sweeps["equilibrium"], model="equilibrium",
                                           points=max(5, args.scipy_points // 4))
    res["speedup_vs_scipy_equilibrium"] = (res["forward"]["equilibrium"]["rate_per_s"]
                                           / res["scipy_equilibrium"]["rate_per_s"])
    print(f"  scipy equilibrium: {res['scipy_equilibrium']['rate_per_s']:,.1f}/s", flush=True)
    res["scipy_wong_reece"] = bench_scipy(args, axes, sweeps["wong_reece"], model="wong_reece",
                                          points=max(5, args.scipy_points // 2))
    res["speedup_vs_scipy_wong_reece"] = (res["forward"]["wong_reece"]["rate_per_s"]
                                          / res["scipy_wong_reece"]["rate_per_s"])
    print(f"  scipy wong_reece: {res['scipy_wong_reece']['rate_per_s']:,.1f}/s", flush=True)
    res["accuracy"] = {model: bench_accuracy(args, model) for model in MODELS}
    print("  accuracy: done", flush=True)
    res["gradient"] = bench_gradient(args, axes)
    print("  gradient: done", flush=True)
    if not args.quick:                   # the mission kernel compiles for about 100 s: full runs only
        res["mission"] = bench_mission(args)
        print(f"  mission: optimum {res['mission']['optimum_s']:.2f} s, front {res['mission']['front_s']:.1f} s",
              flush=True)
        res["processes"] = bench_processes(args)
        print(f"  whole processes: {res['processes']}", flush=True)
    if not args.no_memory:
        res["memory"] = bench_memory(args)
    res["load_average_after"] = load_average()
    res["seconds"] = time.perf_counter() - t_start
    text = table(res)
    res["table"] = text
    path = args.out / "benchmark.json"
    path.write_text(json.dumps(res, indent=2, default=float))
    print()
    print(text)
    if args.quick:
        print("\n(--quick smoke run: rates on an 8^3 grid are dominated by call overhead; the targets apply to the full run)")
    print(f"\nload average before/after: {res['load_average_before']} / {res['load_average_after']}")
    print(f"wrote {path}")


if __name__ == "__main__":
    if ARGS.memory_probe:
        memory_probe(ARGS)
    else:
        main(ARGS)
