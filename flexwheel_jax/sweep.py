"""Labelled traction grids: `sweep` evaluates the model on the Cartesian product of 1-D axes.

The `Model` (``model=fw.Model(contact="wong_reece")``, ...) chooses the equations; its static
choices cannot be swept (sweep each model separately), its coefficients can.

    result = fw.sweep(wheel, soil, 3750.0, slip=np.linspace(0, 0.8, 64),
                      width=np.linspace(0.2, 0.5, 64), diameter=np.linspace(0.8, 1.2, 64))
    result.drawbar_pull            # (64, 64, 64) array, axes in keyword order (slip, width, diameter)
    result.axis_names              # ("slip", "width", "diameter")
    result.axes["width"]           # the width values (m)

Any float field of `Wheel` (diameter, width, lam, k1, k2, lug_height, rebound), `Soil`
(n, kc, kphi, c, phi, K, density, gravity) or `Model` (a0, a1, lug_effect), plus `load` (N)
and `slip` (-), may be an axis
(a 1-D array) or a fixed override (a scalar). Fields not named keep the values in `wheel`,
`soil` and `load`. SI units throughout, as in `Wheel`/`Soil`.

How it is computed
------------------
The points are laid out internally as (geometry..., slip), where "geometry" is every swept
or fixed input except slip (the static balance depends on all of them, Eq. 1-11, and not on
slip). The flattened point axis is padded to a multiple of the device count and split into
one contiguous block per device (`jax.shard_map` over a 1-D `Mesh` with axis "points";
inputs are replicated, outputs carry `NamedSharding(mesh, P("points"))`). Each device

1. solves the static balance once for each geometry its block touches (`solve_static`,
   at most one geometry per device is solved twice, on a block boundary), and
2. evaluates `traction_from_static` for its points, reusing those static states for every
   slip. A model with a per-point vertical balance (the "equilibrium" sinkage, Wong–Reece)
   on a slip axis gives each device whole geometries instead and solves each geometry's slips
   in order, every solve starting from the linear extrapolation of the previous two slips'
   sinkages (`_along_slips`): one coarse Newton step instead of three, the same roots.

Both stages run in batches inside one `jit` (`jax.lax.map` with `batch_size`): the traction
stage in batches of `chunk_size` points (default 1024 on CPU, 256 with gradients, 65536 on
GPU/TPU); on CPU the stages with a per-point root iteration (the static balance; the
"equilibrium" traction without a slip axis) in batches of at most 128 (`ITERATION_BATCH`),
because a vmapped iteration runs until its slowest lane converges, and the slip scan in
batches of at most 256 rows (`SCAN_ROWS`), whose lanes all start next to their roots.
Batches are equal-sized (the block is padded by < 1 point per batch), so there is one loop
body to compile. The working memory is therefore bounded independently of the grid size:

    per device, float64, default nodes (XLA temporaries, `compiled.memory_analysis()`):
        ~0.7 MB + 1.4 kB * chunk_size + 250 B * (geometries in the device's block)
        (2.6 MB for the 64^3 slip x width x diameter grid at the default chunk_size;
        12.6 MB at chunk_size = 8192; the equilibrium model stays at ~2 MB)
    plus the outputs: 13 arrays, 100 B per point on the devices, arranged there into the
        requested axis order (another 100 B per point, `_grid`) and copied once to the host
        (100 B per point): 26 MB each for 64^3 points; with k gradients (k + 1) times that.

Validity: `sweep` validates its inputs eagerly: a name that is not a Wheel/Soil field,
`load` or `slip`, an axis that is not a non-empty 1-D array, or (with `check=True`, the
default) a value outside its valid range (the ranges and messages of
`flexwheel_jax.params.validate_inputs`) raises `ValueError`. Points the model cannot
represent (no static equilibrium, soil above the axle, ...) are NOT raised: they are
flagged per point in `result.status` (bit flags of `flexwheel_jax.status`, 0 = valid;
`result.valid` is the boolean mask) and their numbers are finite placeholders to be masked
out. With `check=False` out-of-range values are flagged too (`status.INVALID_INPUT`).

Devices and launch
------------------
The work is spread over `jax.devices()` (all devices of all processes):

* one CPU: nothing to do. To use several cores as separate devices, start Python with
  `JAX_NUM_CPU_DEVICES=2` (or `XLA_FLAGS=--xla_force_host_platform_device_count=2`);
* one or several GPUs: nothing to do, every visible GPU is used;
* several hosts: start the same script on every host, and call
  `jax.distributed.initialize(coordinator_address="host0:1234", num_processes=N,
  process_id=i)` (on SLURM/TPU/Kubernetes clusters `jax.distributed.initialize()` with no
  arguments) before the first JAX call; every process calls `sweep` with the same
  arguments and receives the full result (the shards are gathered with
  `jax.experimental.multihost_utils.process_allgather`).

`sweep` is an eager driver (it validates and returns host NumPy arrays); to differentiate
through the model, apply `jax.grad`/`jax.vmap` to `flexwheel_jax.traction_point`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import warnings

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P
from jaxtyping import ArrayLike

from . import status as st
from .model import MODEL_FIELDS, MODEL_RANGES, Model, as_model
from .params import (JLU_M1, OPERATING_RANGES, REFERENCE_WHEEL, SOIL_RANGES, WHEEL_RANGES, Soil, Wheel,
                     canonicalize, slip_in_range, validate_inputs)
from .quadrature import DEFAULT_NODES
from .static import StaticState, solve_static
from .traction import Traction, traction_from_static

__all__ = ["Sweep", "sweep", "AXIS_NAMES", "TRACTION_FIELDS", "GRADIENT_FIELDS", "DEFAULT_CHUNK_SIZE", "ITERATION_BATCH", "SCAN_ROWS",
           "SingleDeviceWarning"]

WHEEL_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Wheel))
SOIL_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Soil))
#: Every name `sweep` accepts as an axis or fixed override.
AXIS_NAMES: tuple[str, ...] = WHEEL_FIELDS + SOIL_FIELDS + MODEL_FIELDS + ("load", "slip")
#: The static choices of a `Model` (not sweepable).
_MODEL_CHOICES = ("contact", "sinkage", "bulldozing", "tread")
#: Points per device per batch, by JAX platform (bounds the working memory; see the module
#: docstring). On CPU 64-8192 run equally fast (measured, 2 cores); GPUs want wide batches.
DEFAULT_CHUNK_SIZE = {"cpu": 1024, "default": 65536}
#: The same for a sweep with `gradients`: on CPU, batches of 256 keep the linearisation's per-node
#: arrays in cache (64^3 benchmark grid, 3 inputs, 2 cores: kernel 233-242 ms at 256, 240-255 at
#: 512, 251-261 at 1024, 290 at 2048; the forward sweep runs equally fast from 256 to 1024).
GRADIENT_CHUNK_SIZE = {"cpu": 256, "default": 65536}
#: Largest batch of the stages with a per-point root iteration (the static balance, and the
#: traction of the "equilibrium" model), by platform: a vmapped while loop runs until its
#: slowest lane has converged, so on CPU smaller batches waste fewer steps (measured on 2
#: cores: 32-256 is best; batches of 8192 cost ~1.6-2x the CPU time). No cap on accelerators.
ITERATION_BATCH = {"cpu": 128, "default": None}
#: Rows (geometries) side by side in the slip scan of a per-point vertical balance (`_along_slips`),
#: by platform, at most the batch size: each scan step is one vmapped vertical-balance solve of that
#: many points, nearly all converging in one coarse Newton step. Measured on 2 cores (64^3 equilibrium
#: sweep, in-process, 10 interleaved rounds of best-of-3 each, median round): 128 rows 0.274-0.278 s,
#: 256 rows 0.264-0.273 s (three runs), 512 rows 0.269 s (one); Wong-Reece 0.227 s at 128, 0.222 s at
#: 256 (docs/performance.md).
SCAN_ROWS = {"cpu": 256, "default": None}


def _by_platform(table: dict, platform: str):
    return table.get(platform, table["default"])


TRACTION_FIELDS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(Traction))
#: The float outputs of `Traction`, the quantities `sweep(..., gradients=...)` differentiates.
GRADIENT_FIELDS: tuple[str, ...] = tuple(name for name in TRACTION_FIELDS if name != "status")
_MESH_AXIS = "points"


@dataclasses.dataclass(frozen=True, eq=False)
class Sweep:
    """A labelled grid of traction results.

    Attributes:
        traction: a `Traction` whose arrays (host NumPy) have one axis per swept name, in the
            order the axes were given (`axis_names`).
        axes: axis name -> 1-D NumPy array of its values (SI units), in axis order.
        fixed: name -> scalar value of every input that was not swept (wheel and soil
            fields, model coefficients, load, and slip when it was fixed).
        model: the `Model` (its static choices; coefficients that were fixed are in `fixed`).
        device_count: the number of devices the points were split over.
        gradients: with `sweep(..., gradients=names)`, {quantity: {name: array}}: the derivative
            of every float `Traction` field with respect to each named input on the grid, e.g.
            ``result.gradients["drawbar_pull"]["width"]`` (N/m), the shape of the grid; else {}.
            Invalid points hold finite placeholders (mask with `valid`).

    Every `Traction` field is also an attribute (`result.drawbar_pull`, `result.sinkage`,
    `result.status`, ...), as is `valid` (status == 0).
    """

    traction: Traction
    axes: dict[str, np.ndarray]
    fixed: dict[str, float]
    model: Model
    device_count: int
    gradients: dict[str, dict[str, np.ndarray]] = dataclasses.field(default_factory=dict)

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Names of the axes, in order."""
        return tuple(self.axes)

    @property
    def shape(self) -> tuple[int, ...]:
        """Grid shape, one entry per axis."""
        return tuple(len(v) for v in self.axes.values())

    @property
    def valid(self) -> np.ndarray:
        """True where the model represents the point (status == 0)."""
        return np.asarray(self.traction.status) == 0

    def axis(self, name: str) -> int:
        """Position of the axis called `name`."""
        try:
            return self.axis_names.index(name)
        except ValueError:
            raise KeyError(f"{name!r} is not an axis of this sweep {self.axis_names}") from None

    def __repr__(self) -> str:
        grid = " x ".join(f"{name}[{len(values)}]" for name, values in self.axes.items()) or "()"
        return (f"Sweep({grid}, model={self.model.label!r}, "
                f"valid={int(self.valid.sum())}/{self.valid.size}, devices={self.device_count})")

    def columns(self) -> dict[str, np.ndarray]:
        """Flat columns, one row per grid point (C order): the axis values, then every Traction field."""
        grids = np.meshgrid(*self.axes.values(), indexing="ij") if self.axes else []
        out = {name: np.ravel(g) for name, g in zip(self.axes, grids)}
        for name in TRACTION_FIELDS:
            out[name] = np.ravel(getattr(self.traction, name))
        return out


def _traction_property(name: str):
    def get(self):
        return getattr(self.traction, name)

    get.__doc__ = f"`Traction.{name}` over the grid (see `Traction`)."
    return property(get)


for _name in TRACTION_FIELDS:
    setattr(Sweep, _name, _traction_property(_name))
del _name


@dataclasses.dataclass(frozen=True)
class _Plan:
    """Static (hashable) description of one compiled sweep."""

    geometry_axes: tuple[str, ...]    # swept non-slip names, in the requested order
    geometry_shape: tuple[int, ...]
    slip_count: int                   # length of the slip axis (1 when slip is fixed)
    model: Model                      # static choices, default coefficients (hashable)
    nodes: int
    chunk: int                        # points per traction batch (divides per_device); rows with slip_scan
    per_device: int                   # points per device (padded)
    static_chunk: int                 # geometries per static batch (divides geometries_per_device)
    geometries_per_device: int        # static solves per device (padded)
    gradients: tuple[str, ...] = ()   # inputs to differentiate with respect to
    slip_scan: bool = False           # traction along the slip axis, each solve started from its neighbours'

    @property
    def geometry_count(self) -> int:
        return math.prod(self.geometry_shape)

    @property
    def point_count(self) -> int:
        return self.geometry_count * self.slip_count


def _split(count: int, chunk: int) -> tuple[int, int]:
    """(batch, padded count): the fewest equal batches of at most `chunk` covering `count`."""
    batches = -(-count // chunk)
    batch = -(-count // batches)
    return batch, batches * batch


_REFERENCE = ({f: getattr(REFERENCE_WHEEL, f) for f in WHEEL_FIELDS}
              | {f: getattr(JLU_M1, f) for f in SOIL_FIELDS}
              | {f: getattr(Model(), f) for f in MODEL_FIELDS} | {"load": 4000.0})
_RANGES = WHEEL_RANGES | SOIL_RANGES | MODEL_RANGES | {"load": OPERATING_RANGES["load"]}


def _in_range(x, rng):
    lo, hi, lo_in, hi_in, _ = rng
    above = (x >= lo) if lo_in else (x > lo)
    below = (x <= hi) if hi_in else (x < hi)
    return jnp.isfinite(x) & above & below


def _safe_fixed(base: dict) -> dict:
    """Fixed (unswept) inputs, each replaced by its reference value when out of its range."""
    return {name: jnp.where(_in_range(value, _RANGES[name]), value, jnp.asarray(_REFERENCE[name], value.dtype))
            for name, value in base.items() if name in _RANGES}


def _device_block(plan: _Plan, base: dict, geometry_values: tuple, slip_values):
    """Per-device work: the block of `plan.per_device` consecutive flat points of this device.

    Returns the block's `Traction`, and with `plan.gradients` also {quantity: (points, k)} of
    the derivatives of every float output with respect to the k named inputs.
    """
    start = jax.lax.axis_index(_MESH_AXIS).astype(jnp.int32) * plan.per_device
    first = start // plan.slip_count
    states = _static_stage(plan, base, geometry_values, first)

    # Stage 2: traction at every (geometry, slip) point of the block.
    point = jnp.minimum(start + jnp.arange(plan.per_device, dtype=jnp.int32), plan.point_count - 1)
    local_geometry = point // plan.slip_count - first
    slip_index = point % plan.slip_count

    # Inputs that are not swept enter the traction stage unbatched (the same scalar for every
    # point), so per-point work that depends only on them -- the quadrature weights of the
    # soil exponent n, the friction factors of phi -- is done once per chunk, not per point.
    # On valid points they equal the canonical per-geometry values bit for bit; on invalid
    # points (placeholders) out-of-range fixed values are replaced by the reference ones.
    fixed = _safe_fixed(base)

    def traction_point(x, start=None):
        g, s = x
        wheel, soil, load, model, static, ok, static_tangents = jax.tree_util.tree_map(lambda a: a[g], states)
        inputs = ({f: getattr(wheel, f) for f in WHEEL_FIELDS} | {f: getattr(soil, f) for f in SOIL_FIELDS}
                  | {f: getattr(model, f) for f in MODEL_FIELDS} | {"load": load} | fixed)
        slip = slip_values[s]
        ok = ok & slip_in_range(slip, model)
        inputs["slip"] = jnp.where(ok, slip, jnp.asarray(0.2, slip.dtype))
        flag = jnp.where(ok, 0, st.INVALID_INPUT).astype(jnp.int32)

        def run(static_floats, values):
            v = {**inputs, **dict(zip(plan.gradients, values))}
            state = dataclasses.replace(static, **static_floats)
            result = traction_from_static(state, Wheel(**{f: v[f] for f in WHEEL_FIELDS}),
                                          Soil(**{f: v[f] for f in SOIL_FIELDS}), v["load"], v["slip"],
                                          model.replace(**{f: v[f] for f in MODEL_FIELDS}), plan.nodes,
                                          start=start)
            return dataclasses.replace(result, status=result.status | flag)

        floats = {f: getattr(static, f) for f in _STATIC_FLOATS}
        values = tuple(inputs[name] for name in plan.gradients)
        if not plan.gradients:
            return run(floats, values)
        return _with_tangents(run, floats, values, static_tangents)

    if not plan.slip_scan:
        return jax.lax.map(traction_point, (local_geometry, slip_index), batch_size=plan.chunk)
    # The block holds whole geometries (rows of `slip_count` points): along each row the slips
    # are solved in order, batches of `plan.chunk` rows side by side.
    rows = plan.per_device // plan.slip_count
    along = jax.lax.map(lambda row: _along_slips(traction_point, row, slip_values),
                        (local_geometry.reshape(rows, plan.slip_count), slip_index.reshape(rows, plan.slip_count)),
                        batch_size=plan.chunk)
    return jax.tree_util.tree_map(lambda a: a.reshape((plan.per_device,) + a.shape[2:]), along)


def _along_slips(traction_point, row, slip_values):
    """`traction_point` at every slip of one geometry's row, in order, each vertical-balance solve
    starting from the linear extrapolation (in slip) of the last two valid points' sinkages (the
    last one's alone after the first valid point; the model's own start before it).

    The start changes only where the safeguarded iteration begins, so each point's root, flags
    and derivatives are those of a solve from any other start (to the iteration's tolerance):
    neighbouring slips' sinkages differ by ~1e-4 after extrapolation, against 5-25 % for the
    closed-form start, and the coarse iteration then stops after one step instead of three.
    """
    geometry, slip_index = row
    dtype = slip_values.dtype
    nan = jnp.asarray(jnp.nan, dtype)

    def step(carry, x):
        last, before, last_slip, before_slip = carry
        slip = slip_values[x[1]]
        spacing = last_slip - before_slip
        slope = jnp.where(jnp.isfinite(before) & (spacing != 0),
                          (last - before) / jnp.where(spacing != 0, spacing, 1.0), 0.0)
        out = traction_point(x, start=last + slope * (slip - last_slip))
        result = out[0] if isinstance(out, tuple) else out
        sinkage = jax.lax.stop_gradient(result.sinkage)
        valid = result.status == 0
        carry = (jnp.where(valid, sinkage, last), jnp.where(valid, last, before),
                 jnp.where(valid, slip, last_slip), jnp.where(valid, last_slip, before_slip))
        return carry, out

    zero = jnp.zeros((), dtype)
    return jax.lax.scan(step, (nan, nan, zero, zero), (geometry, slip_index))[1]


#: The float fields of a `StaticState` (the ones that carry derivatives).
_STATIC_FLOATS: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(StaticState)
                                        if f.name not in ("status", "steps"))


def _static_stage(plan: _Plan, base: dict, geometry_values: tuple, first):
    """Stage 1: the static balance of every geometry the block touches (and, with gradients, its
    derivatives with respect to the named inputs, one forward-mode pass of k tangents per geometry)."""
    geometry = jnp.minimum(first + jnp.arange(plan.geometries_per_device, dtype=jnp.int32),
                           plan.geometry_count - 1)
    indices, rest = [], geometry
    for length in reversed(plan.geometry_shape):
        indices.append(rest % length)
        rest = rest // length
    indices = indices[::-1]
    inputs = {name: values[index] for name, values, index in zip(plan.geometry_axes, geometry_values, indices)}
    # The slip does not enter the static balance: its static tangent is zero.
    static_names = tuple(name for name in plan.gradients if name != "slip")

    def solve(v):
        wheel = Wheel(**{f: v[f] for f in WHEEL_FIELDS})
        soil = Soil(**{f: v[f] for f in SOIL_FIELDS})
        model = plan.model.replace(**{f: v[f] for f in MODEL_FIELDS})
        wheel, soil, load, _, model, ok = canonicalize(wheel, soil, v["load"], model=model)
        return wheel, soil, load, model, solve_static(wheel, soil, load, model, plan.nodes), ok

    def static_point(item):
        _, x = item  # the geometry index rides along so the map has something to scan over
        v = {**base, **x}
        out = solve(v)
        if not plan.gradients:
            return (*out, ())

        def floats(values):
            state = solve({**v, **dict(zip(static_names, values))})[4]
            return {f: getattr(state, f) for f in _STATIC_FLOATS}

        jacobian = jax.jacfwd(floats)(tuple(v[name] for name in static_names)) if static_names else {}
        zero = jnp.zeros_like(out[4].sinkage)
        tangents = {f: jnp.stack([jacobian[f][static_names.index(name)] if name != "slip" else zero
                                  for name in plan.gradients]) for f in _STATIC_FLOATS}
        return (*out, tangents)

    return jax.lax.map(static_point, (geometry, inputs), batch_size=plan.static_chunk)


def _with_tangents(run, floats: dict, values: tuple, static_tangents: dict):
    """(Traction, {quantity: (k,)}): `run(floats, values)` and its derivatives with respect to each
    of the k `values`, through the static state too (`static_tangents[field][j]` = d field / d value_j).

    One `jax.linearize` (the primal computation is done once), then its linear map applied to
    each of the k tangents in turn. Measured against pushing the k tangents through one
    `jax.jvp` under `vmap` (64^3 benchmark grid, 3 inputs): 0.44 s against 0.59 s, because the
    node sums (`quadrature.node_sum`) of a (points, k, nodes) tangent run slower than k sums
    of (points, nodes) ones on XLA's CPU backend.
    """
    k = len(values)
    dtype = jnp.result_type(*values)
    basis = jnp.eye(k, dtype=dtype)

    primal, linear = jax.linearize(lambda a, b: _floats_of(run(a, b)), floats, values)
    columns = [linear({f: static_tangents[f][j] for f in floats}, tuple(basis[j, i] for i in range(k)))
               for j in range(k)]
    tangents = jax.tree_util.tree_map(lambda *c: jnp.stack(c), *columns)
    result = Traction(**{name: primal[name] for name in GRADIENT_FIELDS},
                      status=primal["status"].astype(jnp.int32))
    return result, {name: tangents[name] for name in GRADIENT_FIELDS}


def _floats_of(result: Traction) -> dict:
    """The float fields of a `Traction`, with the status riding along as a float (zero tangent)."""
    out = {name: getattr(result, name) for name in GRADIENT_FIELDS}
    out["status"] = jax.lax.stop_gradient(result.status.astype(result.drawbar_pull.dtype))
    return out


@functools.lru_cache(maxsize=64)
def _compiled(plan: _Plan, mesh: Mesh, slip_axis: int | None = None, arranged: bool = False):
    """The jitted, sharded evaluation for one plan (cached: one compile per plan).

    arranged=False: the flat, padded outputs, sharded by point. arranged=True: the outputs as
    grids in the requested axis order (`_grid`), `slip_axis` the slip axis's place in it (None:
    slip fixed), the sharding left to XLA.
    """
    block = jax.shard_map(functools.partial(_device_block, plan), mesh=mesh,
                          in_specs=(P(), P(), P()), out_specs=P(_MESH_AXIS), check_vma=False)
    if not arranged:
        return jax.jit(block, out_shardings=NamedSharding(mesh, P(_MESH_AXIS)))
    return jax.jit(lambda *args: jax.tree_util.tree_map(lambda x: _grid(plan, slip_axis, x), block(*args)))


def _grid(plan: _Plan, slip_axis: int | None, x):
    """A flat output (padded points,) or tangent (padded points, k) as the grid of the requested
    axis order, (*shape) or (k, *shape).

    Done by XLA inside the sweep's kernel rather than by NumPy on the host: its transpose of
    the 13 outputs of the 64^3 benchmark grid (slip first) takes ~14 ms against ~30 ms for
    NumPy's strided copy of the host arrays, plus ~7 ms against 6-24 ms for the transfer.
    """
    grid = x[: plan.point_count].reshape(plan.geometry_shape + (plan.slip_count,) + x.shape[1:])
    if x.ndim == 2:                                   # tangents: the k inputs first
        grid = jnp.moveaxis(grid, -1, 0)
    lead = x.ndim - 1
    return grid[..., 0] if slip_axis is None else jnp.moveaxis(grid, -1, lead + slip_axis)


@functools.lru_cache(maxsize=8)
def _mesh(devices: tuple) -> Mesh:
    return Mesh(np.array(devices, dtype=object), (_MESH_AXIS,))


def _replicated(value: np.ndarray, mesh: Mesh):
    """A global, replicated jax.Array of a host value (works across processes)."""
    sharding = NamedSharding(mesh, P())
    return jax.make_array_from_callback(value.shape, sharding, lambda index: value[index])


def _to_host(x) -> np.ndarray:
    if getattr(x, "is_fully_addressable", True):
        return np.asarray(x)
    from jax.experimental import multihost_utils

    return np.asarray(multihost_utils.process_allgather(x, tiled=True))


def _float_dtype(values) -> np.dtype:
    dtypes = [np.asarray(v).dtype for v in values]
    floats = [d for d in dtypes if np.issubdtype(d, np.floating)]
    dtype = np.result_type(*floats) if floats else np.dtype(float)
    # float64 only when x64 is enabled; float32 (or float16, bfloat16 inputs) otherwise.
    return np.dtype(jax.dtypes.canonicalize_dtype(np.promote_types(dtype, np.float32)))


def _validate(base: dict, swept: dict, model: Model) -> None:
    """Range checks with `validate_inputs` semantics over every value of every axis.

    The valid ranges are intervals, so each axis is checked at its extremes (min and max;
    NaN propagates into both), each placed on its own dimension: the cross-field conditions
    (Bekker modulus kc/(lam B) + kphi > 0; k1 or k2 > 0) then see every extreme combination,
    which is where they fail first.
    """
    names = list(swept)

    def values(name):
        if name not in swept:
            return np.asarray(base[name], float)
        v = np.asarray(swept[name], float)
        i = names.index(name)
        return np.array([v.min(), v.max()]).reshape((1,) * i + (2,) + (1,) * (len(names) - i - 1))

    wheel = Wheel(**{f: values(f) for f in WHEEL_FIELDS})
    soil = Soil(**{f: values(f) for f in SOIL_FIELDS})
    model = model.replace(**{f: values(f) for f in MODEL_FIELDS})
    try:
        validate_inputs(wheel, soil, values("load"), values("slip"), model)
    except ValueError as err:
        raise ValueError(f"sweep: {err}") from None


@dataclasses.dataclass(frozen=True)
class _Prepared:
    plan: _Plan
    mesh: Mesh
    args: tuple                       # (base, geometry values, slip values), replicated jax.Arrays
    swept: dict[str, np.ndarray]
    fixed: dict[str, float]


def _check_gradients(gradients) -> tuple[str, ...]:
    names = (gradients,) if isinstance(gradients, str) else tuple(gradients)
    unknown = [name for name in names if name not in AXIS_NAMES]
    if unknown:
        raise ValueError(f"sweep: gradients with respect to {', '.join(map(repr, unknown))}: not an input; "
                         f"valid names are {', '.join(AXIS_NAMES)}")
    if len(set(names)) != len(names):
        raise ValueError(f"sweep: gradients {names} name an input twice")
    return names


def _prepare(wheel: Wheel, soil: Soil, load, axes: dict, model: Model, nodes: int,
             chunk_size: int | None, check: bool, gradients: tuple[str, ...] = ()) -> _Prepared:
    """Validate the call eagerly and build the plan and the device inputs."""
    gradients = _check_gradients(gradients)
    if not isinstance(wheel, Wheel) or not isinstance(soil, Soil):
        raise ValueError("sweep(wheel, soil, load, ...): wheel must be a Wheel and soil a Soil")
    base_np, swept = _fixed_and_swept(wheel, soil, model, _named_axes(load, axes))
    static_model = Model(**model.choices())
    if check:
        _validate(base_np, swept, static_model)

    devices = tuple(jax.devices())
    geometry_axes = tuple(name for name in swept if name != "slip")
    slip_values = swept["slip"] if "slip" in swept else base_np.pop("slip").reshape(1)
    plan = _plan(geometry_axes, tuple(len(swept[name]) for name in geometry_axes), len(slip_values),
                 static_model, int(nodes), gradients, chunk_size, len(devices), devices[0].platform)
    mesh = _mesh(devices)
    args = ({name: _replicated(value, mesh) for name, value in base_np.items()},
            tuple(_replicated(swept[name], mesh) for name in geometry_axes),
            _replicated(slip_values, mesh))
    fixed = {name: float(value) for name, value in base_np.items()}
    if "slip" not in swept:
        fixed["slip"] = float(slip_values[0])
    return _Prepared(plan=plan, mesh=mesh, args=args, swept=swept, fixed=fixed)


def _named_axes(load, axes: dict) -> dict:
    """The call's axes and overrides by name, the positional load first; raises for an unknown
    name and for a missing or doubly given load or slip."""
    unknown = [name for name in axes if name not in AXIS_NAMES]
    if unknown:
        hint = (" (the Model's choices are static: sweep each model separately, model=fw.Model(...))"
                if set(unknown) & {"rigid", *_MODEL_CHOICES} else "")
        raise ValueError(f"sweep: {', '.join(map(repr, unknown))} is not a sweepable name{hint}; "
                         f"valid names are {', '.join(AXIS_NAMES)}")
    if load is not None:
        if "load" in axes:
            raise ValueError("sweep: load given both positionally and as a keyword")
        if np.ndim(load) != 0:
            raise ValueError("sweep: a positional load must be a scalar; to sweep the load pass "
                             "load=[...] as a keyword, at the position of its axis")
        axes = {"load": load, **axes}
    if "load" not in axes:
        raise ValueError("sweep: the load (N) is required, positionally or as load=[...]")
    if "slip" not in axes:
        raise ValueError("sweep: slip is required (a 1-D array of slips for an axis, or a scalar)")
    return axes


def _fixed_and_swept(wheel: Wheel, soil: Soil, model: Model, axes: dict) -> tuple[dict, dict]:
    """({name: 0-d array} of every input that is not swept, {name: 1-D array} of the axes, in the
    call's order), all in the call's float dtype; raises for a non-real, empty or >1-D axis and for
    a traced or non-scalar field of the wheel, soil or model."""
    base_values = ({f: getattr(wheel, f) for f in WHEEL_FIELDS} | {f: getattr(soil, f) for f in SOIL_FIELDS}
                   | {f: getattr(model, f) for f in MODEL_FIELDS})
    swept: dict[str, np.ndarray] = {}
    for name, value in axes.items():
        arr = np.asarray(value)
        if not (np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)):
            raise ValueError(f"sweep: {name} must be real numbers, got dtype {arr.dtype}")
        if arr.ndim == 0:
            base_values[name] = arr
        elif arr.ndim == 1:
            if arr.size == 0:
                raise ValueError(f"sweep: axis {name!r} is empty")
            swept[name] = arr
        else:
            raise ValueError(f"sweep: axis {name!r} must be 1-D (or a scalar), got shape {arr.shape}")
    for name, value in base_values.items():
        if isinstance(value, jax.core.Tracer):
            raise ValueError("sweep is an eager driver and cannot be traced; "
                             "use jax.vmap(flexwheel_jax.traction_point) under jit/grad")
        if np.ndim(value) != 0:
            raise ValueError(f"sweep: the {name} of the given wheel/soil/model must be a scalar "
                             f"(shape {np.shape(value)}); sweep it as an axis instead")
    dtype = _float_dtype(list(base_values.values()) + list(swept.values()))
    base_np = {name: np.asarray(value, dtype) for name, value in base_values.items() if name not in swept}
    return base_np, {name: np.asarray(value, dtype) for name, value in swept.items()}


def _plan(geometry_axes: tuple[str, ...], geometry_shape: tuple[int, ...], slip_count: int, model: Model,
          nodes: int, gradients: tuple[str, ...], chunk_size: int | None, device_count: int,
          platform: str) -> _Plan:
    """The batches of a sweep of that shape over `device_count` devices (the module docstring)."""
    point_count = math.prod(geometry_shape) * slip_count
    if point_count >= 2**31:
        raise ValueError(f"sweep: {point_count} points exceed 2^31 - 1; split the grid")
    default_chunk = GRADIENT_CHUNK_SIZE if gradients else DEFAULT_CHUNK_SIZE
    chunk = _by_platform(default_chunk, platform) if chunk_size is None else int(chunk_size)
    if chunk < 1:
        raise ValueError(f"sweep: chunk_size = {chunk_size} must be >= 1")
    capped = lambda table: min(chunk, _by_platform(table, platform) or chunk)
    iteration = capped(ITERATION_BATCH)
    # Equal batches (no remainder batch: one loop body to compile); padding < one per batch.
    geometry_count = math.prod(geometry_shape)
    # A per-point vertical balance along a slip axis: each device takes whole geometries and
    # solves their slips in order (`_along_slips`), in batches of `SCAN_ROWS` geometries.
    slip_scan = model.sinkage == "equilibrium" and slip_count > 1
    if slip_scan:
        batch, rows = _split(-(-geometry_count // device_count), capped(SCAN_ROWS))
        per_device = rows * slip_count
    else:
        batch = iteration if model.sinkage == "equilibrium" else chunk
        batch, per_device = _split(-(-point_count // device_count), batch)
    static_batch, static_count = _split(min(geometry_count, (per_device - 1) // slip_count + 2),
                                        iteration)
    return _Plan(geometry_axes=geometry_axes, geometry_shape=geometry_shape, slip_count=slip_count,
                 model=model, nodes=nodes, gradients=gradients,
                 chunk=batch, per_device=per_device, static_chunk=static_batch,
                 geometries_per_device=static_count, slip_scan=slip_scan)


def _run(prepared: _Prepared, slip_axis: int | None = None, arranged: bool = False):
    """The flat, padded device outputs (leaves of shape (devices * per_device, ...), sharded): a
    `Traction`, or (Traction, {quantity: (points, k)}) with gradients. arranged=True: the grids
    instead, (*shape) and (k, *shape) (`_grid`)."""
    return _compiled(prepared.plan, prepared.mesh, slip_axis, arranged)(*prepared.args)


class SingleDeviceWarning(UserWarning):
    """A large sweep runs on one CPU device of a multi-core machine (it could use every core)."""


#: Sweeps with at least this many points warn when they could use more CPU cores.
SINGLE_DEVICE_WARNING_POINTS = 65536
_warned_single_device = False


def single_device_hint(points: int, devices: int, platform: str, cores: int | None) -> str | None:
    """The advice for a sweep of `points` points on `devices` devices, or None if there is none.

    One XLA CPU device runs one kernel at a time on one core; `sweep` splits its points over
    devices, so a multi-core CPU is used fully only with one device per core.
    """
    if platform != "cpu" or devices > 1 or not cores or cores < 2 or points < SINGLE_DEVICE_WARNING_POINTS:
        return None
    return (f"fw.sweep: {points:,} points on 1 CPU device of a {cores}-core machine; start Python with "
            f"JAX_NUM_CPU_DEVICES={cores} (set before jax is imported) to spread them over every core "
            f"(about {cores}x faster)")


def sweep(wheel: Wheel, soil: Soil, load: ArrayLike | None = None, /, *,
          model: Model | None = None, nodes: int = DEFAULT_NODES,
          chunk_size: int | None = None, check: bool = True, gradients=(), **axes: ArrayLike) -> Sweep:
    """Traction on the grid spanned by 1-D axes of Wheel/Soil fields, load and slip.

    Args:
        wheel: the wheel; its fields are the values of every wheel input not swept.
        soil: the soil; likewise.
        load: vertical wheel load W (N), a scalar. To sweep the load, pass it as a keyword
            (`load=[...]`) at the position its axis should take.
        model: the `Model` (default `Model()`); its coefficients a0, a1, lug_effect are the
            values of those inputs when not swept (they may be axes).
        nodes: quadrature nodes on the front arc (rear and static arcs: `quadrature.segment_nodes`).
        chunk_size: points per device per batch (default `DEFAULT_CHUNK_SIZE`: 1024 on CPU,
            65536 on accelerators; with `gradients`, `GRADIENT_CHUNK_SIZE`: 256 on CPU); bounds
            the working memory to ~1 MB + 1.4 kB * chunk_size per device (float64, default
            nodes; see the module docstring). On CPU the iterative stages use batches of at
            most `ITERATION_BATCH` = 128, the slip scan of a vertical balance in batches of at most
            `SCAN_ROWS` = 256 rows.
        check: raise `ValueError` for values outside their valid range (default); with
            False they are flagged per point with `status.INVALID_INPUT` instead.
        gradients: names of inputs (any of `AXIS_NAMES`, swept or fixed) to differentiate every
            output with respect to, e.g. ``("diameter", "width", "lam")``: `result.gradients`.
            Forward mode, k tangents in one pass; the static balance and its derivatives are
            computed once per geometry (implicit differentiation through every root).
        **axes: name=values. A 1-D array makes an axis (the keyword order is the axis
            order); a scalar fixes that input. Names: `AXIS_NAMES`. `slip` is required
            (an axis or a scalar).

    Returns:
        A `Sweep`: `result.drawbar_pull` etc. have shape `result.shape`, one axis per swept
        name in the order given; `result.axes` holds the values. Points the model cannot
        represent are flagged in `result.status`, never raised.

    Raises:
        ValueError: an unknown name, a bad axis (not 1-D, empty), a missing load or slip,
            or (check=True) an out-of-range value.

    Warns:
        SingleDeviceWarning: once per process, for a sweep of >= 65,536 points on a single
            CPU device when the machine has more cores (see `single_device_hint`).
    """
    global _warned_single_device
    model = as_model(model)
    prepared = _prepare(wheel, soil, load, axes, model, nodes, chunk_size, check, gradients)
    plan, swept = prepared.plan, prepared.swept
    hint = single_device_hint(plan.point_count, prepared.mesh.size, jax.default_backend(), os.cpu_count())
    if hint is not None and not _warned_single_device:
        _warned_single_device = True                 # once per process
        warnings.warn(hint, SingleDeviceWarning, stacklevel=2)
    slip_axis = list(swept).index("slip") if "slip" in swept else None
    grids = jax.tree_util.tree_map(_to_host, _run(prepared, slip_axis, arranged=True))
    grads = {}
    if plan.gradients:
        grids, tangents = grids
        grads = {quantity: dict(zip(plan.gradients, values)) for quantity, values in tangents.items()}
    return Sweep(traction=grids, axes=swept, fixed=prepared.fixed,
                 model=plan.model, device_count=prepared.mesh.size, gradients=grads)
