"""Soil (and load) uncertainty for robust design: the [uncertainty] table and its samples.

Each uncertain quantity f (a `Soil` field n, kc, kphi, c, phi, K, density, or the wheel
load) has a coefficient of variation cov_f (-) about its nominal value p0_f (SI units).
The dependence between quantities is a Gaussian copula: standard normals Z ~ N(0, I)
(count x k, `numpy.random.default_rng(seed)`) are correlated as Y = Z L^T, where L is
the Cholesky factor of the correlation matrix R (R_ff = 1, R_fg the given pairs, 0
otherwise), so each row of Y is N(0, R). Each column is then mapped to its marginal:

    lognormal (mean p0, coefficient of variation cov; Johnson, Kotz & Balakrishnan,
    Continuous Univariate Distributions vol. 1, ch. 14):
        s^2 = ln(1 + cov^2),  m = ln|p0| - s^2 / 2,  p = sign(p0) exp(m + s Y)
    normal:
        p = p0 + cov |p0| Y, a row redrawn (its whole correlated vector) while any of its
        values is outside its `SOIL_RANGES` interval (or load <= 0), at most 100 rounds.

R is the correlation of the underlying normals Y, not of the drawn values (for lognormal
marginals the two differ slightly). Lognormal draws keep the sign of p0 (n, kphi, c, K,
density and load stay positive); only phi can leave its range (>= 90 deg, for large
cov), which the model flags as invalid. The Bekker modulus kc/B* + kphi > 0 depends on
the wheel and is left to the model's status flags.

    [uncertainty]
    samples = 2048              # draws of the design estimate (>= 2)
    seed = 0
    distribution = "lognormal"  # or "normal"
    cov = { n = 0.05, kc = 0.3, kphi = 0.2, c = 0.3, phi = 0.05, K = 0.2, density = 0.03 }
    correlation = { "n,kphi" = -0.5 }
    verification_samples = 100000
    confidence = 0.95           # optional: back chance limits off for the design samples' noise

`confidence` c (optional, in (0.5, 1)): each chance limit P <= p is enforced on the n design
samples at p' = p - z_c sqrt(p (1 - p) / n), z_c = Phi^-1(c), so that the probability on
fresh soil stays below p with about confidence c despite the design samples' sampling noise
(a one-sided normal bound of the binomial fraction; `Uncertainty.design_probability`).
"""

from __future__ import annotations

import dataclasses
import math
from statistics import NormalDist
from typing import Any, Mapping

import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ..params import OPERATING_RANGES, SOIL_RANGES, Soil, _in_range, _interval
from ..sensitivity import UNCERTAIN_SOIL_FIELDS
from .schema import ProblemError, _Reader

__all__ = [
    "UNCERTAIN_FIELDS",
    "DISTRIBUTIONS",
    "VERIFICATION_SEED_OFFSET",
    "MAX_RESAMPLING_ROUNDS",
    "Uncertainty",
    "read_uncertainty",
    "correlation_matrix",
    "draw_samples",
    "verification_samples",
]

#: Quantities that may carry a cov, in the order of the columns of Z (and of R).
UNCERTAIN_FIELDS: tuple[str, ...] = UNCERTAIN_SOIL_FIELDS + ("load",)
DISTRIBUTIONS: tuple[str, ...] = ("lognormal", "normal")
#: `verification_samples` draws with seed = Uncertainty.seed + this offset (a prime), so
#: the verification sample is independent of the design sample.
VERIFICATION_SEED_OFFSET = 1_000_003
#: Rounds of redrawing out-of-range rows of a normal sample before giving up.
MAX_RESAMPLING_ROUNDS = 100

_SECTION = "uncertainty"
_KEYS = ("samples", "seed", "distribution", "cov", "correlation", "verification_samples", "confidence")
_RANGES = {**SOIL_RANGES, "load": OPERATING_RANGES["load"]}


def _pair_label(pair) -> str:
    return f'correlation."{pair[0]},{pair[1]}"'


def _split_pair(key) -> tuple[str, str] | None:
    parts = key.split(",") if isinstance(key, str) else list(key) if isinstance(key, (tuple, list)) else []
    if len(parts) != 2 or not all(isinstance(p, str) for p in parts):
        return None
    return parts[0].strip(), parts[1].strip()


def _integer(reader: _Reader, key: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        reader.fail(_SECTION, key, f"expected an integer >= {low}, got {value!r}")
    return int(value)


@dataclasses.dataclass(frozen=True)
class Uncertainty:
    """The uncertainty of the soil and the load, and how it is sampled.

    Attributes:
        samples: draws used by the design estimate (>= 2).
        seed: seed of ``numpy.random.default_rng`` (integer >= 0).
        distribution: marginal of every quantity, "lognormal" or "normal" (module docstring).
        cov: {field: coefficient of variation (-), finite, >= 0} for fields in `UNCERTAIN_FIELDS`.
        correlation: {(field, field): rho in (-1, 1)} correlations of the underlying
            standard normals (Gaussian copula); both fields must have a cov. Keys may also
            be "a,b" strings. Stored with the pair in `UNCERTAIN_FIELDS` order.
        verification_samples: draws of the independent verification sample (>= 2).
        confidence: None, or c in (0.5, 1): chance limits are backed off for the design samples'
            noise (module docstring).
        source: where it came from, for messages ("file.toml" or "Uncertainty").

    Raises:
        ProblemError: "<source>: [uncertainty] <key>: <value, valid range>" for any bad entry,
            including a correlation matrix that is not positive definite.
    """

    samples: int = 2048
    seed: int = 0
    distribution: str = "lognormal"
    cov: Mapping[str, float] = dataclasses.field(default_factory=dict)
    correlation: Mapping[tuple[str, str], float] = dataclasses.field(default_factory=dict)
    verification_samples: int = 100_000
    confidence: float | None = None
    source: str = "Uncertainty"

    def __post_init__(self):
        reader = _Reader(self.source)
        for key, low in (("samples", 2), ("seed", 0), ("verification_samples", 2)):
            object.__setattr__(self, key, _integer(reader, key, getattr(self, key), low))
        if self.confidence is not None:
            object.__setattr__(self, "confidence", reader.number(
                _SECTION, "confidence", self.confidence, low=0.5, low_inclusive=False, high=1.0,
                high_inclusive=False, unit="-"))
        if self.distribution not in DISTRIBUTIONS:
            reader.fail(_SECTION, "distribution", f"{self.distribution!r} is not one of {', '.join(DISTRIBUTIONS)}")
        cov = {}
        for name, value in self.cov.items():
            if name not in UNCERTAIN_FIELDS:
                reader.fail(_SECTION, f"cov.{name}", f"unknown field {name!r} (cov = {value!r}); "
                            f"allowed: {', '.join(UNCERTAIN_FIELDS)}")
            cov[name] = reader.number(_SECTION, f"cov.{name}", value, low=0.0, unit="-")
        object.__setattr__(self, "cov", {f: cov[f] for f in UNCERTAIN_FIELDS if f in cov})
        object.__setattr__(self, "correlation", self._checked_correlation(reader))
        correlation_matrix(self)            # raises unless positive definite

    def _checked_correlation(self, reader: _Reader) -> dict[tuple[str, str], float]:
        pairs = {}
        for key, value in self.correlation.items():
            pair = _split_pair(key)
            label = _pair_label(pair) if pair else f"correlation.{key!r}"
            if pair is None:
                reader.fail(_SECTION, label, 'expected a pair of field names "a,b"')
            for name in pair:
                if name not in self.cov:
                    reader.fail(_SECTION, label, f"field {name!r} has no cov; correlations act between the "
                                f"fields listed in cov ({', '.join(self.cov) or 'none'})")
            if pair[0] == pair[1]:
                reader.fail(_SECTION, label, "a field's correlation with itself is 1; name two different fields")
            rho = reader.number(_SECTION, label, value, low=-1.0, low_inclusive=False, high=1.0,
                                high_inclusive=False, unit="-")
            pair = tuple(sorted(pair, key=UNCERTAIN_FIELDS.index))
            if pair in pairs:
                reader.fail(_SECTION, label, "this pair is given twice")
            pairs[pair] = rho
        return pairs

    @property
    def fields(self) -> tuple[str, ...]:
        """The fields with a cov, in `UNCERTAIN_FIELDS` order (the columns of Z)."""
        return tuple(self.cov)

    def design_probability(self, probability: float) -> float:
        """p' = p - Phi^-1(c) sqrt(p (1 - p) / n): the probability at which a chance limit P <= p is
        enforced on the n design samples (p itself without `confidence`); <= 0 when n is too small."""
        if self.confidence is None:
            return float(probability)
        z = NormalDist().inv_cdf(self.confidence)
        return float(probability - z * math.sqrt(probability * (1.0 - probability) / self.samples))

    def replace(self, **changes) -> "Uncertainty":
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)


def read_uncertainty(table: Mapping[str, Any], source: str) -> Uncertainty:
    """An `Uncertainty` from a parsed TOML [uncertainty] table (schema: module docstring).

    Raises:
        ProblemError: f"{source}: [uncertainty] {key}: {message}" naming the key (``cov.kc``,
            ``correlation."n,kphi"``), its value and the valid range.
    """
    reader = _Reader(source)
    if not isinstance(table, Mapping):
        raise ProblemError(f"{source}: [uncertainty] must be a table (an [uncertainty] section)")
    reader.unknown(_SECTION, table, _KEYS)
    values = dict(table)
    for key in ("cov", "correlation"):
        if key in values and not isinstance(values[key], Mapping):
            reader.fail(_SECTION, key, f"expected an inline table {{ name = value, ... }}, got {values[key]!r}")
    correlation = {}
    for key, value in values.get("correlation", {}).items():
        pair = _split_pair(key)
        if pair is None:
            reader.fail(_SECTION, f"correlation.{key!r}", f'expected a key "a,b" naming two fields (= {value!r})')
        correlation[pair] = value
    values["correlation"] = correlation
    return Uncertainty(**values, source=source)


def correlation_matrix(uncertainty: Uncertainty) -> tuple[tuple[str, ...], np.ndarray]:
    """(fields, R): the k x k correlation matrix of the underlying normals, rows in `fields` order.

    Raises:
        ProblemError: R is not positive definite (its Cholesky factorisation fails or its
            smallest eigenvalue is below 1e-12); the message names the pairs involved.
    """
    fields = uncertainty.fields
    index = {f: i for i, f in enumerate(fields)}
    matrix = np.eye(len(fields))
    for (a, b), rho in uncertainty.correlation.items():
        matrix[index[a], index[b]] = matrix[index[b], index[a]] = rho
    if not _positive_definite(matrix):
        # Name a minimal set of fields whose own correlations already contradict each other:
        # drop every field without which the rest is still not positive definite.
        keep = list(range(len(fields)))
        for i in reversed(range(len(fields))):
            rest = [j for j in keep if j != i]
            if not _positive_definite(matrix[np.ix_(rest, rest)]):
                keep = rest
        involved = {fields[j] for j in keep}
        pairs = ", ".join(f'"{a},{b}" = {rho:g}' for (a, b), rho in uncertainty.correlation.items()
                          if a in involved and b in involved)
        _Reader(uncertainty.source).fail(
            _SECTION, "correlation", f"the correlation matrix is not positive definite (smallest eigenvalue "
            f"{np.linalg.eigvalsh(matrix)[0]:.3g}); the pairs {pairs} contradict each other: reduce their magnitudes")
    return fields, matrix


def _positive_definite(matrix: np.ndarray) -> bool:
    """Cholesky succeeds and the smallest eigenvalue is above 1e-12 (an empty matrix is)."""
    if matrix.size == 0:
        return True
    try:
        np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        return False
    return bool(np.linalg.eigvalsh(matrix)[0] > 1e-12)


def _nominals(uncertainty: Uncertainty, soil: Soil, load) -> dict[str, float]:
    nominal = {f: getattr(soil, f) for f in SOIL_RANGES}
    nominal["load"] = load
    for name, value in nominal.items():
        if np.ndim(value) != 0:
            raise ProblemError(f"{uncertainty.source}: [uncertainty]: the nominal {name} must be a scalar, "
                               f"got shape {np.shape(value)}")
    nominal = {name: float(value) for name, value in nominal.items()}
    if uncertainty.distribution == "lognormal":
        for name in uncertainty.fields:
            if uncertainty.cov[name] > 0 and nominal[name] == 0:
                _Reader(uncertainty.source).fail(
                    _SECTION, f"cov.{name}", f"{uncertainty.cov[name]:g} > 0 about a nominal {name} = 0 "
                    f"{_RANGES[name][4]}: a lognormal needs a nonzero nominal (set cov.{name} = 0 or "
                    'distribution = "normal")')
    return nominal


def _marginals(uncertainty: Uncertainty, nominal: Mapping[str, float], y: np.ndarray) -> np.ndarray:
    """Map correlated standard normals y (count x k) to the values (count x k), module docstring."""
    p0 = np.array([nominal[f] for f in uncertainty.fields])
    cov = np.array([uncertainty.cov[f] for f in uncertainty.fields])
    if uncertainty.distribution == "normal":
        return p0 + cov * np.abs(p0) * y
    s2 = np.log1p(cov**2)
    with np.errstate(divide="ignore"):
        m = np.log(np.abs(p0)) - 0.5 * s2
    return np.where(cov > 0, np.sign(p0) * np.exp(m + np.sqrt(s2) * y), p0)


def _out_of_range(uncertainty: Uncertainty, values: np.ndarray) -> np.ndarray:
    """(count x k) True where a value lies outside its valid interval (non-finite included)."""
    bad = np.zeros(values.shape, bool)
    for j, name in enumerate(uncertainty.fields):
        bad[:, j] = ~(np.isfinite(values[:, j]) & _in_range(values[:, j], _RANGES[name]))
    return bad


def draw_samples(uncertainty: Uncertainty, soil: Soil, load: float, count: int | None = None,
                 seed: int | None = None) -> tuple[Soil, Float[Array, " count"]]:
    """(soils, loads): `count` joint draws of the soil and the load (N), module docstring.

    Args:
        uncertainty: what is uncertain and how.
        soil, load: the nominal soil (scalar fields, SI units) and wheel load (N).
        count: number of draws (default `uncertainty.samples`). seed: default `uncertainty.seed`.

    Returns:
        A batched `Soil` whose every field (gravity included) has shape (count,), and the
        loads (count,), as JAX arrays of the default float dtype (computed in float64 numpy).
        Fields without a cov keep their nominal value.

    Raises:
        ProblemError: a lognormal about a zero nominal, or a normal sample that still has
            out-of-range rows after `MAX_RESAMPLING_ROUNDS` rounds.
    """
    count = uncertainty.samples if count is None else _integer(_Reader(uncertainty.source), "samples", count, 1)
    seed = uncertainty.seed if seed is None else _integer(_Reader(uncertainty.source), "seed", seed, 0)
    nominal = _nominals(uncertainty, soil, load)
    fields, matrix = correlation_matrix(uncertainty)
    factor = np.linalg.cholesky(matrix) if fields else np.zeros((0, 0))
    rng = np.random.default_rng(seed)
    values = _marginals(uncertainty, nominal, rng.standard_normal((count, len(fields))) @ factor.T)
    if uncertainty.distribution == "normal":
        bad = _out_of_range(uncertainty, values)
        for _ in range(MAX_RESAMPLING_ROUNDS):
            rows = np.flatnonzero(bad.any(axis=1))
            if rows.size == 0:
                break
            y = rng.standard_normal((rows.size, len(fields))) @ factor.T
            values[rows] = _marginals(uncertainty, nominal, y)
            bad[rows] = _out_of_range(uncertainty, values[rows])
        else:
            if bad.any():
                worst = int(np.argmax(bad.sum(axis=0)))
                name = fields[worst]
                _Reader(uncertainty.source).fail(
                    _SECTION, f"cov.{name}", f"{uncertainty.cov[name]:g}: after {MAX_RESAMPLING_ROUNDS} rounds of "
                    f"redrawing, {int(bad[:, worst].sum())} normal draws of {name} are still outside "
                    f"{_interval(_RANGES[name])}; lower cov.{name} or use distribution = \"lognormal\"")
    dtype = jnp.result_type(float)
    column = {f: values[:, j] for j, f in enumerate(fields)}
    full = {f: column.get(f, np.full(count, nominal[f])) for f in (*SOIL_RANGES, "load")}
    arrays = {f: jnp.asarray(v, dtype) for f, v in full.items()}
    loads = arrays.pop("load")
    return Soil(**arrays), loads


def verification_samples(uncertainty: Uncertainty, soil: Soil, load: float) -> tuple[Soil, Float[Array, " count"]]:
    """`draw_samples` with count = `uncertainty.verification_samples` and seed =
    `uncertainty.seed` + `VERIFICATION_SEED_OFFSET`: an independent sample to check a design on."""
    return draw_samples(uncertainty, soil, load, count=uncertainty.verification_samples,
                        seed=uncertainty.seed + VERIFICATION_SEED_OFFSET)

