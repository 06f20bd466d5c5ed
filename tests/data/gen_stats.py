#!/usr/bin/env python3
"""Reference data for squall's stats module (src/stats/).

Writes tests/data/stats_reference.json. Everything is computed with numpy / scipy from fixed
inputs (a seeded numpy Generator for the random data sets), so rerunning the script with the
same library versions reproduces the file byte for byte.

  * clopper_pearson: two-sided exact intervals from scipy.stats.beta.ppf
        lo = beta.ppf(alpha/2, k, n-k+1)   (0 when k = 0)
        hi = beta.ppf(1-alpha/2, k+1, n-k) (1 when k = n)
    plus the one-sided upper bound beta.ppf(confidence, k+1, n-k) (1 when k = n).
    Each also has an "_exact" twin computed with mpmath at 50 digits (integer shapes make
    I_x(a, b) a finite binomial sum), because scipy's own values are only good to about
    1e-12 relative at n = 1e5 (e.g. k=2, n=100000, c=0.9: scipy's hi is 8e-13 off). The
    Rust tests hold squall to the exact values tightly and to scipy's loosely.
  * betainc / betaincinv: scipy.special.betainc(a, b, x) and betaincinv(a, b, p), with
    mpmath "_exact" twins as above.
  * samples_needed: math.ceil(log(1-c) / log(1-p)).
  * quantiles: numpy.quantile(finite values, p) with the default method="linear" (type 7).
  * moments: numpy mean / std(ddof=1) / min / max of the finite values.
  * summaries: the same plus argmax / argmin (first occurrence) over the original indices.
  * spearman: scipy.stats.spearmanr on the pairs left after dropping non-finite ones.

Every float, finite or not, is written as its Python repr string ("0.1", "nan", "-inf"); see
floats_as_strings. Integers (counts, indices, k and n) are plain JSON integers.

Usage (from the crate root): python3 tests/data/gen_stats.py
"""

import json
import math
import os

import mpmath
import numpy as np
import scipy
from mpmath import mp, mpf
from scipy import special, stats

mp.dps = 50

HERE = os.path.dirname(os.path.abspath(__file__))


def floats_as_strings(obj):
    """Writes every float as its shortest round-trip repr string ("0.1", "nan", "-inf").

    JSON has no NaN or infinity, and serde_json's default float parser is only "best effort"
    (it can be an ulp off), while Rust's str::parse::<f64> is correctly rounded; the Rust
    tests parse these strings themselves. Integers stay JSON integers.
    """
    if isinstance(obj, dict):
        return {k: floats_as_strings(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [floats_as_strings(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return repr(float(obj))
    return obj


def enc_list(xs):
    return [float(x) for x in xs]


def finite(xs):
    a = np.asarray(xs, dtype=float)
    return a[np.isfinite(a)]


def mp_ibeta(x, a, b):
    """I_x(a, b) at mpmath precision: a binomial tail sum for integer shapes, else mpmath."""
    x = mpf(x)
    if x <= 0:
        return mpf(0)
    if x >= 1:
        return mpf(1)
    if float(a).is_integer() and float(b).is_integer():
        a, b = int(a), int(b)
        n = a + b - 1
        y = 1 - x
        # I_x(a, b) = P(Binomial(n, x) >= a); sum whichever tail has fewer terms.
        if a <= b:
            lo_j, hi_j, complement = 0, a - 1, True
        else:
            lo_j, hi_j, complement = a, n, False
        term = mp.binomial(n, lo_j) * x**lo_j * y**(n - lo_j)
        total = mpf(0)
        for j in range(lo_j, hi_j + 1):
            total += term
            term *= mpf(n - j) / (j + 1) * x / y
        return 1 - total if complement else total
    return mp.betainc(a, b, 0, x, regularized=True)


def mp_ibeta_inv(target, a, b, start, upper=False):
    """x with I_x(a, b) = target (or 1 - I_x = target when upper), by Newton from `start`."""
    target = mpf(target)
    ln_beta = mp.log(mp.beta(a, b))
    x = mpf(start)
    for _ in range(100):
        f = mp_ibeta(x, a, b)
        g = (1 - f - target) if upper else (f - target)
        density = mp.exp((a - 1) * mp.log(x) + (b - 1) * mp.log(1 - x) - ln_beta)
        step = (-g if upper else g) / density
        x -= step
        if abs(step) < mpf(10) ** (-30) * abs(x):
            return float(x)
    raise RuntimeError("mp_ibeta_inv did not converge for a=%s b=%s" % (a, b))


def clopper_pearson_cases():
    ks_ns = [(0, 1), (1, 1), (0, 2), (1, 2), (2, 2), (0, 10), (1, 10), (5, 10), (9, 10),
             (10, 10), (0, 100), (3, 100), (50, 100), (99, 100), (100, 100), (0, 1000),
             (7, 1000), (0, 10000), (1, 10000), (17, 10000), (5000, 10000), (9999, 10000),
             (10000, 10000), (2, 100000)]
    out = []
    for conf in [0.5, 0.9, 0.95, 0.99, 0.999]:
        alpha = 1.0 - conf
        for k, n in ks_ns:
            lo = 0.0 if k == 0 else float(stats.beta.ppf(alpha / 2, k, n - k + 1))
            hi = 1.0 if k == n else float(stats.beta.ppf(1 - alpha / 2, k + 1, n - k))
            upper = 1.0 if k == n else float(stats.beta.ppf(conf, k + 1, n - k))
            # Same float targets as the Rust code: alpha / 2 as a lower-tail probability for
            # lo, and as an upper-tail probability for hi.
            lo_x = 0.0 if k == 0 else mp_ibeta_inv(alpha / 2, k, n - k + 1, lo)
            hi_x = 1.0 if k == n else mp_ibeta_inv(alpha / 2, k + 1, n - k, hi, upper=True)
            up_x = 1.0 if k == n else mp_ibeta_inv(alpha, k + 1, n - k, upper, upper=True)
            out.append({"k": k, "n": n, "confidence": conf, "lo": lo, "hi": hi,
                        "upper": upper, "lo_exact": lo_x, "hi_exact": hi_x,
                        "upper_exact": up_x})
    return out


def betainc_cases():
    abx = [(1, 1, 0.3), (0.5, 0.5, 0.2), (0.5, 2.5, 0.9), (2, 3, 0.4), (5, 1, 0.7),
           (1, 5, 0.7), (10, 10, 0.5), (10, 10, 0.3), (30, 70, 0.25), (30, 70, 0.35),
           (100, 900, 0.1), (1, 10000, 1e-4), (18, 9983, 1.7e-3), (5000, 5001, 0.5),
           (5000, 5001, 0.49), (9999, 2, 0.9995), (0.1, 0.1, 0.999), (3.5, 1.5, 1e-3),
           (2, 2, 1e-12), (20000, 3, 0.99985)]
    out = []
    for a, b, x in abx:
        out.append({"a": a, "b": b, "x": x, "value": float(special.betainc(a, b, x)),
                    "value_exact": float(mp_ibeta(x, a, b))})
    inv = []
    for a, b, p in [(1, 1, 0.3), (2, 3, 0.05), (2, 3, 0.95), (0.5, 0.5, 0.5), (50, 50, 0.025),
                    (1, 10000, 0.975), (10000, 1, 0.025), (3, 9998, 1e-6), (0.3, 4, 0.6),
                    (7, 994, 0.999999)]:
        x = float(special.betaincinv(a, b, p))
        inv.append({"a": a, "b": b, "p": p, "x": x,
                    "x_exact": mp_ibeta_inv(p, a, b, x)})
    return out, inv


def samples_needed_cases():
    out = []
    for p in [0.5, 0.1, 0.05, 0.01, 1e-3, 1e-4, 1e-6]:
        for c in [0.5, 0.9, 0.95, 0.99, 0.999]:
            out.append({"p": p, "confidence": c,
                        "n": math.ceil(math.log(1 - c) / math.log(1 - p))})
    return out


def datasets():
    rng = np.random.default_rng(20240611)
    sets = {
        "single": [3.25],
        "two": [-1.0, 4.0],
        "five_unsorted": [5.0, 1.0, 4.0, 2.0, 3.0],
        "ties": [1.0, 2.0, 2.0, 2.0, 3.0, 7.0, 7.0, 9.5],
        "with_nonfinite": [float("nan"), 2.5, float("inf"), -1.0, 7.0, float("-inf"), 0.5,
                           float("nan"), 7.0],
        "normal_100": rng.normal(10.0, 3.0, 100).tolist(),
        "lognormal_1001": rng.lognormal(0.0, 1.0, 1001).tolist(),
        # A large offset with a small spread defeats the one-pass sum-of-squares formula.
        "offset_1e9": (1e9 + rng.normal(0.0, 1e-3, 500)).tolist(),
        "negative_zero": [-0.0, 0.0, -0.0, 1.0, -1.0],
        "all_nan": [float("nan"), float("nan")],
        "empty": [],
    }
    return sets


PS = [0.0, 0.01, 0.05, 0.1, 0.25, 0.3, 0.5, 0.7, 0.75, 0.9, 0.95, 0.99, 1.0]


def quantile_cases(sets):
    out = []
    for name, xs in sets.items():
        f = finite(xs)
        if f.size == 0:
            continue
        out.append({"name": name, "values": enc_list(xs), "ps": PS,
                    "quantiles": [float(np.quantile(f, p)) for p in PS]})
    return out


def moment_cases(sets):
    out = []
    for name, xs in sets.items():
        f = finite(xs)
        rec = {"name": name, "values": enc_list(xs), "count": int(f.size),
               "skipped": len(xs) - int(f.size)}
        if f.size >= 1:
            rec.update(mean=float(np.mean(f)), min=float(np.min(f)), max=float(np.max(f)))
        if f.size >= 2:
            rec["std"] = float(np.std(f, ddof=1))
        out.append(rec)
    return out


def summary_cases(sets):
    out = []
    for name, xs in sets.items():
        a = np.asarray(xs, dtype=float)
        f = finite(xs)
        if f.size == 0:
            continue
        masked_max = np.where(np.isfinite(a), a, -np.inf)
        masked_min = np.where(np.isfinite(a), a, np.inf)
        rec = {"name": name, "values": enc_list(xs),
               "p05": float(np.quantile(f, 0.05)), "p50": float(np.quantile(f, 0.5)),
               "p95": float(np.quantile(f, 0.95)), "p99": float(np.quantile(f, 0.99)),
               # np.argmax / argmin return the first occurrence, so ties go to the lowest
               # index. Non-finite entries are masked to the opposite extreme; any finite value
               # beats them, and the assert below confirms a finite entry won.
               "argmax": int(np.argmax(masked_max)),
               "argmin": int(np.argmin(masked_min))}
        assert np.isfinite(a[rec["argmax"]]) and np.isfinite(a[rec["argmin"]])
        out.append(rec)
    return out


def spearman_cases():
    rng = np.random.default_rng(7)
    x50 = rng.normal(size=50)
    y50 = 0.6 * x50 + 0.8 * rng.normal(size=50)
    cases = {
        "perfect": ([1, 2, 3, 4, 5], [2, 4, 6, 8, 10]),
        "perfect_negative": ([1, 2, 3, 4, 5], [5, 3, 2, 1, -7]),
        "ties_both": ([1, 2, 2, 3, 4, 4, 4, 5], [1, 3, 2, 2, 5, 4, 4, 6]),
        "ties_heavy": ([0, 0, 0, 1, 1, 2], [1, 0, 1, 0, 1, 1]),
        "with_nonfinite": ([1.0, float("nan"), 3.0, 4.0, float("inf"), 6.0, 7.0],
                           [2.0, 1.0, 1.0, float("-inf"), 5.0, 3.0, 9.0]),
        "noisy_50": (x50.tolist(), y50.tolist()),
        "signed_zeros": ([-0.0, 0.0, 1.0, 2.0], [3.0, 1.0, 2.0, 5.0]),
    }
    out = []
    for name, (x, y) in cases.items():
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        keep = np.isfinite(x) & np.isfinite(y)
        rho = stats.spearmanr(x[keep], y[keep]).statistic
        out.append({"name": name, "x": enc_list(x), "y": enc_list(y),
                    "rho": float(rho)})
    return out


def main():
    sets = datasets()
    betainc, betaincinv = betainc_cases()
    data = {
        "generator": "numpy %s, scipy %s, mpmath %s" % (np.__version__, scipy.__version__,
                                                          mpmath.__version__),
        "clopper_pearson": clopper_pearson_cases(),
        "betainc": betainc,
        "betaincinv": betaincinv,
        "samples_needed": samples_needed_cases(),
        "quantiles": quantile_cases(sets),
        "moments": moment_cases(sets),
        "summaries": summary_cases(sets),
        "spearman": spearman_cases(),
    }
    worst = max(abs(c[key] - c[key + "_exact"]) / max(abs(c[key + "_exact"]), 1e-300)
                for c in data["clopper_pearson"] for key in ("lo", "hi", "upper"))
    print("largest relative gap between scipy and exact Clopper-Pearson bounds: %.2e" % worst)
    path = os.path.join(HERE, "stats_reference.json")
    with open(path, "w") as f:
        json.dump(floats_as_strings(data), f, indent=1)
        f.write("\n")
    print("wrote", path)


if __name__ == "__main__":
    main()
