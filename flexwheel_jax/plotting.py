"""Figure and output helpers shared by the scripts in experiments/ and optimize/.

Imported only by scripts, never by the physics modules (params, static, contact, traction)
nor by the drivers (sweep, design, ...). Importing it selects matplotlib's non-interactive
"Agg" backend, so scripts run headless.

Quantities are stored in SI units (m, N, N·m, rad) and *displayed* in the units of
`QUANTITIES` (e.g. sinkage in mm, angles in degrees); CSV columns carry SI units in their
names (`sinkage_m`, `drawbar_pull_N`).
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path
from typing import Iterable, Mapping, NamedTuple, Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

__all__ = [
    "pareto_figure",
    "robust_figure",
    "Quantity",
    "QUANTITIES",
    "DEFAULT_OUT",
    "label",
    "display",
    "column_name",
    "OUT_HELP",
    "QUICK_HELP",
    "script_parser",
    "add_design_point",
    "output_dir",
    "write_csv",
    "figure",
    "save_figure",
    "masked",
    "plot_curves",
    "contour_map",
    "plt",
]

#: Default output directory of the experiment scripts (git-ignored).
DEFAULT_OUT = Path(__file__).resolve().parents[1] / "experiments" / "out"


class Quantity(NamedTuple):
    """How a named quantity is shown: symbol, display unit, SI unit, factor SI -> display."""

    title: str
    unit: str
    si_unit: str
    scale: float = 1.0


QUANTITIES: dict[str, Quantity] = {
    # Traction outputs
    "sinkage": Quantity("Sinkage z'", "mm", "m", 1e3),
    "entry_angle": Quantity("Entry angle θ1", "deg", "rad", 180.0 / np.pi),
    "exit_angle": Quantity("Exit angle θ2", "deg", "rad", 180.0 / np.pi),
    "flat_angle": Quantity("Flat half-angle θc", "deg", "rad", 180.0 / np.pi),
    "deformation": Quantity("Deformation δ", "mm", "m", 1e3),
    "thrust": Quantity("Thrust H", "N", "N"),
    "tread_thrust": Quantity("Tread thrust F_p", "N", "N"),
    "compaction_resistance": Quantity("Compaction resistance R_c", "N", "N"),
    "bulldozing_resistance": Quantity("Bulldozing resistance R_b", "N", "N"),
    "drawbar_pull": Quantity("Drawbar pull DP", "N", "N"),
    "torque": Quantity("Driving torque T", "N·m", "Nm"),
    "vertical_force": Quantity("Vertical force F_z", "N", "N"),
    "status": Quantity("Status flags", "-", "flags"),
    # Gradients (sweep(..., gradients=...))
    "drawbar_pull_per_width": Quantity("d DP / d B", "N/m", "N/m"),
    "drawbar_pull_per_diameter": Quantity("d DP / d D", "N/m", "N/m"),
    # Inputs
    "slip": Quantity("Slip ratio i", "-", "-"),
    "load": Quantity("Load W", "N", "N"),
    "diameter": Quantity("Diameter D", "m", "m"),
    "width": Quantity("Width B", "m", "m"),
    "lam": Quantity("Equivalent-width coefficient λ", "-", "-"),
    "k1": Quantity("Stiffness k1", "kN/m", "N/m", 1e-3),
    "k2": Quantity("Stiffness k2", "kN/m²", "N/m2", 1e-3),
    "lug_height": Quantity("Lug height h_b", "mm", "m", 1e3),
    "rebound": Quantity("Rebound ratio ρ", "-", "-"),
    "n": Quantity("Sinkage exponent n", "-", "-"),
    "kc": Quantity("Cohesive modulus k_c", "kN/m^(n+1)", "N/m^(n+1)", 1e-3),
    "kphi": Quantity("Frictional modulus k_φ", "kN/m^(n+2)", "N/m^(n+2)", 1e-3),
    "c": Quantity("Cohesion c", "kPa", "Pa", 1e-3),
    "phi": Quantity("Friction angle φ", "deg", "rad", 180.0 / np.pi),
    "K": Quantity("Shear modulus K", "mm", "m", 1e3),
    "density": Quantity("Density ρ_s", "kg/m³", "kg/m3"),
    "gravity": Quantity("Gravity g", "m/s²", "m/s2"),
}


def _quantity(name: str) -> Quantity:
    return QUANTITIES.get(name, Quantity(name, "-", "-"))


def label(name: str) -> str:
    """Axis label with display unit, e.g. "Sinkage z' (mm)"."""
    q = _quantity(name)
    return f"{q.title} ({q.unit})"


def display(name: str, values) -> np.ndarray:
    """SI values converted to the display unit of `name`."""
    return np.asarray(values, float) * _quantity(name).scale


def column_name(name: str) -> str:
    """CSV column name with its SI unit, e.g. "drawbar_pull_N" (dimensionless: just the name)."""
    unit = _quantity(name).si_unit
    if unit in ("-", "flags"):
        return name
    return f"{name}_{unit.replace('^', '').replace('/', 'per').replace('(', '').replace(')', '')}"


#: --out and --quick help texts of `script_parser` unless a script states its own.
OUT_HELP = "output directory (default: experiments/out/, created if missing)"
QUICK_HELP = "small grid for smoke tests (same outputs, coarser)"


def script_parser(description: str, epilog: str | None = None, *, out_help: str = OUT_HELP,
                  quick_help: str = QUICK_HELP) -> argparse.ArgumentParser:
    """An argument parser with the options every experiment script shares: --out and --quick.

    Building it also switches on the persistent compilation cache of the scripts
    (`flexwheel_jax.cache`; ``FLEXWHEEL_CACHE_DIR=off`` disables it), so a second run of a
    study loads its compiled kernels instead of compiling them again.

    Args:
        description, epilog: shown by --help (the epilog verbatim, e.g. the module docstring).
        out_help: help text of --out (the output directory, default `DEFAULT_OUT`).
        quick_help: help text of --quick, saying what the smoke-test run makes smaller.
    """
    from .cache import enable_compilation_cache
    from .script_arguments import output_directory

    enable_compilation_cache()
    parser = argparse.ArgumentParser(description=description, epilog=epilog,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=output_directory, default=DEFAULT_OUT, help=out_help)
    parser.add_argument("--quick", action="store_true", help=quick_help)
    return parser


def add_design_point(parser: argparse.ArgumentParser, slip_help: str = "slip ratio i of the design point (-)") -> None:
    """Add the options of one operating point: --diameter, --width, --lam, --load, --slip, --gravity, --model.

    Defaults: the reference wheel (D 1.0 m, B 0.3 m, lambda 0.75) at W = 4000 N, i = 0.2, on
    JLU-M-1 at g = 9.81 m/s^2 (soil-bin conditions), the default `Model()` (flexible wheel,
    Lyasko slip sinkage). SI units. `model_from_args(args)` turns the options into a `Model`.
    """
    from .params import REFERENCE_WHEEL          # the physics stays importable without matplotlib
    from .script_arguments import quantity

    parser.add_argument("--diameter", type=quantity("diameter"), default=float(REFERENCE_WHEEL.diameter), help="wheel diameter D (m)")
    parser.add_argument("--width", type=quantity("width"), default=float(REFERENCE_WHEEL.width), help="wheel width B (m)")
    parser.add_argument("--lam", type=quantity("lam"), default=float(REFERENCE_WHEEL.lam),
                        help="equivalent-width coefficient lambda (-)")
    parser.add_argument("--load", type=quantity("load"), default=4000.0, help="vertical wheel load W (N)")
    parser.add_argument("--slip", type=quantity("slip"), default=0.2, help=slip_help)
    parser.add_argument("--gravity", type=quantity("gravity"), default=9.81, help="gravity of the soil environment (m/s^2)")
    add_model_options(parser)


def design_point(args):
    """(wheel, soil, model) of the options added by `add_design_point`: the wheel (D, B, lambda; the
    reference wheel's other fields) on JLU-M-1 at the given gravity, checked with `validate_inputs`
    together with the load and slip (a clear SystemExit naming the field, its value and range)."""
    from .params import JLU_M1, Wheel, validate_inputs

    model = model_from_args(args)
    wheel = Wheel(diameter=args.diameter, width=args.width, lam=args.lam)
    soil = JLU_M1.replace(gravity=args.gravity)
    try:
        validate_inputs(wheel, soil, args.load, args.slip, model=model)
    except ValueError as error:
        raise SystemExit(f"error: {error}") from None
    return wheel, soil, model


def add_model_options(parser: argparse.ArgumentParser) -> None:
    """Add --contact, --sinkage, --bulldozing, --tread (the static choices of `fw.Model`; defaults per contact)."""
    from .model import BULLDOZING, CONTACTS, SINKAGES, TREADS

    parser.add_argument("--contact", choices=CONTACTS, default="flexible", help="contact family [flexible]")
    parser.add_argument("--sinkage", choices=SINKAGES, default=None,
                        help="sinkage model of the source's contacts [lyasko; wong_reece: equilibrium]")
    parser.add_argument("--bulldozing", choices=BULLDOZING, default=None,
                        help="bulldozing term [source; wong_reece: none]")
    parser.add_argument("--tread", choices=TREADS, default=None, help="tread term [source; wong_reece: none]")


def model_from_args(args):
    """The `fw.Model` of the options added by `add_model_options` (a clear SystemExit on a bad combination)."""
    from .model import Model

    try:
        return Model(contact=args.contact, sinkage=args.sinkage, bulldozing=args.bulldozing, tread=args.tread)
    except ValueError as error:
        raise SystemExit(f"error: {error}") from None


def output_dir(path: Path | str) -> Path:
    """Create the output directory (and parents) and return it."""
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    return path


def write_csv(path: Path | str, columns: Mapping[str, Sequence], valid: Sequence[bool] | None = None,
              keep: Iterable[str] = (), significant_digits: int | None = 10) -> Path:
    """Write equal-length columns to a CSV file with a header row.

    Where `valid` is False, every numeric column except those in `keep` (and `status`) is
    left empty, so placeholder numbers of invalid model points never reach the file.
    Cells that are None (e.g. a missing measurement, or a statistic a row does not have) are
    left empty too. Floats are written with `significant_digits` significant digits (default
    10), or, with None, as the shortest text that reads back to the same float64 (`repr`).
    """
    names = list(columns)
    data = [np.asarray(columns[n]) for n in names]
    rows = len(data[0]) if data else 0
    if any(len(d) != rows for d in data):
        raise ValueError("write_csv: columns differ in length")
    mask = np.ones(rows, bool) if valid is None else np.asarray(valid, bool)
    keep = set(keep) | {"status"}
    float_text = repr if significant_digits is None else f"{{:.{significant_digits}g}}".format
    path = Path(path)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(names)
        for r in range(rows):
            row = []
            for name, column in zip(names, data):
                value = column[r]
                if value is None or (not mask[r] and name not in keep):
                    row.append("")
                elif isinstance(value, (float, np.floating)):
                    row.append(float_text(float(value)))
                else:
                    row.append(str(value))
            writer.writerow(row)
    return path


def figure(rows: int, cols: int, size: tuple[float, float]):
    """(fig, axes) with a constrained layout (room for a suptitle and colour bars); axes is 2-D."""
    return plt.subplots(rows, cols, figsize=size, layout="constrained", squeeze=False)


def save_figure(fig, path: Path | str, dpi: int = 130) -> Path:
    """Lay out (unless the figure has a layout engine), save (format by suffix) and close a figure."""
    path = Path(path)
    if fig.get_layout_engine() is None:
        fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def masked(values, valid) -> np.ma.MaskedArray:
    """Values with invalid model points masked (they are drawn as gaps, not as numbers)."""
    return np.ma.masked_array(np.asarray(values, float), mask=~np.asarray(valid, bool))


def plot_curves(ax, x_name: str, x, curves: Mapping[str, tuple], y_name: str, title: str | None = None,
                legend_title: str | None = None, styles: Mapping[str, dict] | None = None) -> None:
    """A family of curves y(x) on one axes, in display units, invalid points as gaps.

    Args:
        ax: matplotlib axes.
        x_name, y_name: quantity names (for labels and unit conversion).
        x: SI values of the abscissa.
        curves: legend label -> (y SI values, valid mask).
        styles: optional legend label -> extra `ax.plot` keyword arguments.
    """
    for name, (y, valid) in curves.items():
        ax.plot(display(x_name, x), masked(display(y_name, y), valid), label=name,
                **(styles or {}).get(name, {}))
    ax.set_xlabel(label(x_name))
    ax.set_ylabel(label(y_name))
    if title:
        ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(title=legend_title, fontsize="small", title_fontsize="small")


def contour_map(ax, x_name: str, x, y_name: str, y, z_name: str, z, valid, title: str | None = None,
                levels: int = 15, cmap: str = "viridis") -> None:
    """Filled contour map z(x, y) with z indexed [x, y], in display units, with a colour bar."""
    xx, yy = np.meshgrid(display(x_name, x), display(y_name, y), indexing="ij")
    zz = masked(display(z_name, z), valid)
    filled = ax.contourf(xx, yy, zz, levels=levels, cmap=cmap)
    ax.contour(xx, yy, zz, levels=filled.levels, colors="k", linewidths=0.3, alpha=0.5)
    bar = ax.figure.colorbar(filled, ax=ax)
    bar.set_label(label(z_name))
    ax.set_xlabel(label(x_name))
    ax.set_ylabel(label(y_name))
    if title:
        ax.set_title(title)


def pareto_figure(front, path, reference=None, label: str = "epsilon-constraint front (this library)",
                  others: Sequence = ()) -> None:
    """Three panels of a `design.pareto.ParetoFront`: the front (with the trade-off slope at each
    point), the design variables along it, and which limits are active where.

    Args:
        front: the `ParetoFront`.
        path: output PNG.
        reference: optional (A, B) reference point of a hypervolume, marked on the front.
        label: legend label of the front.
        others: extra fronts to overlay, as (label, values (n, 2) in display units) pairs.
    """
    a, b = front.objectives
    values = front.values()
    unit_a, unit_b = front.units
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6), constrained_layout=True)
    ax = axes[0]
    ax.plot(values[:, 1], values[:, 0], "o-", color="tab:blue", label=label, ms=5)
    for name, other in others:
        other = np.asarray(other)
        ax.plot(other[:, 1], other[:, 0], "x", ms=5, alpha=0.7, label=name)
    for p in front.points:
        if p["trade_off"] is not None:
            ax.annotate(f"{p['trade_off']:.3g}", (p[b], p[a]), textcoords="offset points", xytext=(5, 4), fontsize=7)
    if reference is not None:
        ax.plot(reference[1], reference[0], "s", color="black", ms=5, label="hypervolume reference")
    ax.set_xlabel(f"{b} ({unit_b})")
    ax.set_ylabel(f"{a} ({unit_a})")
    ax.set_title(f"front; labels: trade-off d {a} / d {b} ({unit_a} per {unit_b})", fontsize=9)
    ax.legend(fontsize=8)
    ax = axes[1]
    for name, color in (("diameter", "tab:red"), ("width", "tab:green"), ("lam", "tab:purple")):
        ax.plot(values[:, 1], [p[name] for p in front.points], "o-", ms=4, color=color,
                label=f"{name} ({'m' if name != 'lam' else '-'})")
    ax.set_xlabel(f"{b} ({unit_b})")
    ax.set_title("design variables along the front", fontsize=9)
    ax.legend(fontsize=8)
    ax = axes[2]
    active = lambda p: p["active_limits"] + p.get("active_bounds", [])
    names = sorted({n for p in front.points for n in active(p)})
    for row, name in enumerate(names):
        xs = [p[b] for p in front.points if name in active(p)]
        ax.plot(xs, [row] * len(xs), "s", ms=7)
    ax.set_yticks(range(len(names)), names, fontsize=8)
    ax.set_ylim(-0.8, max(len(names), 1) - 0.2)
    ax.set_xlabel(f"{b} ({unit_b})")
    ax.set_title(f"active limits and bounds ({b}: the epsilon row)", fontsize=9)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)


#: Panels of `robust_figure`: (quantity, display scale from SI, unit, the limit kind drawn on it).
_ROBUST_PANELS = {False: (("drawbar_pull", 1.0, "N", "drawbar_pull_min"), ("sinkage", 1e3, "mm", "sinkage")),
                  True: (("mission_energy", 1.0 / 3.6, "Wh/km", "mission_energy"),
                         ("deformation", 1e3, "mm", "deformation"), ("sinkage", 1e3, "mm", "sinkage"),
                         ("gradeability", 180.0 / np.pi, "deg", "gradeability"))}


def robust_figure(result, path, bins: int = 120) -> None:
    """Distributions of drawbar pull and sinkage (a mission: energy, deformation, sinkage, gradeability) of a robust
    optimum and of the nominal optimum on the verification samples (`DesignResult.robust_samples`), with
    the limits and the objective's statistic marked.

    Invalid samples (the model cannot represent them) are left out of the histograms and counted in
    the legend, as are the samples beyond the 0.1 % and 99.9 % quantiles (the axis range); the
    probabilities in the legend count invalid samples as violations (`design.verification`).
    """
    problem, robust = result.problem, result.robust
    colors = {"robust": "tab:blue", "nominal": "tab:orange"}
    panels = _ROBUST_PANELS[problem.mission is not None]
    rows = (len(panels) + 1) // 2
    fig, axes = plt.subplots(rows, 2, figsize=(13, 4.8 * rows), constrained_layout=True)
    for ax, (quantity, scale, unit, kind_shown) in zip(np.ravel(axes), panels):
        _robust_panel(ax, result, quantity, scale, unit, kind_shown, colors, bins)
    u = problem.uncertainty
    fig.suptitle(f"{problem.name}: {robust['verification_samples']:,} fresh soil samples ({u.distribution}); "
                 f"robust D = {result.diameter:.3g} m, B = {result.width:.3g} m, lam = {result.lam:.3g}; nominal "
                 f"D, B, lam = {', '.join(f'{v:.3g}' for v in robust['nominal_design']['design'])}", fontsize=10)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    save_figure(fig, path)


def _robust_panel(ax, result, quantity, scale, unit, kind_shown, colors, bins) -> None:
    """One histogram of `robust_figure`: both designs, the objective's statistic, the limits on `kind_shown`."""
    problem, robust, samples = result.problem, result.robust, result.robust_samples
    shown = np.concatenate([np.asarray(d[quantity])[np.asarray(d["valid"], bool)] * scale for d in samples.values()])
    span = (float(np.quantile(shown, 0.001)), float(np.quantile(shown, 0.999)))    # long tails cut, counted
    for label_, data in samples.items():
        valid = np.asarray(data["valid"], bool)
        values = np.asarray(data[quantity])[valid] * scale
        stats = robust[label_]
        outside = int(np.count_nonzero((values < span[0]) | (values > span[1])))
        text = f"{label_} design ({np.count_nonzero(~valid)} invalid, {outside} outside the axis)"
        if quantity == problem.objective:
            value = stats["objective"]["statistic"]["estimate"] * scale
            ax.axvline(value, color=colors[label_], ls="--", lw=1.2)
            text += f": {problem.statistic_label} = {value:.4g} {unit}"
        ax.hist(values, bins=bins, range=span, density=True, histtype="stepfilled", alpha=0.45,
                color=colors[label_], label=text)
    for name, check in robust["robust"]["limits"].items():
        kind = name[len("chance["):-1] if name.startswith("chance[") else name
        if kind != kind_shown:
            continue
        shares = ", ".join(f"{label_} {robust[label_]['limits'][name]['violation_probability']['estimate']:.3f}"
                           for label_ in samples)
        bound = f" (allowed {check['probability']:g})" if check["probability"] is not None else " (nominal limit)"
        ax.axvline(check["limit"] * scale, color="tab:red", lw=1.6,
                   label=f"limit {check['limit'] * scale:.4g} {unit}; P(violated): {shares}{bound}")
    ax.set_xlabel(f"{quantity.replace('_', ' ')} ({unit})")
    ax.set_ylabel(f"probability density (1/{unit})")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper left" if quantity == "sinkage" else "upper right")
