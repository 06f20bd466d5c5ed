#!/usr/bin/env python3
"""Reference data for squall's counter RNG and normal transforms (src/sampling/rng.rs).

Writes tests/data/rng_reference.json:
  * philox4x32_10: known-answer blocks of Philox-4x32-10 from randomgen.Philox(number=4,
    width=32), an implementation independent of squall's. The first three are Random123's
    published kat_vectors (counter 0 / key 0, all ones, and the pi digits); randomgen
    increments the 128-bit counter *before* each block, so a generator built with counter c
    yields block(c + 1, key), and the JSON stores the counter actually encrypted.
  * draws: for several (seed, stream, index), the block squall's mapping encrypts (key =
    [seed_lo, seed_hi], counter = [index_lo, index_hi, stream_lo, stream_hi], computed here
    from the documented mapping and encrypted by randomgen) and the values the documented
    word maps give: uniform ((w0 >> 5) 2^26 + (w1 >> 6)) 2^-53 and uniform_f32
    (w0 >> 8) 2^-24 (exact rationals), normal and normal_first (scipy ndtri of the exact
    tail probability of words (2, 3) and (0, 1), sign restored) and normal_f32_exact (ndtri
    of the 24-bit truncated tail probability the f32 path feeds its inverse CDF).
  * ndtri: scipy.special.ndtri(p) (inverse standard normal CDF) on a grid that covers both
    AS241 region boundaries (|p - 0.5| = 0.425, r = 5) and the far tails.
  * ndtr: scipy.special.ndtr(x) (standard normal CDF), including the deep lower tail.
  * truncnorm_ppf: rows [a, b, u, scipy.stats.truncnorm.ppf(u, a, b)] for the standard normal
    truncated to [a, b].

Every float is written as its Python repr string (see floats_as_strings); integers, such as
the Philox words, seeds, streams and indices, are plain JSON integers.

Usage (from the crate root): python3 tests/data/gen_rng.py
"""

import json
import os

import numpy as np
import randomgen
import scipy
from randomgen import Philox
from scipy import special, stats

HERE = os.path.dirname(os.path.abspath(__file__))
MASK32 = (1 << 32) - 1
MASK64 = (1 << 64) - 1


def floats_as_strings(obj):
    """Writes every float as its shortest round-trip repr string ("0.1", "inf", "5e-324").

    serde_json's default float parser is only "best effort" (it can be an ulp off, and turns
    0.9999999999999999 into 1.0), while Rust's str::parse::<f64> is correctly rounded, so the
    Rust tests parse these strings themselves. Integers stay JSON integers (exact in serde_json).
    """
    if isinstance(obj, dict):
        return {k: floats_as_strings(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [floats_as_strings(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return repr(float(obj))
    return obj


def philox_block(counter, key):
    """Philox-4x32-10 of the 128-bit `counter` under the 64-bit `key` (little-endian words)."""
    bg = Philox(counter=(counter - 1) % (1 << 128), key=key, number=4, width=32)
    return [int(x) for x in bg.random_raw(4)]


def words(value, n):
    return [(value >> (32 * i)) & MASK32 for i in range(n)]


def join(ws):
    return sum(w << (32 * i) for i, w in enumerate(ws))


def tail(hi, lo):
    """(upper, 2m + 1) for the word pair: u = ((hi >> 5) 2^26 + (lo >> 6) + 1/2) 2^-53 and
    min(u, 1 - u) = (2m + 1) 2^-54, upper when u > 1/2."""
    k = ((hi >> 5) << 26) | (lo >> 6)
    upper = k >= 1 << 52
    m = (1 << 53) - 1 - k if upper else k
    return upper, 2 * m + 1


def signed_ndtri(upper, t):
    z = float(special.ndtri(t))
    return -z if upper else z


def normal_f64(hi, lo):
    upper, n = tail(hi, lo)
    # n < 2^53, so n / 2^54 is exact in a double.
    return signed_ndtri(upper, n / 2.0**54)


def normal_f32_exact(hi, lo):
    """The exact normal quantile of the tail probability the f32 path feeds its inverse CDF:
    2m + 1 truncated to its 24 leading bits (round toward zero)."""
    upper, n = tail(hi, lo)
    drop = max(n.bit_length() - 24, 0)
    return signed_ndtri(upper, ((n >> drop) << drop) / 2.0**54)


def draw(seed, stream, index):
    key = words(seed, 2)
    counter = words(index, 2) + words(stream, 2)
    w = philox_block(join(counter), join(key))
    return {
        "seed": seed,
        "stream": stream,
        "index": index,
        "block": w,
        # Both numerators are below 2^53 and the divisors powers of two: exact.
        "uniform": (((w[0] >> 5) << 26) | (w[1] >> 6)) / 2.0**53,
        "uniform_f32": (w[0] >> 8) / 2.0**24,
        "normal": normal_f64(w[2], w[3]),
        "normal_first": normal_f64(w[0], w[1]),
        "normal_f32_exact": normal_f32_exact(w[2], w[3]),
    }


def main():
    # Random123 kat_vectors (counter words 0..3, key words 0..1), then a few more blocks.
    cases = [
        (0, 0),
        ((1 << 128) - 1, (1 << 64) - 1),
        (join([0x243F6A88, 0x85A308D3, 0x13198A2E, 0x03707344]), join([0xA4093822, 0x299F31D0])),
        (12345, 42 | (7 << 32)),
        ((3 << 96) | (1 << 64) | 99, 0xDEADBEEF),
        (join([0xFFFFFFFF, 0, 0xFFFFFFFF, 0]), join([0, 0xFFFFFFFF])),
        (join([1, 2, 3, 4]), join([5, 6])),
    ]
    philox = [
        {"counter": words(c, 4), "key": words(k, 2), "output": philox_block(c, k)}
        for c, k in cases
    ]

    draws = []
    for seed in [0, 1, 2024, 0x0123456789ABCDEF, MASK64]:
        for stream in [0, 3, (1 << 62) + 1, (1 << 63) + 2, MASK64]:
            for index in [0, 1, 7, (1 << 32) + 5, MASK64]:
                draws.append(draw(seed, stream, index))

    ps = [1e-300, 1e-100, 1e-50, 1e-20, 1e-15, 1e-10, 1e-8, 1e-6, 1e-5, 1e-4, 1e-3,
          0.001349898031630093, 0.01, 0.02, 0.02425, 0.05, 0.074, 0.075, 0.076, 0.1, 0.2,
          0.25, 0.3, 0.4, 0.45, 0.49, 0.499999, 0.5, 0.500001, 0.51, 0.6, 0.7, 0.75, 0.8, 0.9,
          0.924, 0.925, 0.926, 0.95, 0.975, 0.99, 0.999, 0.9999, 1 - 1e-6, 1 - 1e-8,
          1 - 1e-10, 1 - 1e-12, 1 - 1e-15, 2.0**-53, 1 - 2.0**-53, 2.0**-1074,
          # exp(-25) is where AS241 switches from its middle to its tail rational.
          float(np.exp(-25.0)) * 0.999, float(np.exp(-25.0)) * 1.001]
    ps = sorted(set(ps))
    ndtri = [[p, float(special.ndtri(p))] for p in ps]

    xs = [-38.0, -37.5, -30.0, -20.0, -10.0, -8.0, -6.0, -5.0, -4.0, -3.0, -2.5, -2.0, -1.5,
          -1.0, -0.67, -0.663, -0.5, -0.1, -1e-8, 0.0, 1e-8, 0.1, 0.5, 0.663, 0.67, 1.0, 1.5,
          2.0, 3.0, 5.0, 5.657, 5.66, 8.0, 9.0, 10.0]
    ndtr = [[x, float(special.ndtr(x))] for x in xs]

    # Truncated standard normal quantiles, (a, b) in standard units: both-sided, upper-tail only
    # (exercises the reflection), lower-tail only, one-sided and deep-tail intervals.
    truncnorm = []
    for a, b in [(-1.0, 1.0), (-2.0, 0.5), (1.5, 3.0), (-6.0, -4.0), (0.0, float("inf")),
                 (float("-inf"), -3.0), (5.0, 9.0), (-0.1, 0.1), (-8.0, 8.0)]:
        for u in [0.0, 1e-9, 0.01, 0.2, 0.5, 0.8, 0.99, 1 - 1e-9]:
            truncnorm.append([a, b, u, float(stats.truncnorm.ppf(u, a, b))])

    data = {
        "generator": "randomgen %s, numpy %s, scipy %s"
        % (randomgen.__version__, np.__version__, scipy.__version__),
        "philox4x32_10": philox,
        "draws": draws,
        "ndtri": ndtri,
        "ndtr": ndtr,
        "truncnorm_ppf": truncnorm,
    }
    path = os.path.join(HERE, "rng_reference.json")
    with open(path, "w") as f:
        json.dump(floats_as_strings(data), f, indent=1)
        f.write("\n")
    print("wrote", path)


if __name__ == "__main__":
    main()
