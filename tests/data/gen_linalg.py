#!/usr/bin/env python3
"""Generate `linalg_reference.json`: scipy reference results for `squall::linalg`.

Run from anywhere:  python3 tests/data/gen_linalg.py
Requires numpy + scipy (written against numpy 2.4 / scipy 1.17). The numpy seed is fixed, so the
output is reproducible on the same numpy/scipy versions.

Each entry holds a continuous system (A, B), weights (Q, R) and a sample time dt, plus:
  expm_a_dt  scipy.linalg.expm(A*dt)
  ad, bd     scipy.signal.cont2discrete((A, B, I, 0), dt, 'zoh')
  dare       scipy.linalg.solve_discrete_are(ad, bd, Q, R)
  care       scipy.linalg.solve_continuous_are(A, B, Q, R)
  dlyap      scipy.linalg.solve_discrete_lyapunov(ad, Q), only where ad is Schur-stable
  eig_ad     numpy.linalg.eigvals(ad) as [re, im] pairs;  rho_ad: its spectral radius
  eig_a      numpy.linalg.eigvals(A);  rho_a: its spectral radius
Matrices are row-major nested lists. Every scipy answer is checked here for a small residual
before being written (relative residual < 1e-10), so that a failing Rust test points at the Rust code, not the reference.
"""
import json
import os

import numpy as np
import scipy.linalg as sl
from scipy.signal import cont2discrete

rng = np.random.default_rng(20240611)


def similarity(n, strength):
    """Random well-conditioned non-orthogonal similarity (makes A non-normal)."""
    return np.eye(n) + strength * rng.standard_normal((n, n)) / np.sqrt(n)


def lightly_damped(n, zeta, wmin, wmax, strength=0.3):
    """Block-diagonal lightly damped oscillators (+ one real pole if n is odd), mixed by T."""
    blocks = []
    for _ in range(n // 2):
        w = rng.uniform(wmin, wmax)
        z = zeta * rng.uniform(0.5, 1.5)
        blocks.append(np.array([[0.0, 1.0], [-w * w, -2.0 * z * w]]))
    if n % 2:
        blocks.append(np.array([[-rng.uniform(0.1, 1.0)]]))
    a0 = sl.block_diag(*blocks)
    t = similarity(n, strength)
    return t @ a0 @ np.linalg.inv(t)


def random_a(n, shift):
    return rng.standard_normal((n, n)) / np.sqrt(n) + shift * np.eye(n)


def weights(n, m, rank=None):
    if rank is None:
        q = np.diag(rng.uniform(0.1, 10.0, n))
    else:
        c = rng.standard_normal((rank, n))
        q = c.T @ c
    r = np.diag(rng.uniform(0.5, 2.0, m))
    if m > 1:
        # Non-diagonal SPD R exercises the general (R + B'XB) solve.
        l = np.eye(m) + 0.2 * np.tril(rng.standard_normal((m, m)), -1)
        r = l @ r @ l.T
    return q, r


def systems():
    out = []

    def add(name, a, b, q, r, dt):
        out.append((name, np.asarray(a, float), np.asarray(b, float), q, r, dt))

    add("scalar_stable", [[-0.7]], [[1.3]], np.array([[2.0]]), np.array([[0.5]]), 0.05)
    add("scalar_unstable", [[0.4]], [[0.8]], np.array([[1.0]]), np.array([[3.0]]), 0.1)
    add("double_integrator", [[0, 1], [0, 0]], [[0], [1]], np.eye(2), np.array([[1.0]]), 0.02)
    # Longitudinal short period + phugoid (lightly damped) with a first-order elevator actuator.
    a_long = np.array([
        [-0.0145, 0.0420, 0.0, -9.81 * 0.05, 0.0],
        [-0.111, -0.921, 14.2, 0.0, -0.35],
        [0.0126, -0.0742, -1.23, 0.0, -2.7],
        [0.0, 0.0, 1.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.0, -20.0],
    ])
    add("aircraft_longitudinal", a_long, [[0], [0], [0], [0], [20.0]],
        np.diag([0.01, 0.1, 1.0, 2.0, 0.01]), np.array([[0.1]]), 0.01)
    # Lateral-directional: lightly damped dutch roll, spiral, roll subsidence; aileron + rudder.
    a_lat = np.array([
        [-0.089, 0.149, -0.989, 0.0721],
        [-4.42, -1.20, 0.333, 0.0],
        [1.71, -0.0321, -0.0753, 0.0],
        [0.0, 1.0, 0.149, 0.0],
    ])
    b_lat = np.array([[0.0, 0.0187], [0.547, 0.0972], [0.0313, -0.444], [0.0, 0.0]])
    add("aircraft_lateral", a_lat, b_lat, np.diag([1.0, 0.1, 0.5, 1.0]), np.diag([1.0, 2.0]), 0.01)

    def light(name, n, m, zeta, wmin, wmax, dt, rank=None):
        a = lightly_damped(n, zeta, wmin, wmax)
        b = rng.standard_normal((n, m))
        q, r = weights(n, m, rank)
        add(name, a, b, q, r, dt)

    def rand(name, n, m, shift, dt, rank=None):
        a = random_a(n, shift)
        b = rng.standard_normal((n, m))
        q, r = weights(n, m, rank)
        add(name, a, b, q, r, dt)

    light("light_n2_m1", 2, 1, 0.002, 1.0, 10.0, 0.01)
    light("light_n3_m1", 3, 1, 0.005, 1.0, 10.0, 0.02)
    rand("random_unstable_n3_m2", 3, 2, 0.5, 0.05)
    light("light_n5_m2", 5, 2, 0.003, 0.5, 20.0, 0.01)
    rand("random_stable_n8_m1", 8, 1, -1.5, 0.1)
    light("light_n8_m2", 8, 2, 0.001, 0.5, 20.0, 0.005)
    # Stabilisable but not controllable: a stable mode that B cannot reach.
    a = lightly_damped(8, 0.004, 1.0, 12.0)
    a[:, 7] = 0.0
    a[7, :] = 0.0
    a[7, 7] = -0.8
    b = rng.standard_normal((8, 2))
    b[7, :] = 0.0
    q, r = weights(8, 2)
    add("uncontrollable_stable_mode_n8_m2", a, b, q, r, 0.02)
    light("light_n12_m1", 12, 1, 0.002, 0.5, 15.0, 0.01)
    light("very_light_n12_m2", 12, 2, 0.0005, 0.5, 15.0, 0.01)
    # Singular Q = C'C of rank 3; (C, A) is generically observable so the DARE/CARE are regular.
    rand("random_unstable_n12_m3_singular_q", 12, 3, 0.3, 0.05, rank=3)
    light("light_n20_m1", 20, 1, 0.002, 0.5, 20.0, 0.01)
    rand("random_n20_m4", 20, 4, 0.0, 0.05)
    light("light_n40_m1", 40, 1, 0.002, 0.5, 20.0, 0.01)
    light("light_n40_m4", 40, 4, 0.002, 0.5, 20.0, 0.01)
    light("light_n60_m1", 60, 1, 0.002, 0.5, 20.0, 0.01)
    light("light_n60_m6", 60, 6, 0.001, 0.5, 25.0, 0.005)
    rand("random_stable_n60_m3", 60, 3, -1.2, 0.02)
    return out


def rel(x, ref):
    return np.linalg.norm(x - ref) / max(np.linalg.norm(ref), 1e-300)


def mat(x):
    return [[float(v) for v in row] for row in np.atleast_2d(x)]


def eig_pairs(a):
    ev = np.linalg.eigvals(a)
    return [[float(z.real), float(z.imag)] for z in ev]


def main():
    entries = []
    n_light = 0
    for name, a, b, q, r, dt in systems():
        n, m = b.shape
        ad, bd, *_ = cont2discrete((a, b, np.eye(n), np.zeros((n, m))), dt, method="zoh")
        e = sl.expm(a * dt)
        xd = sl.solve_discrete_are(ad, bd, q, r)
        xc = sl.solve_continuous_are(a, b, q, r)
        rho_ad = float(max(abs(np.linalg.eigvals(ad))))
        rho_a = float(max(abs(np.linalg.eigvals(a))))

        # Reference sanity: residuals of scipy's own answers, relative to the largest term.
        kd = np.linalg.solve(r + bd.T @ xd @ bd, bd.T @ xd @ ad)
        res_d = ad.T @ xd @ ad - xd - ad.T @ xd @ bd @ kd + q
        sd = np.linalg.norm(ad.T @ xd @ ad) + np.linalg.norm(xd) + np.linalg.norm(q)
        res_c = a.T @ xc + xc @ a - xc @ b @ np.linalg.solve(r, b.T @ xc) + q
        sc = 2 * np.linalg.norm(a.T @ xc) + np.linalg.norm(q)
        assert np.linalg.norm(res_d) / sd < 1e-10, (name, "dare residual")
        assert np.linalg.norm(res_c) / sc < 1e-10, (name, "care residual")
        assert max(abs(np.linalg.eigvals(ad - bd @ kd))) < 1.0, (name, "dare not stabilising")
        kc = np.linalg.solve(r, b.T @ xc)
        assert max(np.linalg.eigvals(a - b @ kc).real) < 0.0, (name, "care not stabilising")

        entry = {
            "name": name, "n": n, "m": m, "dt": dt,
            "a": mat(a), "b": mat(b), "q": mat(q), "r": mat(r),
            "expm_a_dt": mat(e), "ad": mat(ad), "bd": mat(bd),
            "dare": mat(xd), "care": mat(xc),
            "eig_ad": eig_pairs(ad), "rho_ad": rho_ad,
            "eig_a": eig_pairs(a), "rho_a": rho_a,
            "dlyap": None,
        }
        if rho_ad < 1.0:
            xl = sl.solve_discrete_lyapunov(ad, q)
            res_l = ad @ xl @ ad.T - xl + q
            assert np.linalg.norm(res_l) / np.linalg.norm(xl) < 1e-12, (name, "dlyap residual")
            entry["dlyap"] = mat(xl)
        if rho_ad >= 0.999:
            n_light += 1
        entries.append(entry)
        print(f"{name:34s} n={n:2d} m={m} rho_ad={rho_ad:.7f} |Xd|={np.linalg.norm(xd):.2e} "
              f"|Xc|={np.linalg.norm(xc):.2e} res_d={np.linalg.norm(res_d) / sd:.1e} "
              f"res_c={np.linalg.norm(res_c) / sc:.1e}")

    assert len(entries) >= 20
    assert n_light >= 5
    meta = {
        "generator": "tests/data/gen_linalg.py",
        "numpy": np.__version__,
        "scipy": __import__("scipy").__version__,
        "seed": 20240611,
    }
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "linalg_reference.json")
    with open(path, "w") as f:
        json.dump({"meta": meta, "systems": entries}, f, separators=(",", ":"))
    print(f"wrote {path}: {len(entries)} systems ({n_light} with rho_ad >= 0.999), "
          f"{os.path.getsize(path) / 1e6:.2f} MB")


if __name__ == "__main__":
    main()
