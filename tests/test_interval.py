"""Soundness, edge cases and tightness of sdcp.interval.

Oracle: exact rationals (fractions.Fraction) for + - * / sqrt sqr and integer powers, mpmath at 200
bits for exp, log, sin, cos, tanh, sigmoid. A transcendental value at a double (other than the exact
cases exp(0), log(1), ...) is never closer to a double than far more than 2^-200 relative, so the
200-bit comparison decides containment.

The property test draws 8,000 seeded cases for each of 13 operations (104,000 in all), half thin
(point) intervals and half wide ones, from distributions that stress the implementation: all
magnitudes from subnormal to 1e308, near 0, near multiples of pi/2 and of ln 2 (where argument
reduction cancels), near the overflow/underflow thresholds of exp, at the branch points of tanh and
sigmoid, exact small values, negative arguments. For a wide interval the true range is checked
through its extremes (endpoints, corners, interior extrema) plus two sample points inside. The fast
enclosures (elementary_fast.cpp) get their own runs: exp, tanh, sigmoid 36,000 cases each, sin and
cos 50,000 each with infinite ends, negative zero and ends at the extrema added.
"""

from __future__ import annotations

import math
import re
from fractions import Fraction
from pathlib import Path

import mpmath
import numpy as np
import pytest

from sdcp import interval as iv

PREC = 200
SEED = 20261212
CASES_PER_OP = 8000
TINY = 5e-324
MAXD = 1.7976931348623157e308


@pytest.fixture(autouse=True)
def _mp_precision():
    with mpmath.workprec(PREC):
        yield


# --------------------------------------------------------------------------------------------
# argument distributions


def _signed(rng: np.random.Generator, x: np.ndarray) -> np.ndarray:
    return np.where(rng.random(x.shape) < 0.5, -x, x)


def _ulps(rng: np.random.Generator, x: np.ndarray, k: int = 4) -> np.ndarray:
    """x moved by a random number of ulps in [-k, k]."""
    steps = rng.integers(-k, k + 1, x.shape)
    out = x.copy()
    for i in range(k):
        out = np.where(steps > i, np.nextafter(out, np.inf), out)
        out = np.where(steps < -i, np.nextafter(out, -np.inf), out)
    return out


def _mix(rng: np.random.Generator, n: int, parts: list[np.ndarray]) -> np.ndarray:
    """n draws, each from a randomly chosen part (each part has n candidates)."""
    which = rng.integers(0, len(parts), n)
    stacked = np.stack(parts)
    return stacked[which, np.arange(n)]


def _general(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    return [
        rng.uniform(-10, 10, n),
        _signed(rng, 10.0 ** rng.uniform(-323.3, 308.2, n)),  # subnormal to huge
        _signed(rng, 10.0 ** rng.uniform(-20, 0, n)),  # near 0
        rng.integers(-40, 41, n) / 4.0,  # exact small values, 0 included
    ]


def _points(rng: np.random.Generator, n: int, fn: str) -> np.ndarray:
    """Stress distribution of points for function `fn`."""
    g = _general(rng, n)
    if fn == "exp":
        ln2_multiples = _ulps(rng, rng.integers(-1074, 1024, n) * math.log(2), 8)
        parts = g + [
            rng.uniform(-750, 712, n),
            709.78 + rng.uniform(-0.01, 0.02, n),  # overflow threshold 709.7827
            rng.uniform(-746, -708, n),  # results in the subnormal range
            ln2_multiples,
            _ulps(rng, (rng.integers(-1075, 1024, n) + 0.5) * math.log(2), 8),  # |r| at its largest
            _signed(rng, 1000 * math.log(2) + rng.uniform(-1, 1, n)),  # fast exp: scaling in two steps
        ]
    elif fn in ("log", "sqrt"):
        parts = [
            10.0 ** rng.uniform(-323.3, 308.2, n),
            1.0 + _signed(rng, 10.0 ** rng.uniform(-16, -0.5, n)),  # near 1
            _ulps(rng, np.ldexp(math.sqrt(0.5), rng.integers(-1070, 1020, n)), 3),  # reduction boundary
            np.ldexp(1.0, rng.integers(-1074, 1024, n)),  # powers of 2
            TINY * rng.integers(1, 2**20, n),  # subnormals
            rng.uniform(0, 100, n) ** 2,
        ]
    elif fn in ("sin", "cos"):
        k = np.where(rng.random(n) < 0.5, rng.integers(-100, 101, n), rng.integers(-(2**19), 2**19 + 1, n))
        parts = g + [
            _ulps(rng, k * (math.pi / 2), 6),  # near multiples of pi/2 (reduction cancels)
            k * (math.pi / 2) + _signed(rng, 10.0 ** rng.uniform(-15, -1, n)),
            rng.uniform(-1e6, 1e6, n),
            _signed(rng, 2**19 * math.pi / 2 * rng.uniform(0.999, 1.001, n)),  # reduction limit
            _signed(rng, _ulps(rng, np.full(n, 2.0**19), 4)),  # fast limit (beyond: the reference)
            _signed(rng, _ulps(rng, np.full(n, 2.0**-26), 4)),  # fast tiny branch
            _signed(rng, TINY * rng.integers(1, 2**20, n)),  # subnormals
        ]
    elif fn == "tanh":
        parts = g + [
            _signed(rng, 0.5 + _signed(rng, 10.0 ** rng.uniform(-16, -2, n))),  # branch at 0.5
            _signed(rng, 20.0 + _signed(rng, 10.0 ** rng.uniform(-14, 0, n))),  # branch at 20
            _signed(rng, 0.175 + _signed(rng, 10.0 ** rng.uniform(-16, -2, n))),  # fast branch at 0.175
            _signed(rng, _ulps(rng, np.full(n, 2.0**-28), 4)),  # tanh x ~ x below 2^-28
            rng.uniform(-25, 25, n),
            _signed(rng, 10.0 ** rng.uniform(-323.3, -5, n)),
        ]
    elif fn == "sigmoid":
        parts = g + [
            rng.uniform(-800, 800, n),
            rng.uniform(-750, -700, n),  # e^x near the subnormal range
            _signed(rng, rng.uniform(30, 45, n)),  # 1 - sigmoid below an ulp of 1
            _signed(rng, 10.0 ** rng.uniform(-323.3, -5, n)),
        ]
    else:  # sqr and the binary operations
        parts = g + [
            _signed(rng, 10.0 ** rng.uniform(-170, 160, n)),  # squares near both range ends
            _signed(rng, TINY * rng.integers(1, 2**20, n)),  # subnormal operands, normal quotients
        ]
    return _mix(rng, n, parts)


def _intervals(rng: np.random.Generator, n: int, fn: str) -> tuple[np.ndarray, np.ndarray]:
    """First half thin [x, x], second half wide [x, x + w] with relative or absolute widths."""
    x = _points(rng, n, fn)
    half = n // 2
    lo, hi = x.copy(), x.copy()
    xw = x[half:]
    rel = np.abs(xw) * 10.0 ** rng.uniform(-16, 0.3, xw.shape)
    absw = 10.0 ** rng.uniform(-12, 1, xw.shape)
    w = np.where(rng.random(xw.shape) < 0.5, rel, absw)
    if fn in ("sin", "cos"):
        w = np.minimum(w, rng.uniform(0, 8, xw.shape))  # wider than 2 pi is trivially [-1, 1]
    with np.errstate(over="ignore"):
        hi[half:] = np.minimum(xw + w, MAXD)
    if fn == "sqrt":  # some intervals reach below 0: the domain is clipped
        neg = rng.random(n - half) < 0.2
        lo[half:] = np.where(neg, -w, lo[half:])
    if fn == "log":
        neg = rng.random(n - half) < 0.1
        lo[half:] = np.where(neg, -w, lo[half:])
    return lo, hi


def _inside(rng: np.random.Generator, a: float, b: float) -> list[float]:
    """Two points of [a, b] (doubles), chosen at random."""
    if a == b:
        return []
    ts = rng.random(2)
    return [min(max(a + t * (b - a), a), b) for t in ts]


# --------------------------------------------------------------------------------------------
# oracles


MP_FUNCS = {
    "exp": mpmath.exp,
    "log": mpmath.log,
    "sin": mpmath.sin,
    "cos": mpmath.cos,
    "tanh": mpmath.tanh,
    "sigmoid": lambda x: 1 / (1 + mpmath.exp(-x)),
}


def _true_values(fn: str, a: float, b: float, rng: np.random.Generator) -> list:
    """Values of fn whose hull is the true range over [a, b] (plus interior samples).

    mpf / Fraction values; for log with a <= 0 the range is unbounded below, returned as -inf."""
    pts = [a, b] + _inside(rng, a, b)
    if fn == "sqrt":
        return [("sqrt", Fraction(max(p, 0.0))) for p in pts]
    if fn == "sqr":
        vals = [Fraction(p) ** 2 for p in pts]
        return vals + ([Fraction(0)] if a <= 0 <= b else [])
    if fn == "log" and a <= 0:
        return [-math.inf] + [mpmath.log(mpmath.mpf(p)) for p in pts if p > 0]
    f = MP_FUNCS[fn]
    vals = [f(mpmath.mpf(p)) for p in pts]
    if fn in ("sin", "cos") and a != b:
        # interior extrema: sin at pi/2 + j pi, cos at j pi
        half_pi = mpmath.pi / 2
        j0 = int(mpmath.ceil(mpmath.mpf(a) / half_pi))
        j1 = int(mpmath.floor(mpmath.mpf(b) / half_pi))
        for j in range(j0, j1 + 1):
            vals.append(f(j * half_pi))
    return vals


def _contains(lo: float, hi: float, v) -> bool:
    if isinstance(v, tuple):  # ("sqrt", t): lo <= sqrt(t) <= hi, decided exactly by squares
        t = v[1]
        return (lo <= 0 or Fraction(lo) ** 2 <= t) and (hi == math.inf or (hi >= 0 and Fraction(hi) ** 2 >= t))
    if isinstance(v, float):  # +-inf
        return lo <= v <= hi
    if isinstance(v, Fraction):
        return lo <= v <= hi
    return mpmath.mpf(lo) <= v <= mpmath.mpf(hi)


# --------------------------------------------------------------------------------------------
# the property test


UNARY = ["exp", "log", "sin", "cos", "tanh", "sigmoid", "sqrt", "sqr"]
BINARY = ["+", "-", "*", "/"]


def _check_unary(fn: str, n: int, rng: np.random.Generator, impl: str | None = None) -> list[str]:
    """`impl`: the bound function's name when it is not `fn` itself (the reference enclosures)."""
    lo, hi = _intervals(rng, n, fn)
    out_lo, out_hi = iv.apply(fn, lo, hi) if impl is None else iv.interval_apply(impl, lo, hi)
    failures = []
    for a, b, ylo, yhi in zip(lo.tolist(), hi.tolist(), out_lo.tolist(), out_hi.tolist()):
        if not ylo <= yhi:
            failures.append(f"{fn}([{a!r}, {b!r}]) = [{ylo!r}, {yhi!r}] is not an interval")
            continue
        for v in _true_values(fn, a, b, rng):
            if not _contains(ylo, yhi, v):
                failures.append(f"{fn}([{a!r}, {b!r}]) = [{ylo!r}, {yhi!r}] misses {v}")
                break
    return failures


def _binary_true(op: str, a: tuple[float, float], b: tuple[float, float]) -> list[Fraction] | None:
    """Corner values (the extremes of + - * / over a box); None when / has 0 in the divisor."""
    if op == "/" and b[0] <= 0 <= b[1]:
        return None
    res = []
    for x in a:
        for y in b:
            fx, fy = Fraction(x), Fraction(y)
            res.append(fx + fy if op == "+" else fx - fy if op == "-" else fx * fy if op == "*" else fx / fy)
    return res


def _check_binary(op: str, n: int, rng: np.random.Generator) -> list[str]:
    alo, ahi = _intervals(rng, n, op)
    blo, bhi = _intervals(rng, n, op)
    perm = rng.permutation(n)  # mix thin with wide operands
    blo, bhi = blo[perm], bhi[perm]
    failures = []
    for a0, a1, b0, b1 in zip(alo.tolist(), ahi.tolist(), blo.tolist(), bhi.tolist()):
        x, y = iv.Interval(a0, a1), iv.Interval(b0, b1)
        r = x + y if op == "+" else x - y if op == "-" else x * y if op == "*" else x / y
        truth = _binary_true(op, (a0, a1), (b0, b1))
        if truth is None:
            ok = r.lo == -math.inf and r.hi == math.inf
        else:
            ok = all(r.lo <= v <= r.hi for v in truth)
        if not ok:
            failures.append(f"[{a0!r}, {a1!r}] {op} [{b0!r}, {b1!r}] = {r!r}")
    return failures


def _check_pow(n: int, rng: np.random.Generator) -> list[str]:
    lo, hi = _intervals(rng, n, "pow")
    # keep x^k inside a range where Fraction powers stay cheap
    exps = rng.choice([-7, -5, -3, -2, -1, 0, 1, 2, 3, 4, 5, 6, 7, 9, 12, 17, 31], n)
    failures = []
    for a, b, k in zip(lo.tolist(), hi.tolist(), exps.tolist()):
        if abs(a) > 1e40 or abs(b) > 1e40 or (0 < abs(a) < 1e-40) or (0 < abs(b) < 1e-40):
            a, b = a % 7.0 - 3.5, a % 7.0 - 3.5 + (b - a) % 3.0
        r = iv.pow(iv.Interval(a, b), k)
        if k < 0 and a <= 0 <= b:
            ok = r.lo == -math.inf and r.hi == math.inf
        else:
            pts = [a, b] + _inside(rng, a, b)
            vals = [Fraction(p) ** k for p in pts if not (k < 0 and p == 0)]
            if k > 0 and k % 2 == 0 and a <= 0 <= b:
                vals.append(Fraction(0))
            ok = all(r.lo <= v <= r.hi for v in vals)
        if not ok:
            failures.append(f"[{a!r}, {b!r}] ** {k} = {r!r}")
    return failures


def _run_property(cases_per_op: int) -> int:
    rng = np.random.default_rng(SEED)
    failures: list[str] = []
    total = 0
    for fn in UNARY:
        failures += _check_unary(fn, cases_per_op, rng)
        total += cases_per_op
    for op in BINARY:
        failures += _check_binary(op, cases_per_op, rng)
        total += cases_per_op
    failures += _check_pow(cases_per_op, rng)
    total += cases_per_op
    assert not failures, f"{len(failures)} unsound enclosures, e.g.:\n" + "\n".join(failures[:10])
    return total


@pytest.mark.slow  # a long sweep / full-size run: python -m pytest -m slow (README, Tests)
def test_property_soundness_104k_cases():
    total = _run_property(CASES_PER_OP)
    assert total >= 100_000


FAST = ("exp", "tanh", "sigmoid", "sin", "cos")  # fast enclosures (elementary_fast.cpp); reference_* the series


@pytest.mark.slow  # a long sweep / full-size run: python -m pytest -m slow (README, Tests)
def test_fast_elementary_soundness_108k_cases():
    """The fast exp, tanh, sigmoid (the engine's hot path) against mpmath, 36,000 cases each, half
    thin and half wide intervals (monotone range through the endpoints plus interior samples)."""
    rng = np.random.default_rng(SEED + 1)
    failures = [f for fn in ("exp", "tanh", "sigmoid") for f in _check_unary(fn, 36_000, rng)]
    assert not failures, f"{len(failures)} unsound enclosures, e.g.:\n" + "\n".join(failures[:10])


def _sincos_edges(rng: np.random.Generator, lo: np.ndarray, hi: np.ndarray) -> None:
    """Turn some of the wide intervals (second half) into the fast sin/cos's edge cases, in place:
    an end at an extremum j pi/2 (a few ulps off), an infinite end, a negative-zero end."""
    half = len(lo) // 2
    idx = np.arange(half, len(lo))
    which = rng.integers(0, 8, idx.size)
    j = rng.integers(-40, 41, idx.size) * (math.pi / 2)
    near_j = _ulps(rng, j, 3)
    width = rng.uniform(0, 3, idx.size)
    sel = idx[which == 0]  # [j pi/2 + ulps, ...]: the extremum just at or outside the low end
    lo[sel], hi[sel] = near_j[which == 0], near_j[which == 0] + width[which == 0]
    sel = idx[which == 1]  # [..., j pi/2 + ulps]: at the high end
    lo[sel], hi[sel] = near_j[which == 1] - width[which == 1], near_j[which == 1]
    sel = idx[which == 2]
    hi[sel] = math.inf
    sel = idx[which == 3]
    lo[sel] = -math.inf
    sel = idx[which == 4]  # [-0.0, w] and [-w, -0.0]
    lo[sel], hi[sel] = -0.0, width[which == 4]
    sel = idx[which == 5]
    lo[sel], hi[sel] = -width[which == 5], -0.0


@pytest.mark.slow  # a long sweep / full-size run: python -m pytest -m slow (README, Tests)
def test_fast_sincos_soundness_100k_cases():
    """The fast sin and cos against mpmath, 50,000 cases each: half thin, half wide intervals
    (thin and huge arguments, near multiples of pi/2, subnormals, the fast range's ends), a quarter
    of the wide ones at the extrema, with infinite ends or negative zero."""
    rng = np.random.default_rng(SEED + 4)
    failures: list[str] = []
    for fn in ("sin", "cos"):
        lo, hi = _intervals(rng, 50_000, fn)
        _sincos_edges(rng, lo, hi)
        out_lo, out_hi = iv.apply(fn, lo, hi)
        for a, b, ylo, yhi in zip(lo.tolist(), hi.tolist(), out_lo.tolist(), out_hi.tolist()):
            if math.isinf(a) or math.isinf(b):
                ok = (ylo, yhi) == (-1.0, 1.0)
            else:
                ok = ylo <= yhi and all(_contains(ylo, yhi, v) for v in _true_values(fn, a, b, rng))
            if not ok:
                failures.append(f"{fn}([{a!r}, {b!r}]) = [{ylo!r}, {yhi!r}]")
    assert not failures, f"{len(failures)} unsound enclosures, e.g.:\n" + "\n".join(failures[:10])


def test_fast_sincos_within_4_ulps_each_side():
    """Thin intervals in the fast range (2^-26 < |x| <= 2^19): each bound within 4 ulps of the
    true value (the widening is 3 steps each side of a result within ~1 ulp)."""
    rng = np.random.default_rng(SEED + 5)
    x = _points(rng, 20_000, "sin")
    x = x[(np.abs(x) > 2.0**-26) & (np.abs(x) <= 2.0**19)]
    worst = 0.0
    for fn in ("sin", "cos"):
        lo, hi = iv.apply(fn, x, x)
        for xi, a, b in zip(x.tolist(), lo.tolist(), hi.tolist()):
            t = MP_FUNCS[fn](mpmath.mpf(xi))
            ulp = mpmath.mpf(math.ulp(float(t)))
            worst = max(worst, float((t - mpmath.mpf(a)) / ulp), float((mpmath.mpf(b) - t) / ulp))
    assert worst <= 4.0, worst


@pytest.mark.slow  # a long sweep / full-size run: python -m pytest -m slow (README, Tests)
def test_reference_elementary_soundness():
    """The reference_* enclosures the fast ones are compared with, 4,000 cases each."""
    rng = np.random.default_rng(SEED + 2)
    failures = [f for fn in FAST for f in _check_unary(fn, 4_000, rng, impl=f"reference_{fn}")]
    assert not failures, "\n".join(failures[:10])


def test_fast_against_reference_width():
    """Both contain the truth; the fast enclosure is at most a few ulps wider than the reference."""
    rng = np.random.default_rng(SEED + 3)
    for fn in FAST:
        x = _points(rng, 20_000, fn)
        flo, fhi = iv.apply(fn, x, x)
        rlo, rhi = iv.interval_apply(f"reference_{fn}", x, x)
        assert np.all((flo <= rhi) & (rlo <= fhi)), fn  # both hold the true value
        finite = np.isfinite(fhi) & (np.abs(fhi) > 2.3e-308)
        ulp = np.maximum(np.spacing(np.abs(fhi)), np.spacing(np.abs(flo)))[finite]
        excess = ((fhi - flo)[finite] - (rhi - rlo)[finite]) / ulp
        assert excess.max() <= 48, (fn, excess.max())


# --------------------------------------------------------------------------------------------
# argument reduction constants (read from the C++ source, checked at 300 bits)


ELEMENTARY = Path(__file__).resolve().parents[1] / "cpp" / "src" / "elementary.cpp"


def _hexfloat_constants() -> dict[str, str]:
    src = ELEMENTARY.read_text()
    found = {}
    for name in ("kLn2Hi", "kLn2Lo", "kLn2", "kPio2_1", "kPio2_2", "kPio2_3"):
        m = re.search(rf"\b{name}\b\s*(?:=\s*|\()([^;]*);", src)
        assert m, f"constant {name} not found in {ELEMENTARY}"
        found[name] = m.group(1)
    return found


def _hex_values(text: str) -> list[float]:
    return [float.fromhex(h) for h in re.findall(r"-?0x[0-9a-fA-F.]+p[-+]?\d+", text)]


def _significant_bits(x: float) -> int:
    m, _ = math.frexp(x)
    mant = int(m * 2**53)
    return 53 - (mant & -mant).bit_length() + 1


@pytest.mark.skipif(not ELEMENTARY.exists(), reason="C++ source tree not present")
def test_cody_waite_constants():
    c = _hexfloat_constants()
    with mpmath.workprec(300):
        ln2, pio2 = mpmath.log(2), mpmath.pi / 2
        # ln 2 = hi + lo: hi short enough that k * hi is exact for the k used (|k| <= 1075)
        (hi,) = _hex_values(c["kLn2Hi"])
        assert _significant_bits(hi) + 11 <= 53
        (lo,) = set(_hex_values(c["kLn2Lo"]))  # the code encloses it by one ulp each side
        tail = ln2 - mpmath.mpf(hi)
        assert mpmath.mpf(np.nextafter(lo, -np.inf)) < tail < mpmath.mpf(np.nextafter(lo, np.inf))
        lo2, hi2 = _hex_values(c["kLn2"])
        assert mpmath.mpf(lo2) < ln2 < mpmath.mpf(hi2)
        # pi/2 = p1 + p2 + p3: p1, p2 short enough for k * p exact with |k| <= 2^19
        (p1,) = _hex_values(c["kPio2_1"])
        (p2,) = _hex_values(c["kPio2_2"])
        assert _significant_bits(p1) + 20 <= 53 and _significant_bits(p2) + 20 <= 53
        (p3,) = set(_hex_values(c["kPio2_3"]))
        tail = pio2 - mpmath.mpf(p1) - mpmath.mpf(p2)
        assert mpmath.mpf(np.nextafter(p3, -np.inf)) < tail < mpmath.mpf(np.nextafter(p3, np.inf))
        forms = ELEMENTARY.with_name("elementary_forms.hpp").read_text()  # the sin/cos extrema test
        (lo2,) = _hex_values(re.search(r"kPio2Lo\s*=\s*([^;]*);", forms).group(1))
        (hi2,) = _hex_values(re.search(r"kPio2Hi\s*=\s*([^;]*);", forms).group(1))
        assert mpmath.mpf(lo2) < pio2 < mpmath.mpf(hi2)


FAST_SOURCE = ELEMENTARY.with_name("elementary_fast.cpp")


@pytest.mark.skipif(not FAST_SOURCE.exists(), reason="C++ source tree not present")
def test_fast_kernel_constants():
    """The premises of the proof in elementary_fast.cpp: c_n = 1/n! rounded to nearest, n = 2..13;
    kLn2Hi short (k kLn2Hi exact), kLn2Lo the double nearest ln 2 - kLn2Hi."""
    src = FAST_SOURCE.read_text()
    table = re.search(r"kInvFact\[12\]\s*=\s*\{([^}]*)\}", src)
    assert table
    coefs = _hex_values(table.group(1))
    assert [Fraction(c) for c in coefs] == [Fraction(float(Fraction(1, math.factorial(n)))) for n in range(2, 14)]
    (hi,) = _hex_values(re.search(r"kLn2Hi\s*=\s*([^;]*);", src).group(1))
    (lo,) = _hex_values(re.search(r"kLn2Lo\s*=\s*([^;]*);", src).group(1))
    assert _significant_bits(hi) + 11 <= 53
    with mpmath.workprec(300):
        tail = mpmath.log(2) - mpmath.mpf(hi)
        assert float(tail) == lo  # mpf -> float rounds to nearest
        assert abs(mpmath.mpf(lo) - tail) < mpmath.mpf(2) ** -86


def _fast_constant(src: str, name: str) -> float:
    (v,) = _hex_values(re.search(rf"\b{name}\s*=\s*([^;]*);", src).group(1))
    return v


@pytest.mark.skipif(not FAST_SOURCE.exists(), reason="C++ source tree not present")
def test_fast_sincos_constants():
    """The premises of the sin/cos proof in elementary_fast.cpp: coefficients (-1)^j/n! rounded to
    nearest; pi/2 = P1 + P2 + P3 + P4 + tau with P1, P2, P3 multiples of 2^-32, 2^-65, 2^-98 below
    2, 2^-33, 2^-66, P4 the double nearest the rest, |tau| < 2^-159."""
    src = FAST_SOURCE.read_text()
    sin_c = _hex_values(re.search(r"kSinCoef\[8\]\s*=\s*\{([^}]*)\}", src).group(1))
    cos_c = _hex_values(re.search(r"kCosCoef\[7\]\s*=\s*\{([^}]*)\}", src).group(1))
    assert sin_c == [float(Fraction((-1) ** j, math.factorial(2 * j + 1))) for j in range(1, 9)]
    assert cos_c == [float(Fraction((-1) ** j, math.factorial(2 * j + 4))) for j in range(0, 7)]
    p = [Fraction(_fast_constant(src, f"kPio2_{i}")) for i in (1, 2, 3, 4)]
    for pi_, step, top in zip(p[:3], (2**-32, 2**-65, 2**-98), (2, 2**-33, 2**-66)):
        assert (pi_ / Fraction(step)).denominator == 1 and 0 < pi_ < top
    with mpmath.workprec(300):
        rest = mpmath.pi / 2 - sum(mpmath.mpf(float(x)) for x in p[:3])
        assert float(rest) == float(p[3])  # mpf -> float rounds to nearest
        assert abs(rest - mpmath.mpf(float(p[3]))) < mpmath.mpf(2) ** -159


def test_fast_sincos_reduction_premise():
    """|x - k pi/2| >= 2^-61 for every double x with 1 <= |k| <= 2^19 (the proof's premise). In the
    binade [2^e, 2^(e+1)), x = m 2^(e-52) and |x - k pi/2| = 2^(e-52) |m - k beta|, beta = pi/2
    2^(52-e); the least |k beta - m| over 1 <= k <= K is at a convergent of beta (best
    approximations), so the continued fraction of beta gives the minimum (m unrestricted: a
    lower bound)."""
    with mpmath.workprec(400):
        least = mpmath.inf
        for e in range(-1, 20):
            beta = mpmath.pi / 2 * mpmath.mpf(2) ** (52 - e)
            kmax = int(mpmath.ceil(mpmath.mpf(2) ** (e + 1) / (mpmath.pi / 2))) + 1
            h, x = (0, 1), beta  # denominators q_{n-2}, q_{n-1}
            while True:
                a = int(mpmath.floor(x))
                h = (h[1], a * h[1] + h[0])
                if h[1] > kmax:
                    break
                q = h[1]
                least = min(least, abs(q * beta - mpmath.nint(q * beta)) * mpmath.mpf(2) ** (e - 52))
                x = 1 / (x - a)
        assert least >= mpmath.mpf(2) ** -61, mpmath.log(least, 2)


def test_reduction_at_hard_points():
    """Where reduction cancels most: exp at k ln 2, sin/cos at k pi/2 for large k; the enclosure
    must contain the truth and stay within a few ulps (a wrong constant tail would show here)."""
    ks = np.array([1, 3, 7, 100, 1000, 1023, -1000, -1074])
    xs = ks * math.log(2)
    for impl, ulps in (("reference_exp", 4), ("exp", 16)):  # the fast exp widens by 8 u each side
        lo, hi = iv.interval_apply(impl, xs, xs)
        for x, a, b in zip(xs, lo, hi):
            t = mpmath.exp(mpmath.mpf(x))
            assert mpmath.mpf(a) <= t <= mpmath.mpf(b)
            if t > 2.3e-308:
                assert (b - a) <= ulps * math.ulp(float(t)), (impl, x)
    ks = np.array([1, 2, 3, 4, 7, 100, 12345, 2**18, 2**19 - 1, -(2**19) + 3], dtype=float)
    xs = ks * (math.pi / 2)
    for fn in ("sin", "cos"):
        lo, hi = iv.apply(fn, xs, xs)
        for x, a, b in zip(xs, lo, hi):
            t = MP_FUNCS[fn](mpmath.mpf(x))
            assert mpmath.mpf(a) <= t <= mpmath.mpf(b), (fn, x)
            assert (b - a) <= 16 * math.ulp(float(t)), (fn, x, a, b)


# --------------------------------------------------------------------------------------------
# edge cases


def test_zero_width_and_exact_results():
    assert (iv.Interval(1.5) + iv.Interval(2.25)).width == 0
    assert tuple(iv.Interval(3.0) * 0.5) == (1.5, 1.5)
    assert tuple(iv.sqrt(iv.Interval(9.0))) == (3.0, 3.0)
    assert tuple(iv.Interval(3.0) ** 5) == (243.0, 243.0)
    for fn, x, y in [("exp", 0.0, 1.0), ("log", 1.0, 0.0), ("sin", 0.0, 0.0), ("cos", 0.0, 1.0),
                     ("tanh", 0.0, 0.0), ("sigmoid", 0.0, 0.5)]:
        assert tuple(getattr(iv, fn)(iv.Interval(x))) == (y, y), fn
    third = iv.Interval(1.0) / 3.0
    assert third.lo < third.hi == np.nextafter(third.lo, 1.0)


def test_huge_arguments():
    assert tuple(iv.exp(iv.Interval(1e300))) == (MAXD, math.inf)
    assert tuple(iv.exp(iv.Interval(-1e300))) == (0.0, TINY)
    assert tuple(iv.sin(iv.Interval(1e300))) == (-1.0, 1.0)
    assert tuple(iv.cos(iv.Interval(-1e300))) == (-1.0, 1.0)
    t = iv.tanh(iv.Interval(1e300))
    assert t.hi == 1.0 and t.lo == np.nextafter(1.0, 0.0)
    sg = iv.sigmoid(iv.Interval(-1e300))  # e^x / (1 + e^x) with e^x in [0, TINY]
    assert sg.lo == 0.0 and 0 < sg.hi <= 2 * TINY
    s = iv.sigmoid(iv.Interval(1e300))  # 1 / (1 + [0, TINY]): within 2 ulps below 1
    assert s.hi == 1.0 and 1.0 - s.lo <= 2.3e-16
    big = iv.Interval(1e300) * iv.Interval(1e300)
    assert (big.lo, big.hi) == (MAXD, math.inf)
    lg = iv.log(iv.Interval(MAXD))
    assert lg.lo <= mpmath.log(MAXD) <= lg.hi and lg.width <= 2 * math.ulp(709.78)


def test_tiny_and_subnormal_arguments():
    x = 1e-310
    assert iv.exp(iv.Interval(x)).contains(1.0)
    assert iv.sin(iv.Interval(x)).contains(x) and iv.tanh(iv.Interval(x)).contains(x)
    assert iv.sigmoid(iv.Interval(-x)).contains(0.5)
    lg = iv.log(iv.Interval(TINY))
    assert lg.lo <= mpmath.log(mpmath.mpf(TINY)) <= lg.hi and lg.width <= 2 * math.ulp(744.4)
    assert tuple(iv.sqrt(iv.Interval(TINY))) == (2.0**-537, 2.0**-537)
    # regressions: underflowing FMA residuals once made these look exact
    q = iv.Interval(TINY) / iv.Interval(3 * TINY)
    assert Fraction(q.lo) < Fraction(1, 3) < Fraction(q.hi)
    r = iv.sqrt(iv.Interval(3 * TINY))
    assert Fraction(r.lo) ** 2 < Fraction(3 * TINY) < Fraction(r.hi) ** 2
    p = iv.Interval(2.0**-600) * iv.Interval(1.5 * 2.0**-500)
    assert (p.lo, p.hi) == (0.0, TINY)


def test_infinite_endpoints():
    inf = math.inf
    assert tuple(iv.exp(iv.Interval(-inf, 0.0))) == (0.0, 1.0)
    assert tuple(iv.exp(iv.Interval(0.0, inf))) == (1.0, inf)
    assert tuple(iv.log(iv.Interval(1.0, inf))) == (0.0, inf)
    assert tuple(iv.tanh(iv.Interval(-inf, inf))) == (-1.0, 1.0)
    assert tuple(iv.sigmoid(iv.Interval(-inf, inf))) == (0.0, 1.0)
    assert tuple(iv.sin(iv.Interval(0.0, inf))) == (-1.0, 1.0)
    assert tuple(iv.sqrt(iv.Interval(4.0, inf))) == (2.0, inf)
    assert tuple(iv.Interval(1.0, 2.0) * iv.Interval(0.0, inf)) == (0.0, inf)
    assert tuple(iv.Interval(0.0) * iv.Interval(-inf, inf)) == (0.0, 0.0)
    assert tuple(iv.Interval(1.0, inf) / iv.Interval(1.0, inf)) == (0.0, inf)
    assert tuple(iv.Interval(-inf, inf) - iv.Interval(-inf, inf)) == (-inf, inf)
    for bad in [(inf, inf), (-inf, -inf)]:
        with pytest.raises(iv.DomainError, match="no real number"):
            iv.Interval(*bad)
    with pytest.raises(iv.DomainError):
        iv.Interval(inf)


def test_domain_rules():
    with pytest.raises(iv.DomainError, match="sqrt of a negative interval"):
        iv.sqrt(iv.Interval(-2.0, -1.0))
    with pytest.raises(iv.DomainError, match="log of a non-positive interval"):
        iv.log(iv.Interval(-2.0, 0.0))
    with pytest.raises(ValueError):  # DomainError is a ValueError
        iv.log(iv.Interval(0.0))
    assert tuple(iv.sqrt(iv.Interval(-1.0, 4.0))) == (0.0, 2.0)  # clipped to the domain
    assert tuple(iv.sqrt(iv.Interval(-1.0, 0.0))) == (0.0, 0.0)
    lg = iv.log(iv.Interval(-1.0, math.e))
    assert lg.lo == -math.inf and lg.hi >= 1.0
    lo, hi = iv.apply("sqrt", [-1.0, 4.0], [9.0, 4.0])
    assert lo.tolist() == [0.0, 2.0] and hi.tolist() == [3.0, 2.0]


def test_division_by_interval_containing_zero():
    for d in [(-1.0, 1.0), (0.0, 1.0), (-1.0, 0.0), (0.0, 0.0)]:
        q = iv.Interval(1.0, 2.0) / iv.Interval(*d)
        assert (q.lo, q.hi) == (-math.inf, math.inf)
    assert tuple(iv.Interval(-1.0, 2.0) ** -2) == (-math.inf, math.inf)


def test_invalid_input_is_a_clear_error():
    with pytest.raises(iv.DomainError, match="NaN"):
        iv.Interval(math.nan)
    with pytest.raises(iv.DomainError, match="NaN"):
        iv.Interval(0.0, math.nan)
    with pytest.raises(iv.DomainError, match="lo > hi"):
        iv.Interval(2.0, 1.0)
    with pytest.raises(iv.DomainError, match="NaN"):
        iv.apply("exp", [0.0, math.nan], [1.0, 1.0])
    with pytest.raises(ValueError, match="unknown interval function 'cosh'"):
        iv.apply("cosh", [0.0], [1.0])
    with pytest.raises(ValueError):
        iv.apply("exp", [0.0, 1.0, 2.0], [1.0, 2.0])  # shapes do not broadcast


def test_apply_keeps_shape():
    lo = np.zeros((2, 3))
    out_lo, out_hi = iv.apply("exp", lo, 1.0)
    assert out_lo.shape == (2, 3) and out_hi.shape == (2, 3)
    assert np.all(out_lo == 1.0) and np.all(out_hi > math.e - 1e-15)


# --------------------------------------------------------------------------------------------
# tightness (widths in ulps; timings live in benchmarks/bench_interval.py)


def _ulps_of_truth(fn: str, xs: np.ndarray, impl: str | None = None) -> np.ndarray:
    lo, hi = iv.interval_apply(impl or fn, xs, xs)
    out = []
    for x, a, b in zip(xs.tolist(), lo.tolist(), hi.tolist()):
        t = float(MP_FUNCS[fn](mpmath.mpf(x)))
        out.append((b - a) / math.ulp(t))
    return np.array(out)


@pytest.mark.parametrize("fn", list(MP_FUNCS))
def test_thin_enclosures_are_a_few_ulps(fn):
    """The series enclosures (log and reference_*) are 1-2 ulps wide; the fast exp, tanh, sigmoid
    widen by a fixed 8-16 u relative, sin and cos by 3 ulps each side (elementary_fast.cpp)."""
    rng = np.random.default_rng(SEED + 1)
    xs = rng.uniform(0.01, 100, 400) if fn == "log" else rng.uniform(-20, 20, 400)
    impls = [(fn, 4, 32)] if fn not in FAST else [(f"reference_{fn}", 4, 32), (fn, 16, 64)]
    for impl, median, most in impls:
        w = _ulps_of_truth(fn, xs, impl)
        assert np.median(w) <= median, f"{impl}: median width {np.median(w)} ulps"
        assert np.max(w) <= most, f"{impl}: max width {np.max(w)} ulps"
