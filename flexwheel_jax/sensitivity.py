"""Local sensitivities (elasticities) and Monte Carlo propagation of parameter uncertainty.

Every float input of the model — the wheel fields, the soil fields, the load and the slip —
is packed into one parameter vector p (`PARAMETERS`, SI units, `PARAMETER_UNITS`). For the
outputs y = (drawbar pull DP (N), dynamic sinkage z' (m), driving torque T (N·m)) the
derivatives dy/dp come from a single `jax.jacfwd` of `traction_point` (implicit
differentiation through the sinkage iterations), and

    elasticity          E_yp = (p / y) dy/dp       (-)     "% change of y per % change of p"
    scaled derivative   S_yp = p dy/dp             (units of y)

S stays finite where y crosses zero (drawbar pull at low slip), where E diverges (E is
+-inf only where y == 0 exactly).

`monte_carlo` draws independent normal perturbations p_f = p0_f (1 + cov_f Z_f), Z_f ~ N(0, 1),
of chosen fields (by default the soil's n, kc, kphi, c, phi, K, density), evaluates the
model for all samples with one vmapped, jitted function (in fixed-size chunks to bound memory)
and summarises the drawbar-pull distribution. Draws the model flags invalid (status != 0,
e.g. phi >= 90 deg or n <= 0, or a sinkage above the axle) are excluded from the
statistics and counted; nothing is clipped.

The library never enables float64; call ``jax.config.update("jax_enable_x64", True)``
first for the model's full accuracy.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float, Int

from . import status as st
from .model import MODEL_FIELDS, MODEL_RANGES, Model, as_model
from .params import OPERATING_RANGES, SOIL_RANGES, WHEEL_RANGES, Soil, Wheel
from .quadrature import DEFAULT_NODES
from .traction import traction_point

__all__ = [
    "WHEEL_FIELDS",
    "SOIL_FIELDS",
    "MODEL_FIELDS",
    "OPERATING_FIELDS",
    "PARAMETERS",
    "PARAMETER_UNITS",
    "QUANTITIES",
    "QUANTITY_UNITS",
    "UNCERTAIN_SOIL_FIELDS",
    "Sensitivity",
    "MonteCarloSummary",
    "QuantityStatistics",
    "pack_parameters",
    "unpack_parameters",
    "model_outputs",
    "elasticities",
    "outputs_rows",
    "OUTPUT_BATCH",
    "sensitivity_rows",
    "JACOBIAN_BLOCK",
    "draw_parameters",
    "monte_carlo",
]

#: Float fields of `Wheel`, in `Wheel`'s order.
WHEEL_FIELDS: tuple[str, ...] = tuple(WHEEL_RANGES)
#: Fields of `Soil`, in `Soil`'s order.
SOIL_FIELDS: tuple[str, ...] = tuple(SOIL_RANGES)
#: Operating-point inputs.
OPERATING_FIELDS: tuple[str, ...] = ("load", "slip")
#: Every float input of the model, the order of the packed parameter vector (the `Model`'s
#: coefficients a0, a1, lug_effect included).
PARAMETERS: tuple[str, ...] = WHEEL_FIELDS + SOIL_FIELDS + MODEL_FIELDS + OPERATING_FIELDS
#: The fields `monte_carlo` and `draw_parameters` can perturb: every float input but load and slip.
PERTURBABLE_FIELDS: tuple[str, ...] = WHEEL_FIELDS + SOIL_FIELDS + MODEL_FIELDS
#: SI unit of each parameter.
PARAMETER_UNITS: dict[str, str] = {
    name: rng[4] for name, rng in {**WHEEL_RANGES, **SOIL_RANGES, **MODEL_RANGES, **OPERATING_RANGES}.items()
}
#: Outputs whose sensitivities are computed (names of `Traction` fields).
QUANTITIES: tuple[str, ...] = ("drawbar_pull", "sinkage", "torque")
QUANTITY_UNITS: dict[str, str] = {"drawbar_pull": "N", "sinkage": "m", "torque": "N·m"}
#: Soil fields perturbed by default in `monte_carlo` (gravity is known exactly).
UNCERTAIN_SOIL_FIELDS: tuple[str, ...] = ("n", "kc", "kphi", "c", "phi", "K", "density")

_INDEX = {name: i for i, name in enumerate(PARAMETERS)}


def _float_dtype(*trees):
    """The floating dtype to compute in: JAX's default float (float64 with x64 enabled,
    else float32), or the widest float dtype of a JAX-array leaf if that is wider.
    Python floats and NumPy arrays follow the default, as `jnp.asarray` would."""
    dtype = jnp.dtype(jnp.result_type(float))
    for leaf in jax.tree_util.tree_leaves(trees):
        if isinstance(leaf, jax.Array) and jnp.issubdtype(leaf.dtype, jnp.floating):
            if jnp.dtype(leaf.dtype).itemsize > dtype.itemsize:
                dtype = jnp.dtype(leaf.dtype)
    return dtype


def pack_parameters(wheel: Wheel, soil: Soil, load: ArrayLike, slip: ArrayLike,
                    model: Model | None = None) -> Float[Array, "... P"]:
    """Stack every float input into one vector (last axis ordered as `PARAMETERS`, SI units).

    Array-valued fields broadcast against each other; the result has shape
    broadcast_shape + (len(PARAMETERS),). `model` supplies a0, a1, lug_effect (default `Model()`).
    """
    model = as_model(model)
    dtype = _float_dtype(wheel, soil, load, slip, model)
    values = ([getattr(wheel, f) for f in WHEEL_FIELDS] + [getattr(soil, f) for f in SOIL_FIELDS]
              + [getattr(model, f) for f in MODEL_FIELDS] + [load, slip])
    values = [jnp.asarray(v, dtype) for v in values]
    shape = jnp.broadcast_shapes(*[v.shape for v in values])
    return jnp.stack([jnp.broadcast_to(v, shape) for v in values], axis=-1)


def unpack_parameters(vector: Float[Array, " P"], model: Model | None = None) -> tuple[Wheel, Soil, Array, Array, Model]:
    """Inverse of `pack_parameters` for one vector: (wheel, soil, load, slip, model).

    The model's static choices come from `model` (default `Model()`), its coefficients from the vector.
    """
    wheel = Wheel(**{f: vector[_INDEX[f]] for f in WHEEL_FIELDS})
    soil = Soil(**{f: vector[_INDEX[f]] for f in SOIL_FIELDS})
    model = as_model(model).replace(**{f: vector[_INDEX[f]] for f in MODEL_FIELDS})
    return wheel, soil, vector[_INDEX["load"]], vector[_INDEX["slip"]], model


def model_outputs(vector: Float[Array, " P"], model: Model | None = None,
                  nodes: int = DEFAULT_NODES) -> tuple[Float[Array, " 3"], Int[Array, ""]]:
    """(y, status) for one packed parameter vector: y = (DP (N), z' (m), T (N·m)) in `QUANTITIES` order.

    Traceable and differentiable; invalid inputs give finite placeholders and status != 0.
    `model` gives the static choices (its coefficients are read from the vector).
    """
    wheel, soil, load, slip, model = unpack_parameters(vector, model)
    result = traction_point(wheel, soil, load, slip, model, nodes)
    return jnp.stack([getattr(result, q) for q in QUANTITIES]), result.status


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Sensitivity:
    """Sensitivities of `QUANTITIES` to `PARAMETERS` at one or more operating points.

    Leading axes (...) are the batch axes of the call (e.g. slip). Axis q follows
    `quantities`, axis p follows `parameters`.

    Attributes:
        value: y, the outputs (DP in N, sinkage in m, torque in N·m), shape (..., q).
        parameter: p, the parameter values (SI), shape (..., p).
        derivative: dy/dp (units of y per unit of p), shape (..., q, p).
        elasticity: (p / y) dy/dp (-), shape (..., q, p); +-inf where y == 0 and p dy/dp != 0.
        scaled_derivative: p dy/dp (units of y), shape (..., q, p).
        status: model status flags (0 = valid), shape (...).
        quantities, parameters: the axis labels (static).
    """

    value: Float[Array, "... q"]
    parameter: Float[Array, "... p"]
    derivative: Float[Array, "... q p"]
    elasticity: Float[Array, "... q p"]
    scaled_derivative: Float[Array, "... q p"]
    status: Int[Array, "..."]
    quantities: tuple[str, ...] = dataclasses.field(default=QUANTITIES, metadata=dict(static=True))
    parameters: tuple[str, ...] = dataclasses.field(default=PARAMETERS, metadata=dict(static=True))

    @property
    def valid(self) -> Array:
        """True where the model represents the operating point (status == 0)."""
        return self.status == 0

    def get(self, quantity: str, parameter: str, kind: str = "elasticity") -> Array:
        """One entry, e.g. ``s.get("drawbar_pull", "width")``; kind: elasticity | derivative | scaled_derivative."""
        if quantity not in self.quantities:
            raise ValueError(f"quantity {quantity!r} is not one of {self.quantities}")
        if parameter not in self.parameters:
            raise ValueError(f"parameter {parameter!r} is not one of {self.parameters}")
        if kind not in ("elasticity", "derivative", "scaled_derivative"):
            raise ValueError(f"kind {kind!r} is not one of elasticity, derivative, scaled_derivative")
        table = getattr(self, kind)
        return table[..., self.quantities.index(quantity), self.parameters.index(parameter)]

    def table(self, kind: str = "elasticity") -> dict[str, dict[str, np.ndarray]]:
        """Nested dict {quantity: {parameter: numpy array (...)}}."""
        return {q: {p: np.asarray(self.get(q, p, kind)) for p in self.parameters} for q in self.quantities}


def _sensitivity_point(vector, model, nodes) -> Sensitivity:
    # One forward-mode Jacobian: one tangent per parameter pushed through the model (and through the
    # implicit-function derivatives of the sinkage roots) in one pass. The outputs and the
    # status ride along as auxiliary data of the same pass (no second forward model).
    def outputs(v):
        y, status = model_outputs(v, model, nodes)
        return y, (y, status)

    jac, (value, status) = jax.jacfwd(outputs, has_aux=True)(vector)
    scaled = jac * vector[None, :]
    nonzero = value != 0
    safe = jnp.where(nonzero, value, jnp.ones_like(value))
    elasticity = jnp.where(nonzero[:, None], scaled / safe[:, None], jnp.sign(scaled) * jnp.inf)
    elasticity = jnp.where(scaled == 0, jnp.zeros_like(elasticity), elasticity)
    return Sensitivity(value=value, parameter=vector, derivative=jac, elasticity=elasticity,
                       scaled_derivative=scaled, status=status)


_sensitivity_batched = jax.jit(jax.vmap(_sensitivity_point, in_axes=(0, None, None)),
                               static_argnums=(1, 2))

#: Lanes per compiled call of the batched Jacobian. Every batch is padded to a multiple of
#: this, so single points, slip curves and calibration data sets share one compilation.
JACOBIAN_BLOCK = 64


def _in_blocks(fn, vectors, block):
    """Apply a batched fn to (N, P) vectors in fixed (block, P) pieces (last one padded with row 0).

    One compilation serves every piece; works with concrete and traced vectors alike.
    """
    total = vectors.shape[0]
    pieces = []
    for start in range(0, total, block):
        piece = vectors[start:start + block]
        count = piece.shape[0]
        if count < block:
            pad = jnp.broadcast_to(piece[:1], (block - count, piece.shape[1]))
            piece = jnp.concatenate([piece, pad])
        out = fn(piece)
        pieces.append(jax.tree_util.tree_map(lambda x, c=count: x[:c], out))
    if len(pieces) == 1:
        return pieces[0]
    return jax.tree_util.tree_map(lambda *xs: jnp.concatenate(xs), *pieces)


def _static_model(model: Model | None) -> Model:
    """The model's static choices with default coefficients (a hashable jit argument; the
    coefficients travel in the parameter vectors)."""
    model = as_model(model)
    return Model(contact=model.contact, sinkage=model.sinkage, bulldozing=model.bulldozing, tread=model.tread)


def sensitivity_rows(vectors: Float[Array, "N P"], model: Model | None = None,
                     nodes: int = DEFAULT_NODES) -> Sensitivity:
    """`Sensitivity` for N packed parameter vectors (rows ordered as `PARAMETERS`), shape (N, ...).

    `model` gives the static choices; its coefficients are read from the vectors.
    """
    static = _static_model(model)
    return _in_blocks(lambda v: _sensitivity_batched(v, static, nodes), vectors, JACOBIAN_BLOCK)


def elasticities(wheel: Wheel, soil: Soil, load: ArrayLike, slip: ArrayLike, *,
                 model: Model | None = None, nodes: int = DEFAULT_NODES) -> Sensitivity:
    """Elasticities (p/y) dy/dp of drawbar pull, sinkage and torque w.r.t. every float input.

    Parameters p: every float field of `Wheel` (diameter, width, lam, k1, k2, lug_height,
    rebound), of `Soil` (n, kc, kphi, c, phi, K, density, gravity), the `Model`'s coefficients
    (a0, a1, lug_effect), the load W (N) and the slip i (-). All derivatives come from one `jax.jacfwd` of the packed model, jitted and
    vmapped over the broadcast batch of the inputs (e.g. an array of slips); the batch is
    evaluated in blocks of `JACOBIAN_BLOCK` lanes.

    Args:
        wheel, soil: the design and soil (fields may be arrays; they broadcast).
        load: vertical load W (N). slip: slip ratio i (-); an array gives one row per slip.
        model: the `Model` (default `Model()`). nodes: quadrature nodes on the front arc (`quadrature.segment_nodes`).

    Returns:
        A `Sensitivity` with batch shape = broadcast shape of the inputs. Invalid points
        are not raised: check `.status` / `.valid` (their derivatives are placeholders,
        zero with respect to the out-of-range inputs).

    Traceable: it can itself be called under `jit`/`vmap`/`grad`.
    """
    vectors = pack_parameters(wheel, soil, load, slip, model)
    shape = vectors.shape[:-1]
    out = sensitivity_rows(vectors.reshape((-1, len(PARAMETERS))), model, nodes)
    return jax.tree_util.tree_map(lambda x: x.reshape(shape + x.shape[1:]), out)


# --------------------------------------------------------------------------- Monte Carlo


@dataclasses.dataclass(frozen=True)
class QuantityStatistics:
    """Sample statistics of one output over the valid Monte Carlo samples (units of the output).

    `std` is the sample standard deviation (ddof = 1); `quantiles` maps the probability
    (e.g. 0.05) to numpy's linear-interpolation quantile.
    """

    mean: float
    std: float
    minimum: float
    maximum: float
    quantiles: dict[float, float]

    def to_dict(self) -> dict:
        return dict(mean=self.mean, std=self.std, minimum=self.minimum, maximum=self.maximum,
                    quantiles={f"{p:g}": v for p, v in self.quantiles.items()})


@dataclasses.dataclass(frozen=True)
class MonteCarloSummary:
    """Summary of a Monte Carlo propagation (see `monte_carlo`).

    Attributes:
        samples: number of draws.
        valid_count, invalid_count: draws with status == 0 / != 0; invalid_fraction = invalid/samples.
        status_counts: {flag sentence: number of draws carrying that flag}.
        drawbar_pull, sinkage, torque: `QuantityStatistics` over the valid draws.
        probability_negative_drawbar_pull: P(DP < 0) among valid draws, with its binomial
            standard error `probability_negative_stderr` = sqrt(p (1 - p) / valid_count).
        nominal: outputs at the unperturbed parameters {quantity: value}.
        fields, cov: the perturbed fields and their coefficients of variation.
        draws: {field: array (samples,)} the perturbed values (SI units).
        outputs: {quantity: array (samples,)} model outputs (placeholders where invalid).
        status: array (samples,) of status flags.
        seed: the PRNG seed.
    """

    samples: int
    valid_count: int
    invalid_count: int
    invalid_fraction: float
    status_counts: dict[str, int]
    drawbar_pull: QuantityStatistics
    sinkage: QuantityStatistics
    torque: QuantityStatistics
    probability_negative_drawbar_pull: float
    probability_negative_stderr: float
    nominal: dict[str, float]
    fields: tuple[str, ...]
    cov: dict[str, float]
    seed: int
    draws: dict[str, np.ndarray] = dataclasses.field(repr=False)
    outputs: dict[str, np.ndarray] = dataclasses.field(repr=False)
    status: np.ndarray = dataclasses.field(repr=False)

    @property
    def valid(self) -> np.ndarray:
        return self.status == 0

    def to_dict(self) -> dict:
        """JSON-ready summary (no per-sample arrays)."""
        return dict(
            samples=self.samples, valid_count=self.valid_count, invalid_count=self.invalid_count,
            invalid_fraction=self.invalid_fraction, status_counts=dict(self.status_counts),
            probability_negative_drawbar_pull=self.probability_negative_drawbar_pull,
            probability_negative_stderr=self.probability_negative_stderr,
            drawbar_pull=self.drawbar_pull.to_dict(), sinkage=self.sinkage.to_dict(),
            torque=self.torque.to_dict(), nominal=dict(self.nominal), fields=list(self.fields),
            cov=dict(self.cov), seed=self.seed,
        )


def _cov_per_field(cov, fields: Sequence[str]) -> dict[str, float]:
    if isinstance(cov, Mapping):
        unknown = sorted(set(cov) - set(fields))
        if unknown:
            raise ValueError(f"cov given for {unknown}, which are not among the perturbed fields {tuple(fields)}")
        missing = [f for f in fields if f not in cov]
        if missing:
            raise ValueError(f"cov is missing the fields {missing}")
        values = {f: float(cov[f]) for f in fields}
    else:
        values = {f: float(cov) for f in fields}
    for f, v in values.items():
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"cov[{f!r}] = {v:g} must be a finite coefficient of variation >= 0")
    return values


def _check_fields(fields: Sequence[str]) -> tuple[str, ...]:
    fields = tuple(fields)
    allowed = PERTURBABLE_FIELDS
    unknown = [f for f in fields if f not in allowed]
    if unknown:
        raise ValueError(f"unknown field(s) {unknown}; perturbable fields are {allowed}")
    if len(set(fields)) != len(fields):
        raise ValueError(f"fields {fields} contain duplicates")
    if not fields:
        raise ValueError("fields is empty: choose at least one field to perturb")
    return fields


def draw_parameters(wheel: Wheel, soil: Soil, load: float, slip: float, *, cov=0.1,
                    samples: int = 100_000, seed: int = 0,
                    fields: Sequence[str] = UNCERTAIN_SOIL_FIELDS,
                    model: Model | None = None) -> Float[Array, "samples P"]:
    """Packed parameter vectors of the Monte Carlo draws (rows ordered as `PARAMETERS`).

    p_f = p0_f (1 + cov_f Z_f) for f in `fields`, Z ~ N(0, I) from
    ``jax.random.normal(jax.random.key(seed), (samples, len(fields)))``; other entries are p0.
    The nominal values are scalars. cov: one float or a {field: cov} mapping.
    """
    fields = _check_fields(fields)
    covs = _cov_per_field(cov, fields)
    if int(samples) < 1:
        raise ValueError(f"samples = {samples} must be >= 1")
    nominal = pack_parameters(wheel, soil, load, slip, model)
    if nominal.ndim != 1:
        raise ValueError("monte_carlo takes a scalar design and operating point (got array-valued fields)")
    dtype = nominal.dtype
    z = jax.random.normal(jax.random.key(seed), (int(samples), len(fields)), dtype)
    index = jnp.asarray([_INDEX[f] for f in fields])
    scale = jnp.asarray([covs[f] for f in fields], dtype)
    perturbed = nominal[index] * (1.0 + scale * z)
    return jnp.broadcast_to(nominal, (int(samples), nominal.shape[0])).at[:, index].set(perturbed)


_outputs_batched = jax.jit(jax.vmap(model_outputs, in_axes=(0, None, None)), static_argnums=(1, 2))

#: Lanes per compiled call of the batched forward model (measured on 2 CPU cores: small
#: batches are fastest, because all lanes of a vmapped root iteration run until the
#: slowest lane has converged; 64 is as fast as any size tried from 32 to 16384).
OUTPUT_BATCH = 64


def outputs_rows(vectors: Float[Array, "N P"], model: Model | None = None,
                 nodes: int = DEFAULT_NODES, batch_size: int = OUTPUT_BATCH,
                 progress: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Model outputs (N, 3) in `QUANTITIES` order and status (N,) for N packed parameter vectors.

    The rows go through one jitted, vmapped model function in fixed batches of `batch_size`
    lanes (the last batch padded with copies of its first row), so one compilation serves
    every N and memory is bounded by the batch (a few kB per lane), not by N.
    `progress` shows a tqdm bar.
    """
    vectors = jnp.asarray(vectors)
    total = vectors.shape[0]
    if total == 0:
        raise ValueError("no parameter vectors to evaluate")
    batch_size = int(batch_size)
    if batch_size < 1:
        raise ValueError(f"batch_size = {batch_size} must be >= 1")
    static = _static_model(model)
    fn = lambda v: _outputs_batched(v, static, nodes)
    if progress:
        ys, statuses = [], []
        for start in progress_bar(range(0, total, batch_size), unit="batch", desc="model evaluations"):
            y, status = _in_blocks(fn, vectors[start:start + batch_size], batch_size)
            ys.append(np.asarray(y))
            statuses.append(np.asarray(status))
        return np.concatenate(ys), np.concatenate(statuses)
    y, status = _in_blocks(fn, vectors, batch_size)
    return np.asarray(y), np.asarray(status)


def progress_bar(iterable=None, *, desc: str, unit: str, file=None, **kwargs):
    """A tqdm bar on `file` (default stderr) where it can redraw itself, else plain lines.

    On a terminal or in a notebook this is `tqdm.auto.tqdm(iterable, desc=..., unit=..., **kwargs)`.
    Written to a file or a pipe a bar leaves a carriage-return fragment per refresh, so there
    it is replaced by `_PlainProgress`: one line when it starts and one when it closes.
    """
    from tqdm.auto import tqdm
    from tqdm.autonotebook import tqdm as chosen
    from tqdm.std import tqdm as console

    file = sys.stderr if file is None else file
    if chosen is not console or getattr(file, "isatty", lambda: False)():
        return tqdm(iterable, desc=desc, unit=unit, file=file, **kwargs)
    return _PlainProgress(iterable, desc=desc, unit=unit, file=file)


class _PlainProgress:
    """The part of a tqdm bar the library uses, as two plain lines (start, close); no carriage returns.

    Standard output is flushed before each line, so that where both streams go to one file or pipe
    (`2>&1 | tee log`) the lines keep their order among the program's other output (a pipe buffers
    stdout in blocks: the lines had come after everything printed before them)."""

    def __init__(self, iterable=None, *, desc: str, unit: str, file):
        self.iterable, self.desc, self.unit, self.file = iterable, desc, unit.strip(), file
        self.n, self.postfix, self.closed = 0, "", False
        self.total = f" of {len(iterable)}" if hasattr(iterable, "__len__") else ""
        self._line(f"{desc}: started")

    def __iter__(self):
        for item in self.iterable:
            yield item
            self.n += 1
        self.close()

    def update(self, n: int = 1) -> None:
        self.n += n

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        self.postfix = s

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            postfix = f" ({self.postfix})" if self.postfix else ""
            self._line(f"{self.desc}: done at {self.unit} {self.n}{self.total}{postfix}")

    def _line(self, text: str) -> None:
        if self.file is not sys.stdout and sys.stdout is not None:
            sys.stdout.flush()
        print(text, file=self.file, flush=True)


def _statistics(x: np.ndarray, quantiles: Sequence[float]) -> QuantityStatistics:
    x = np.asarray(x, np.float64)
    if x.size == 0:
        return QuantityStatistics(mean=math.nan, std=math.nan, minimum=math.nan, maximum=math.nan,
                                  quantiles={float(p): math.nan for p in quantiles})
    std = float(np.std(x, ddof=1)) if x.size > 1 else 0.0
    q = np.quantile(x, quantiles)
    return QuantityStatistics(mean=float(np.mean(x)), std=std, minimum=float(np.min(x)),
                              maximum=float(np.max(x)),
                              quantiles={float(p): float(v) for p, v in zip(quantiles, q)})


def monte_carlo(wheel: Wheel, soil: Soil, load: float, slip: float, cov=0.1, samples: int = 100_000,
                seed: int = 0, fields: Sequence[str] = UNCERTAIN_SOIL_FIELDS, *,
                model: Model | None = None, nodes: int = DEFAULT_NODES,
                quantiles: Sequence[float] = (0.05, 0.5, 0.95),
                chunk_size: int = OUTPUT_BATCH, progress: bool = False) -> MonteCarloSummary:
    """Monte Carlo propagation of independent normal parameter uncertainty through the model.

    Each field f in `fields` (default: soil n, kc, kphi, c, phi, K, density) is drawn as
    p_f = p0_f (1 + cov_f Z_f), Z_f ~ N(0, 1) independent (`draw_parameters`), so its
    standard deviation is cov_f |p0_f|. All draws go through one jitted, vmapped model
    function (`outputs_rows`), applied to fixed chunks of `chunk_size` draws, so memory is
    bounded by the chunk (a few kB per draw in float64), not by `samples`.

    Draws outside the model's valid domain (phi outside (0, 90) deg, n <= 0, K <= 0, ...)
    or that the model cannot represent (soil above the axle, ...) have status != 0: they
    are not clipped, they are excluded from every statistic and counted in
    `invalid_count` / `status_counts`.

    Args:
        wheel, soil, load (N), slip (-): the nominal design and operating point (scalars).
        cov: coefficient of variation, one float for all fields or {field: cov}.
        samples: number of draws. seed: PRNG seed (`jax.random.key`).
        fields: names of `Wheel`/`Soil` float fields to perturb.
        model, nodes: as in `traction`.
        quantiles: probabilities of the reported quantiles.
        chunk_size: draws per vmapped call. progress: show a progress bar.

    Returns:
        A `MonteCarloSummary` (statistics of drawbar pull, sinkage and torque, P(DP < 0),
        invalid counts, and the per-draw arrays).
    """
    if int(chunk_size) < 1:
        raise ValueError(f"chunk_size = {chunk_size} must be >= 1")
    for p in quantiles:
        if not 0.0 <= float(p) <= 1.0:
            raise ValueError(f"quantile probability {p} is outside [0, 1]")
    fields = _check_fields(fields)
    covs = _cov_per_field(cov, fields)
    vectors = draw_parameters(wheel, soil, load, slip, cov=covs, samples=samples, seed=seed, fields=fields,
                              model=model)
    # The nominal point rides along as row 0 of the same batched call (no extra compilation).
    nominal = pack_parameters(wheel, soil, load, slip, model)
    values, status = outputs_rows(jnp.concatenate([nominal[None, :], vectors]), model,
                                  nodes, chunk_size, progress=progress)
    nominal_y, values, status = values[:1], values[1:], status[1:]
    valid = status == 0
    n_valid = int(np.count_nonzero(valid))
    outputs = {q: values[:, k] for k, q in enumerate(QUANTITIES)}
    stats = {q: _statistics(outputs[q][valid], quantiles) for q in QUANTITIES}
    dp = outputs["drawbar_pull"][valid]
    p_neg = float(np.mean(dp < 0)) if n_valid else math.nan
    p_err = math.sqrt(p_neg * (1 - p_neg) / n_valid) if n_valid else math.nan
    counts = {text: int(np.count_nonzero(status & flag)) for flag, text in st.MESSAGES.items()}
    vectors_np = np.asarray(vectors)
    return MonteCarloSummary(
        samples=int(samples),
        valid_count=n_valid,
        invalid_count=int(samples) - n_valid,
        invalid_fraction=(int(samples) - n_valid) / int(samples),
        status_counts={k: v for k, v in counts.items() if v},
        drawbar_pull=stats["drawbar_pull"],
        sinkage=stats["sinkage"],
        torque=stats["torque"],
        probability_negative_drawbar_pull=p_neg,
        probability_negative_stderr=p_err,
        nominal={q: float(nominal_y[0, k]) for k, q in enumerate(QUANTITIES)},
        fields=fields,
        cov=covs,
        seed=int(seed),
        draws={f: vectors_np[:, _INDEX[f]] for f in fields},
        outputs=outputs,
        status=status,
    )
