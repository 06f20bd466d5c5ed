#!/usr/bin/env python3
"""Reference data for squall's counter RNG and normal transforms (src/sampling/rng.rs).

Writes tests/data/rng_reference.json:
  * philox4x64_10: known-answer blocks from numpy.random.Philox (Philox-4x64-10). numpy
    increments the 256-bit counter *before* each block, so a generator built with counter
    c yields block(c + 1, key); the JSON stores the counter actually encrypted.
  * ndtri: scipy.special.ndtri(p) (inverse standard normal CDF) on a grid that covers both
    AS241 region boundaries (|p - 0.5| = 0.425, r = 5) and the far tails.
  * ndtr: scipy.special.ndtr(x) (standard normal CDF), including the deep lower tail.
  * truncnorm_ppf: rows [a, b, u, scipy.stats.truncnorm.ppf(u, a, b)] for the standard normal
    truncated to [a, b].

Every float is written as its Python repr string (see floats_as_strings); integers, such as
the Philox words, are plain JSON integers.

Usage (from the crate root): python3 tests/data/gen_rng.py
"""

import json
import os

import numpy as np
import scipy
from scipy import special, stats

HERE = os.path.dirname(os.path.abspath(__file__))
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
    """Philox-4x64-10 of the 256-bit `counter` under the 128-bit `key` (little-endian words)."""
    bg = np.random.Philox(key=key, counter=(counter - 1) % (1 << 256))
    return [int(x) for x in bg.random_raw(4)]


def words(value, n):
    return [(value >> (64 * i)) & MASK64 for i in range(n)]


def main():
    cases = [
        (0, 0),
        ((1 << 256) - 1, (1 << 128) - 1),
        (0x243F6A8885A308D313198A2E03707344A4093822299F31D0082EFA98EC4E6C89,
         0x452821E638D01377BE5466CF34E90C6C),
        (12345, 42 | (7 << 64)),
        ((3 << 64) | 99, 0xDEADBEEF),
    ]
    philox = [
        {"counter": words(c, 4), "key": words(k, 2), "output": philox_block(c, k)}
        for c, k in cases
    ]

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
        "generator": "numpy %s, scipy %s" % (np.__version__, scipy.__version__),
        "philox4x64_10": philox,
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
