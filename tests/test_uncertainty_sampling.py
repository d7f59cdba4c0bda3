"""Soil/load uncertainty: the [uncertainty] table, its errors and the samples' moments and correlations."""

import math
import tomllib

import numpy as np
import pytest

import flexwheel_jax as fw
from flexwheel_jax.design.problem import ProblemError
from flexwheel_jax.design.uncertainty import (UNCERTAIN_FIELDS, VERIFICATION_SEED_OFFSET, Uncertainty,
                                              correlation_matrix, draw_samples, read_uncertainty,
                                              verification_samples)
from flexwheel_jax.params import SOIL_RANGES, _in_range

SOIL = fw.JLU_M1
LOAD = 4000.0
COV = dict(n=0.05, kc=0.3, kphi=0.2, c=0.3, phi=0.05, K=0.2, density=0.03, load=0.1)
EXAMPLE = """
[uncertainty]
samples = 2048
seed = 0
distribution = "lognormal"
cov = { n = 0.05, kc = 0.3, kphi = 0.2, c = 0.3, phi = 0.05, K = 0.2, density = 0.03 }  # load may be listed too
correlation = { "n,kphi" = -0.5 }
verification_samples = 100000
"""
N = 200_000


def nominal(field):
    return LOAD if field == "load" else float(getattr(SOIL, field))


def values(soils, loads, field):
    return np.asarray(loads if field == "load" else getattr(soils, field))


def underlying_normals(uncertainty, soils, loads):
    """Invert the marginal transforms: Y (count x k) in `uncertainty.fields` order."""
    columns = []
    for f in uncertainty.fields:
        x, p0, cov = values(soils, loads, f), nominal(f), uncertainty.cov[f]
        if uncertainty.distribution == "lognormal":
            s2 = math.log1p(cov**2)
            columns.append((np.log(np.abs(x)) - (math.log(abs(p0)) - 0.5 * s2)) / math.sqrt(s2))
        else:
            columns.append((x - p0) / (cov * abs(p0)))
    return np.stack(columns, axis=1)


def test_example_table_reads():
    u = read_uncertainty(tomllib.loads(EXAMPLE)["uncertainty"], "rover.toml")
    assert (u.samples, u.seed, u.distribution, u.verification_samples) == (2048, 0, "lognormal", 100_000)
    assert u.fields == ("n", "kc", "kphi", "c", "phi", "K", "density")
    assert u.correlation == {("n", "kphi"): -0.5}
    assert u.source == "rover.toml"
    fields, matrix = correlation_matrix(u)
    assert matrix[fields.index("kphi"), fields.index("n")] == -0.5


def test_shapes_dtypes_and_fixed_fields():
    u = Uncertainty(samples=64, cov=dict(kc=0.3, load=0.1, c=0.0))
    soils, loads = draw_samples(u, SOIL, LOAD)
    for f in SOIL_RANGES:
        field = getattr(soils, f)
        assert field.shape == (64,) and field.dtype == np.float64
    assert loads.shape == (64,)
    for f in ("n", "kphi", "phi", "K", "density", "gravity", "c"):         # no (or zero) cov: nominal
        np.testing.assert_array_equal(np.asarray(getattr(soils, f)), float(getattr(SOIL, f)))
    assert np.unique(np.asarray(soils.kc)).size == 64
    again = draw_samples(u, SOIL, LOAD)
    np.testing.assert_array_equal(np.asarray(again[0].kc), np.asarray(soils.kc))
    other = draw_samples(u, SOIL, LOAD, count=10, seed=1)
    assert other[1].shape == (10,) and not np.allclose(np.asarray(other[0].kc), np.asarray(soils.kc[:10]))


def test_lognormal_mean_and_cov():
    u = Uncertainty(cov=COV)
    soils, loads = draw_samples(u, SOIL, LOAD, count=N, seed=5)
    for f, cov in COV.items():
        x = values(soils, loads, f)
        p0 = nominal(f)
        assert np.all(np.sign(x) == np.sign(p0))
        # Standard errors: of the mean cov |p0| / sqrt(N); of the sample cov from the lognormal kurtosis.
        assert abs(x.mean() - p0) <= 5 * cov * abs(p0) / math.sqrt(N)
        w = math.exp(math.log1p(cov**2))
        kurtosis = w**4 + 2 * w**3 + 3 * w**2 - 3
        se_cov = cov * math.sqrt((kurtosis - 1) / (4 * N) + cov**2 / N)
        assert abs(x.std(ddof=1) / x.mean() - cov) <= 5 * se_cov


def test_lognormal_keeps_the_sign_of_a_negative_nominal():
    soil = SOIL.replace(kc=-5000.0)
    soils, _ = draw_samples(Uncertainty(cov=dict(kc=0.4)), soil, LOAD, count=N, seed=2)
    x = np.asarray(soils.kc)
    assert np.all(x < 0)
    assert abs(x.mean() + 5000.0) <= 5 * 0.4 * 5000.0 / math.sqrt(N)


@pytest.mark.parametrize("distribution", ["lognormal", "normal"])
def test_copula_correlations_are_reproduced(distribution):
    correlation = {"n,kphi": -0.5, "c,phi": 0.3, "kc,load": 0.7}
    cov = dict(COV) if distribution == "lognormal" else {f: 0.05 for f in COV}    # no truncation
    u = read_uncertainty(dict(distribution=distribution, cov=cov, correlation=correlation), "t.toml")
    soils, loads = draw_samples(u, SOIL, LOAD, count=N, seed=9)
    y = underlying_normals(u, soils, loads)
    np.testing.assert_allclose(y.mean(axis=0), 0.0, atol=5 / math.sqrt(N))
    np.testing.assert_allclose(y.std(axis=0), 1.0, atol=5 * math.sqrt(0.5 / N))
    measured = np.corrcoef(y, rowvar=False)
    fields, target = correlation_matrix(u)
    assert target[fields.index("n"), fields.index("kphi")] == -0.5
    tolerance = 5 * (1 - target**2) / math.sqrt(N)
    assert np.all(np.abs(measured - target) <= tolerance + 1e-12)


def test_normal_resampling_stays_in_range():
    u = Uncertainty(distribution="normal", cov=dict(n=0.6, phi=0.8, c=1.5, K=0.9, load=0.7),
                    correlation={("n", "phi"): 0.4})
    soils, loads = draw_samples(u, SOIL, LOAD, count=20_000, seed=4)
    for f in SOIL_RANGES:
        x = np.asarray(getattr(soils, f))
        assert np.all(np.isfinite(x) & _in_range(x, SOIL_RANGES[f])), f
    assert np.all(np.asarray(loads) > 0)
    # The truncation was active (an untruncated normal with cov 0.8 puts 11 % of phi above 90 deg).
    assert np.asarray(soils.phi).max() > 0.9 * 0.5 * math.pi and np.asarray(soils.n).min() < 0.05 * 1.03


def test_normal_resampling_gives_up_with_a_message():
    with pytest.raises(ProblemError, match=r"\[uncertainty\] cov\.phi: 40: after 100 rounds"):
        draw_samples(Uncertainty(distribution="normal", cov=dict(phi=40.0)), SOIL, LOAD, count=1000)


def test_lognormal_about_zero_is_an_error():
    with pytest.raises(ProblemError, match=r"\[uncertainty\] cov\.c: 0\.3 > 0 about a nominal c = 0 Pa"):
        draw_samples(Uncertainty(cov=dict(c=0.3)), SOIL.replace(c=0.0), LOAD)
    soils, _ = draw_samples(Uncertainty(distribution="normal", cov=dict(c=0.3)), SOIL.replace(c=0.0), LOAD)
    assert np.all(np.asarray(soils.c) == 0.0)


BAD_TABLES = {
    "negative cov": (dict(cov=dict(n=0.05, kc=-0.1)), ["[uncertainty] cov.kc", "-0.1", "[0, inf)"]),
    "unknown field": (dict(cov=dict(kappa=0.1)), ["[uncertainty] cov.kappa", "0.1", "allowed: n, kc"]),
    "non-number cov": (dict(cov=dict(kc="big")), ["[uncertainty] cov.kc", "'big'", "expected a number"]),
    "correlation 1.5": (dict(cov=dict(n=0.1, kphi=0.1), correlation={"n,kphi": 1.5}),
                        ['[uncertainty] correlation."n,kphi"', "1.5", "(-1, 1)"]),
    "correlation without cov": (dict(cov=dict(n=0.1), correlation={"n,c": 0.2}),
                                ['[uncertainty] correlation."n,c"', "'c' has no cov"]),
    "pair of one field": (dict(cov=dict(n=0.1), correlation={"n,n": 0.2}), ['correlation."n,n"', "itself"]),
    "not a pair": (dict(cov=dict(n=0.1), correlation={"n": 0.2}), ["[uncertainty] correlation.'n'", "0.2"]),
    "pair twice": (dict(cov=dict(n=0.1, c=0.1), correlation={"n,c": 0.2, "c,n": 0.2}),
                   ['correlation."c,n"', "twice"]),
    "not positive definite": (dict(cov=dict(n=0.1, kphi=0.1, c=0.1, K=0.1),
                                   correlation={"n,kphi": 0.9, "n,c": 0.9, "kphi,c": -0.9, "n,K": 0.1}),
                              ["[uncertainty] correlation", "not positive definite", "smallest eigenvalue -0.8",
                               '"n,kphi" = 0.9', '"n,c" = 0.9', '"kphi,c" = -0.9']),
    "distribution": (dict(distribution="uniform"), ["[uncertainty] distribution", "'uniform'", "lognormal, normal"]),
    "samples float": (dict(samples=2.5), ["[uncertainty] samples", "2.5", "integer >= 2"]),
    "samples one": (dict(samples=1), ["[uncertainty] samples", "got 1"]),
    "samples bool": (dict(samples=True), ["[uncertainty] samples", "True"]),
    "seed negative": (dict(seed=-1), ["[uncertainty] seed", "-1", "integer >= 0"]),
    "verification samples": (dict(verification_samples="many"), ["[uncertainty] verification_samples", "'many'"]),
    "unknown key": (dict(sample=10), ["[uncertainty] 'sample'", "allowed: samples"]),
    "cov not a table": (dict(cov=0.1), ["[uncertainty] cov", "0.1", "inline table"]),
}


@pytest.mark.parametrize("name", list(BAD_TABLES))
def test_bad_table_names_section_key_and_value(name):
    table, pieces = BAD_TABLES[name]
    with pytest.raises(ProblemError) as error:
        read_uncertainty(table, "rover.toml")
    message = str(error.value)
    assert message.startswith("rover.toml: ")
    for piece in pieces:
        assert piece in message, (piece, message)


def test_pairs_outside_the_contradiction_are_not_named():
    with pytest.raises(ProblemError) as error:
        read_uncertainty(BAD_TABLES["not positive definite"][0], "rover.toml")
    assert '"n,K"' not in str(error.value)


def test_direct_construction_validates_too():
    with pytest.raises(ProblemError, match=r"^Uncertainty: \[uncertainty\] cov\.phi: -0\.2 is outside"):
        Uncertainty(cov=dict(phi=-0.2))
    u = Uncertainty(cov=dict(n=0.1, kphi=0.2), correlation={("kphi", "n"): -0.3})
    assert u.correlation == {("n", "kphi"): -0.3}
    assert u.fields == ("n", "kphi")
    assert set(UNCERTAIN_FIELDS) == {"n", "kc", "kphi", "c", "phi", "K", "density", "load"}
    with pytest.raises(ProblemError, match=r"\[uncertainty\] samples: expected an integer >= 2"):
        u.replace(samples=0)


def test_verification_sample_uses_another_seed():
    u = Uncertainty(samples=500, seed=3, cov=dict(kc=0.3, load=0.1), verification_samples=500)
    design = draw_samples(u, SOIL, LOAD)
    check = verification_samples(u, SOIL, LOAD)
    assert check[1].shape == (500,)
    assert not np.any(np.isin(np.asarray(check[0].kc), np.asarray(design[0].kc)))
    same = draw_samples(u, SOIL, LOAD, count=500, seed=3 + VERIFICATION_SEED_OFFSET)
    np.testing.assert_array_equal(np.asarray(same[0].kc), np.asarray(check[0].kc))
    np.testing.assert_array_equal(np.asarray(same[1]), np.asarray(check[1]))
