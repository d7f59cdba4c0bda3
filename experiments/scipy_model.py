"""Plain SciPy/NumPy reference of the flexible-metal-wheel terramechanics model.

Slow and accurate on purpose: every integral is an adaptive ``scipy.integrate.quad``
and every root a ``scipy.optimize.brentq``.  It is (1) the float64 reference the
JAX model is tested against and (2) the "written by hand" baseline of the speed
benchmark.  Equations follow issue 2, "The model", items 1-12 (source-paper
equation numbers in brackets); SI units throughout (m, N, Pa, rad); all angles
are positive magnitudes measured from the downward vertical.

Endpoint behaviour.  Bekker's stress sigma = k (r (cos t - cos te))^n vanishes
like (te - t)^n at the entry / exit angle te, which spoils the convergence of
ordinary quadrature (n is not an integer; for n < 1 the derivative is infinite).
Writing cos t - cos te = (te - t) sin((te + t)/2) sinc((te - t)/2) moves the
singular factor into the weight: the smooth rest is integrated by QUADPACK's
QAWS (``weight='alg'``, ``wvar=(0, n)``).  The independent check ``method="gauss"``
uses fixed high-order Gauss-Jacobi / Gauss-Legendre rules on the same split.

``wong_reece`` is the classical Wong-Reece driven rigid wheel (max-stress angle
theta_m = (a0 + a1 i) theta_1, exit angle 0).  Its rear-region stress vanishes like
t^n at the exit angle, so that region uses the left-endpoint weight (``wvar=(n, 0)``,
``integrate_pow_left``).
"""
from functools import lru_cache
import math
import time

import numpy as np
from scipy.integrate import quad
from scipy.optimize import brentq
from scipy.special import roots_jacobi, roots_legendre

EPSABS, EPSREL, LIMIT = 1e-15, 1e-13, 200  # quad tolerances (angle integrals are dimensionless)
XTOL, RTOL = 1e-300, 4 * np.finfo(float).eps   # brentq: relative ~1e-15
GAUSS_NODES = 160                          # order of the "gauss" check rules

REFERENCE_WHEEL = dict(diameter=1.0, width=0.3, lam=0.75, k1=178.21e3, k2=4187.66e3,
                       lug_height=0.0015, rebound=0.3, rigid=False)
JLU_M1 = dict(n=1.03, kc=22.14e3, kphi=1438.5e3, c=320.0, phi=math.radians(34.6),
              K=0.0121, density=1870.0, gravity=9.81)


# --------------------------------------------------------------------------- quadrature
@lru_cache(maxsize=None)
def _jacobi(n, m):
    return roots_jacobi(m, n, 0.0)   # nodes/weights for weight (1 - x)^n on [-1, 1]


def integrate(g, a, b, method="quad"):
    """Integral of a smooth g over [a, b]."""
    if b <= a:
        return 0.0
    if method == "quad":
        return quad(g, a, b, epsabs=EPSABS, epsrel=EPSREL, limit=LIMIT)[0]
    x, w = roots_legendre(GAUSS_NODES)
    h = 0.5 * (b - a)
    return h * float(np.dot(w, [g(a + h * (xi + 1.0)) for xi in x]))


def integrate_pow(g, a, b, n, method="quad"):
    """Integral of g(t) (b - t)^n over [a, b], g smooth (the Bekker endpoint weight)."""
    if b <= a:
        return 0.0
    if method == "quad":
        return quad(g, a, b, weight="alg", wvar=(0.0, n),
                    epsabs=EPSABS, epsrel=EPSREL, limit=LIMIT)[0]
    x, w = _jacobi(n, GAUSS_NODES)
    h = 0.5 * (b - a)
    return h ** (n + 1.0) * float(np.dot(w, [g(a + h * (xi + 1.0)) for xi in x]))


@lru_cache(maxsize=None)
def _jacobi_left(n, m):
    return roots_jacobi(m, 0.0, n)   # nodes/weights for weight (1 + x)^n on [-1, 1]


def integrate_pow_left(g, a, b, n, method="quad"):
    """Integral of g(t) (t - a)^n over [a, b], g smooth (weight at the left endpoint)."""
    if b <= a:
        return 0.0
    if method == "quad":
        return quad(g, a, b, weight="alg", wvar=(n, 0.0),
                    epsabs=EPSABS, epsrel=EPSREL, limit=LIMIT)[0]
    x, w = _jacobi_left(n, GAUSS_NODES)
    h = 0.5 * (b - a)
    return h ** (n + 1.0) * float(np.dot(w, [g(a + h * (xi + 1.0)) for xi in x]))


def _bekker_ratio(t, te):
    """(cos t - cos te)/(te - t), evaluated without cancellation near t = te."""
    u = 0.5 * (te - t)
    return math.sin(0.5 * (te + t)) * (math.sin(u) / u if u != 0.0 else 1.0)


# --------------------------------------------------------------------------- soil helpers
def terzaghi_factors(phi):
    """Terzaghi bearing factors and bulldozing coefficients (item 8; Eqs. 27-29), phi in rad."""
    tp = math.tan(phi)
    N_q = math.exp((1.5 * math.pi - phi) * tp) / (2.0 * math.cos(math.pi / 4 + phi / 2) ** 2)
    N_c = (N_q - 1.0) / tp
    N_gamma = 2.0 * (N_q + 1.0) * tp / (1.0 + 0.4 * math.sin(4.0 * phi))
    K_c = (N_c - tp) * math.cos(phi) ** 2
    K_gamma = (2.0 * N_gamma / tp + 1.0) * math.cos(phi) ** 2
    return dict(N_q=N_q, N_c=N_c, N_gamma=N_gamma, K_c=K_c, K_gamma=K_gamma)


def _check(wheel, soil, load, slip=0.0):
    for name, v in [("diameter", wheel["diameter"]), ("width", wheel["width"]),
                    ("k1", wheel["k1"]), ("n", soil["n"]), ("K", soil["K"]),
                    ("density", soil["density"]), ("gravity", soil["gravity"]), ("load", load)]:
        if not v > 0:
            raise ValueError(f"{name} = {v!r} must be > 0")
    if not 0.0 < wheel["lam"] <= 1.0:
        raise ValueError(f"lam = {wheel['lam']!r} must be in (0, 1]")
    if not 0.0 <= wheel["rebound"] <= 1.0:
        raise ValueError(f"rebound = {wheel['rebound']!r} must be in [0, 1]")
    if not 0.0 < soil["phi"] < math.pi / 2:
        raise ValueError(f"phi = {soil['phi']!r} rad must be in (0, pi/2)")
    if not 0.0 <= slip < 1.0:
        raise ValueError(f"slip = {slip!r} must be in [0, 1)")


def _pressure_constant(wheel, soil):
    """k = kc/B* + kphi (N/m^(n+2)), B* = lam B (Eq. 6)."""
    return soil["kc"] / (wheel["lam"] * wheel["width"]) + soil["kphi"]


def _entry_angle(r, depth, what):
    """acos((r - depth)/r); depth below the axle centre is r - depth >= 0 (theta <= pi/2)."""
    x = (r - depth) / r
    if x < -4 * np.finfo(float).eps:                       # tolerate rounding at theta = pi/2
        raise ValueError(f"{what}: the soil would rise above the axle (depth {depth:.6g} m > "
                         f"radius {r:.6g} m, entry angle beyond 90 deg)")
    return math.acos(max(x, 0.0))


def _arc_integral(te, ta, n, weight, method):
    """Integral over [ta, te] of (cos t - cos te)^n * weight(t)."""
    return integrate_pow(lambda t: _bekker_ratio(t, te) ** n * weight(t), ta, te, n, method)


# --------------------------------------------------------------------------- static sinkage
def _static_flexible(wheel, soil, load, method):
    """Items 1-3 (Eqs. 1-11): delta from 2 F1(delta) + W1(delta) = W."""
    r, Bs, n, k = wheel["diameter"] / 2, wheel["lam"] * wheel["width"], soil["n"], _pressure_constant(wheel, soil)
    k1, k2 = wheel["k1"], wheel["k2"]

    def geometry(d):
        W1 = k1 * d + k2 * d * d                                  # Eq. 1
        lt = 2.0 * math.sqrt(2.0 * r * d - d * d)                 # Eq. 7
        pg = W1 / (lt * Bs)                                        # Eq. 5
        ze = (pg / k) ** (1.0 / n)                                 # Eq. 4
        return W1, lt, pg, ze

    def depth_margin(d):                                          # r - delta - z_e
        return r - d - geometry(d)[3]

    def residual(d):
        W1, lt, pg, ze = geometry(d)
        tc, t1 = math.acos((r - d) / r), _entry_angle(r, d + ze, "static sinkage")
        F1 = Bs * k * r ** (n + 1) * _arc_integral(t1, tc, n, math.cos, method)   # Eq. 11
        return 2.0 * F1 + W1 - load                                # Eq. 2

    hi = min((-k1 + math.sqrt(k1 * k1 + 4.0 * k2 * load)) / (2.0 * k2), r)     # W1(hi) = W
    if depth_margin(hi) < 0.0:                                   # cap where theta_1 = pi/2
        hi = brentq(depth_margin, 1e-300, hi, xtol=XTOL, rtol=RTOL)
    if residual(hi) < 0.0:
        raise ValueError(f"no static equilibrium: load {load:.6g} N is too high for this soil "
                         f"and wheel (the soil would have to rise above the axle)")
    d = brentq(residual, 1e-300, hi, xtol=XTOL, rtol=RTOL)
    W1, lt, pg, ze = geometry(d)
    tc, t1 = math.acos((r - d) / r), _entry_angle(r, d + ze, "static sinkage")
    F1 = Bs * k * r ** (n + 1) * _arc_integral(t1, tc, n, math.cos, method)
    return dict(deformation=d, sinkage=ze, entry_angle=t1, flat_angle=tc, flat_length=lt,
                ground_pressure=pg, arc_force=F1, flat_force=W1)


def _static_rigid(wheel, soil, load, method):
    """Item 12: W = 2 B* k r^(n+1) int_0^theta1 (cos t - cos theta1)^n cos t dt."""
    r, Bs, n, k = wheel["diameter"] / 2, wheel["lam"] * wheel["width"], soil["n"], _pressure_constant(wheel, soil)
    F1 = lambda t1: Bs * k * r ** (n + 1) * _arc_integral(t1, 0.0, n, math.cos, method)
    if 2.0 * F1(math.pi / 2) < load:
        raise ValueError(f"no static equilibrium: load {load:.6g} N is too high for this soil and "
                         f"rigid wheel (the soil would have to rise above the axle)")
    t1 = brentq(lambda t: 2.0 * F1(t) - load, 1e-300, math.pi / 2, xtol=XTOL, rtol=RTOL)
    ze = r * (1.0 - math.cos(t1))
    # No flat section; ground_pressure is reported as the Bekker pressure k z_e^n at the bottom
    # (for the flexible wheel p_g = k z_e^n holds identically by Eq. 4).
    return dict(deformation=0.0, sinkage=ze, entry_angle=t1, flat_angle=0.0, flat_length=0.0,
                ground_pressure=k * ze ** n, arc_force=F1(t1), flat_force=0.0)


def static_sinkage(wheel, soil, load, method="quad"):
    """Static solution (items 1-3, rigid: item 12).  load in N.

    Returns dict: deformation delta (m), sinkage z_e (m), entry_angle theta_1 (rad),
    flat_angle theta_c (rad), flat_length l_t (m), ground_pressure p_g (Pa),
    arc_force F1 (N, one arc), flat_force W1 (N)."""
    _check(wheel, soil, load)
    return (_static_rigid if wheel["rigid"] else _static_flexible)(wheel, soil, load, method)


# --------------------------------------------------------------------------- dynamic part
def _dynamic(wheel, soil, st, slip, z, method):
    """Items 4-10 (Eqs. 13-36) for a given dynamic sinkage z (m) and static solution st."""
    r, B, n = wheel["diameter"] / 2, wheel["width"], soil["n"]
    Bs, k, i = wheel["lam"] * B, _pressure_constant(wheel, soil), slip
    c, phi, K, tp = soil["c"], soil["phi"], soil["K"], math.tan(soil["phi"])
    gamma = soil["density"] * soil["gravity"]
    d, lt, tc = st["deformation"], st["flat_length"], st["flat_angle"]
    W1 = wheel["k1"] * d + wheel["k2"] * d * d if not wheel["rigid"] else 0.0

    t1 = _entry_angle(r, d + z, "dynamic sinkage")                          # item 4
    t2 = math.acos((r - d - wheel["rebound"] * z) / r)
    j1 = lambda t: r * ((t1 - t) - (1 - i) * (math.sin(t1) - math.sin(t)))  # Eq. 19
    jB = j1(tc)
    jC = jB + i * lt                                                        # Eq. 21 at x = l_t
    j2 = lambda t: jC + r * ((t - tc) - (1 - i) * (math.sin(t) - math.sin(tc)))
    S1 = lambda t: -math.expm1(-j1(t) / K)                                  # Janosi factor
    S2 = lambda t: -math.expm1(-j2(t) / K)
    kr = k * r ** n

    def arc(te, S, w):
        """(int sigma w dt, int tau w dt) over [theta_c, te] (Eqs. 16, 18, 22, 24)."""
        sig = kr * _arc_integral(te, tc, n, w, method)
        tau = c * integrate(lambda t: S(t) * w(t), tc, te, method) \
            + tp * kr * _arc_integral(te, tc, n, lambda t: S(t) * w(t), method)
        return sig, tau

    one = lambda t: 1.0
    s1_sin, _ = arc(t1, S1, math.sin)
    s1_cos, t1_cos = arc(t1, S1, math.cos)
    _, t1_one = arc(t1, S1, one)
    _, t1_sin = arc(t1, S1, math.sin)
    s2_sin, _ = arc(t2, S2, math.sin)
    s2_cos, t2_cos = arc(t2, S2, math.cos)
    _, t2_one = arc(t2, S2, one)
    _, t2_sin = arc(t2, S2, math.sin)

    sBC = k * z ** n                                                        # Eq. 17
    tau_flat = (c + sBC * tp) * integrate(lambda x: -math.expm1(-(jB + i * x) / K), 0.0, lt, method)  # Eq. 23

    Rc = Bs * r * (s1_sin - s2_sin)                                         # Eq. 26
    H = Bs * r * t1_cos + Bs * tau_flat + Bs * r * t2_cos                   # Eq. 31
    T = Bs * r * r * t1_one + Bs * r * math.cos(tc) * tau_flat + Bs * r * r * t2_one   # Eq. 36
    Fz = Bs * r * (s1_cos + t1_sin) + W1 + Bs * r * (s2_cos - t2_sin)       # Eq. 25 (item 10)

    tz = terzaghi_factors(phi)                                              # Eqs. 27-30
    l = st["sinkage"] * math.tan(math.pi / 4 - phi / 2) ** 2
    front = (B * math.sin(t1 + phi) / (2 * math.sin(t1) * math.cos(phi))      # -> 0 as z -> 0
             * (2 * z * c * tz["K_c"] + gamma * z * z * tz["K_gamma"])) if t1 > 0 else 0.0
    Rb = (front + math.pi * l ** 3 * gamma * (90.0 - math.degrees(phi)) / 540.0
          + c * math.pi * l * l / 180.0 + c * l * l * math.tan(math.pi / 4 + phi / 2))
    Nphi, hb = math.tan(math.pi / 4 + phi / 2) ** 2, wheel["lug_height"]   # Eqs. 32-33
    Fp = B * (0.5 * gamma * hb * hb * Nphi + sBC * hb * Nphi + 2 * c * hb * Nphi)
    return dict(sinkage=z, entry_angle=t1, exit_angle=t2, flat_angle=tc, deformation=d,
                thrust=H, tread_thrust=Fp, compaction_resistance=Rc, bulldozing_resistance=Rb,
                drawbar_pull=H + Fp - Rc - Rb, torque=T, vertical_force=Fz)   # Eq. 35


def traction(wheel, soil, load, slip, sinkage_model="lyasko", method="quad"):
    """Dynamic traction at slip i in [0, 1) (items 4-12).  load in N.

    sinkage_model "lyasko": z' = (1+i)/(1-0.5 i) z_e (Eq. 12); "equilibrium": z' is the
    root of F_z(z') = W in (0, r - delta].  Returns dict: sinkage z' (m), entry_angle,
    exit_angle, flat_angle (rad), deformation (m), thrust H, tread_thrust F_p,
    compaction_resistance R_c, bulldozing_resistance R_b, drawbar_pull DP (N),
    torque T (N m), vertical_force F_z (N)."""
    _check(wheel, soil, load, slip)
    st = static_sinkage(wheel, soil, load, method)
    if sinkage_model == "lyasko":
        z = (1 + slip) / (1 - 0.5 * slip) * st["sinkage"]
    elif sinkage_model == "equilibrium":
        zmax = wheel["diameter"] / 2 - st["deformation"]
        f = lambda z: _dynamic(wheel, soil, st, slip, z, method)["vertical_force"] - load
        if f(zmax) < 0.0:
            raise ValueError(f"no dynamic equilibrium at slip {slip}: F_z < W = {load:.6g} N even "
                             f"with the soil up to the axle")
        z = brentq(f, 0.0, zmax, xtol=XTOL, rtol=RTOL)
    else:
        raise ValueError(f"sinkage_model = {sinkage_model!r} must be 'lyasko' or 'equilibrium'")
    return _dynamic(wheel, soil, st, slip, z, method)


# --------------------------------------------------------------------------- Wong-Reece wheel
def _wong_reece_sigma(th1, thm, th2, n, g, method):
    """int_th2^th1 (sigma / (k r^n)) g dt for the Wong-Reece stress, split at thm.

    Front [thm, th1]: (cos t - cos th1)^n = (th1 - t)^n R(t)^n, weight (th1 - t)^n.
    Rear [th2, thm]: cos u - cos th1 with u = th1 - rho (t - th2), rho = (th1 - thm)/(thm - th2),
    equals rho (t - th2) R(u); so (rho (t - th2))^n R(u)^n, weight (t - th2)^n."""
    front = integrate_pow(lambda t: _bekker_ratio(t, th1) ** n * g(t), thm, th1, n, method)
    rho = (th1 - thm) / (thm - th2)

    def rear_g(t):
        d = rho * (t - th2)                                   # th1 - u, exact
        u = 0.5 * d
        return (math.sin(th1 - u) * (math.sin(u) / u if u != 0.0 else 1.0)) ** n * g(t)

    return front + rho ** n * integrate_pow_left(rear_g, th2, thm, n, method)


def wong_reece(wheel, soil, load, slip, a0=0.4, a1=0.2, bulldozing=False, tread=False,
               lug_effect=0.0, method="quad"):
    """Classical Wong-Reece driven rigid wheel (Wong & Reece 1967; Wong, Theory of Ground
    Vehicles, ch. 4) at slip i in [0, 1).  load in N.

    Equivalent width b = lam B, k = kc/b + kphi, shear radius r_s = r + lug_effect h_b
    (lug_effect = 1: shearing at the grouser tips).  Exit angle th2 = 0, max-stress angle
    thm = (a0 + a1 i) th1; front sigma = k r^n (cos t - cos th1)^n on [thm, th1], rear
    sigma = k r^n (cos(th1 - t (th1 - thm)/thm) - cos th1)^n on [0, thm];
    j = r_s ((th1 - t) - (1 - i)(sin th1 - sin t)), tau = (c + sigma tan phi)(1 - exp(-j/K)).
    th1 solves b r int sigma cos + b r_s int tau sin = W.  H = b r_s int tau cos,
    R_c = b r int sigma sin, T = b r_s^2 int tau; R_b (Eq. 27 with z' = z_e = z, full width B)
    only if bulldozing, F_p (Eq. 32, q = k z^n) only if tread; DP = H + F_p - R_c - R_b.
    Returns the same keys as traction (exit_angle, flat_angle, deformation are 0) plus
    max_stress_angle."""
    _check(dict(wheel, k1=1.0, rebound=0.0), soil, load, slip)   # k1, rebound: not used here
    if method not in ("quad", "gauss"):
        raise ValueError(f"method = {method!r} must be 'quad' or 'gauss'")
    hb = wheel["lug_height"]
    if not (hb >= 0.0 and math.isfinite(hb)):
        raise ValueError(f"lug_height = {hb!r} must be >= 0")
    if not (lug_effect >= 0.0 and math.isfinite(lug_effect)):
        raise ValueError(f"lug_effect = {lug_effect!r} must be >= 0")
    ratio = a0 + a1 * slip
    if not 0.0 < ratio < 1.0:
        raise ValueError(f"a0 + a1*slip = {ratio!r} must be in (0, 1) (max-stress angle "
                         f"strictly between exit and entry angle)")
    r, B, n, i = wheel["diameter"] / 2, wheel["width"], soil["n"], slip
    b, k = wheel["lam"] * B, _pressure_constant(wheel, soil)
    if not k > 0:
        raise ValueError(f"k = kc/b + kphi = {k!r} must be > 0")
    c, phi, K, tp = soil["c"], soil["phi"], soil["K"], math.tan(soil["phi"])
    gamma = soil["density"] * soil["gravity"]
    rs, kr, th2 = r + lug_effect * hb, k * r ** n, 0.0

    def parts(th1, which):
        """Dimensional integrals int sigma w, int tau w at entry angle th1 for w in which."""
        thm = ratio * th1
        S = lambda t: -math.expm1(-rs * ((th1 - t) - (1 - i) * (math.sin(th1) - math.sin(t))) / K)
        out = {}
        for name, w in which:
            if name.startswith("sigma"):
                out[name] = kr * _wong_reece_sigma(th1, thm, th2, n, w, method)
            else:
                Sw = lambda t: S(t) * w(t)
                out[name] = (c * (integrate(Sw, th2, thm, method) + integrate(Sw, thm, th1, method))
                             + tp * kr * _wong_reece_sigma(th1, thm, th2, n, Sw, method))
        return out

    one = lambda t: 1.0
    VERT = (("sigma_cos", math.cos), ("tau_sin", math.sin))

    def vertical(th1):
        p = parts(th1, VERT)
        return b * r * p["sigma_cos"] + b * rs * p["tau_sin"]

    if vertical(math.pi / 2) < load:
        raise ValueError(f"no Wong-Reece equilibrium at slip {slip}: load {load:.6g} N would put "
                         f"the soil above the axle (entry angle beyond 90 deg)")
    th1 = brentq(lambda t: vertical(t) - load, 1e-300, math.pi / 2, xtol=XTOL, rtol=RTOL)
    p = parts(th1, VERT + (("sigma_sin", math.sin), ("tau_cos", math.cos), ("tau_one", one)))
    z = r * (1.0 - math.cos(th1))
    H, Rc, T = b * rs * p["tau_cos"], b * r * p["sigma_sin"], b * rs * rs * p["tau_one"]
    Fz = b * r * p["sigma_cos"] + b * rs * p["tau_sin"]

    Rb = 0.0
    if bulldozing:                                                          # Eq. 27, z' = z_e = z
        tz = terzaghi_factors(phi)
        l = z * math.tan(math.pi / 4 - phi / 2) ** 2
        front = B * math.sin(th1 + phi) / (2 * math.sin(th1) * math.cos(phi)) \
            * (2 * z * c * tz["K_c"] + gamma * z * z * tz["K_gamma"])
        Rb = (front + math.pi * l ** 3 * gamma * (90.0 - math.degrees(phi)) / 540.0
              + c * math.pi * l * l / 180.0 + c * l * l * math.tan(math.pi / 4 + phi / 2))
    Fp = 0.0
    if tread:                                                               # Eq. 32, q = k z^n
        Nphi = math.tan(math.pi / 4 + phi / 2) ** 2
        Fp = B * (0.5 * gamma * hb * hb * Nphi + k * z ** n * hb * Nphi + 2 * c * hb * Nphi)
    return dict(sinkage=z, entry_angle=th1, exit_angle=th2, max_stress_angle=ratio * th1,
                flat_angle=0.0, deformation=0.0, thrust=H, tread_thrust=Fp,
                compaction_resistance=Rc, bulldozing_resistance=Rb, drawbar_pull=H + Fp - Rc - Rb,
                torque=T, vertical_force=Fz)


# --------------------------------------------------------------------------- demo
if __name__ == "__main__":
    load = 4000.0
    st = static_sinkage(REFERENCE_WHEEL, JLU_M1, load)
    print(f"static (reference wheel, {load:.0f} N): delta = {st['deformation']*1e3:.4f} mm, "
          f"z_e = {st['sinkage']*1e3:.4f} mm, theta_1 = {math.degrees(st['entry_angle']):.4f} deg, "
          f"theta_c = {math.degrees(st['flat_angle']):.4f} deg")
    cols = ["sinkage", "drawbar_pull", "torque", "thrust", "compaction_resistance",
            "bulldozing_resistance", "vertical_force"]
    for rigid in (False, True):
        wheel = dict(REFERENCE_WHEEL, rigid=rigid)
        for model in ("lyasko", "equilibrium"):
            print(f"\n{'rigid' if rigid else 'flexible'} wheel, {model}:")
            print(f"{'slip':>5} {'z[mm]':>9} {'DP[N]':>10} {'T[Nm]':>10} {'H[N]':>10} "
                  f"{'Rc[N]':>9} {'Rb[N]':>9} {'Fz[N]':>10}")
            for s in (0.0, 0.2, 0.4, 0.6, 0.8):
                tr = traction(wheel, JLU_M1, load, s, model)
                v = [tr[c_] for c_ in cols]
                print(f"{s:5.2f} {v[0]*1e3:9.4f} {v[1]:10.3f} {v[2]:10.3f} {v[3]:10.3f} "
                      f"{v[4]:9.3f} {v[5]:9.3f} {v[6]:10.3f}")
    print("\ntiming (reference wheel, 4000 N, slips 0..0.8):")
    for rigid in (False, True):
        for model in ("lyasko", "equilibrium"):
            wheel, count, t0 = dict(REFERENCE_WHEEL, rigid=rigid), 0, time.perf_counter()
            while time.perf_counter() - t0 < 2.0:
                traction(wheel, JLU_M1, load, 0.2 * (count % 5), model)
                count += 1
            rate = count / (time.perf_counter() - t0)
            print(f"  {'rigid' if rigid else 'flexible':8s} {model:12s} {rate:8.1f} evaluations/s")
