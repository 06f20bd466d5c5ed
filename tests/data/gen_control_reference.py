"""Reference values for squall's control-design tests, computed independently with scipy.

Run from the repository root:  python3 tests/data/gen_control_reference.py
Writes tests/data/control_reference.json. Needs numpy and scipy (pip install numpy scipy).

Contents:
- Citation II (MODELS.md §3, corrected matrices): CARE LQR gains of the seed's two designs;
  the spectral radius of the first LQR sampled-and-held at several steps;
- the unconstrained condensed MPC (T = 1 s, N_p = 30, N_c = 8, inputs held after N_c,
  traditional terminal weight) first-move gain on x̂ and on x_ref, built here with explicit
  prediction matrices (the seed's eq. 12–14 form), not squall's recursion;
- the nominal MPC closed loop on the 200 m step simulated in numpy (peak α, peak command);
- an LQG (discrete LQR + Kalman predictor from h and q) closed-loop spectral radius from the
  separation principle.
"""
import json
import numpy as np
import scipy.linalg as sl

Xu, Xw, Xde, Zu, Zw, Zde = -0.0072, 0.1532, 15.8181, -0.6753, -1.7716, 0.0
Mu, Mw, Mq, Mde, U0, g = 0.0, -0.0593, -1.3017, -24.0336, 225.0, 9.81
A = np.array([[Xu, Xw, 0, -g, 0], [Zu, Zw, U0, 0, 0], [Mu, Mw, Mq, 0, 0],
              [0, 0, 1, 0, 0], [0, -1, 0, U0, 0]], dtype=float)
B = np.array([[Xde], [Zde], [Mde], [0], [0]], dtype=float)


def zoh(a, b, dt):
    n, m = b.shape
    e = sl.expm(np.block([[a, b], [np.zeros((m, n + m))]]) * dt)
    return e[:n, :n], e[:n, n:]


out = {}
designs = {"lqr": (np.diag([10.0] * 5), np.array([[0.1]])),
           "lqr_redesigned": (np.diag([1.0, 50, 10, 1, 1]), np.array([[2e5]]))}
for name, (Q, R) in designs.items():
    X = sl.solve_continuous_are(A, B, Q, R)
    K = np.linalg.solve(R, B.T @ X)
    out[f"citation_{name}_gain"] = K.ravel().tolist()

Q, R = designs["lqr"]
K = np.array(out["citation_lqr_gain"]).reshape(1, 5)
out["citation_lqr_sampled_radius"] = []
for dt in [0.002, 0.004, 0.005, 0.01]:
    Ad, Bd = zoh(A, B, dt)
    out["citation_lqr_sampled_radius"].append(
        [dt, float(max(abs(np.linalg.eigvals(Ad - Bd @ K))))])

# Unconstrained MPC, explicit prediction matrices with move blocking (hold after N_c).
T, Np, Nc = 1.0, 30, 8
Ad, Bd = zoh(A, B, T)
n, m = Bd.shape
F = np.vstack([np.linalg.matrix_power(Ad, i) for i in range(1, Np + 1)])
Phi_full = np.zeros((n * Np, m * Np))
for i in range(Np):
    for j in range(i + 1):
        Phi_full[i * n:(i + 1) * n, j * m:(j + 1) * m] = np.linalg.matrix_power(Ad, i - j) @ Bd
M = np.zeros((m * Np, m * Nc))  # blocking: u_i = u_{min(i, Nc-1)}
for i in range(Np):
    j = min(i, Nc - 1)
    M[i * m:(i + 1) * m, j * m:(j + 1) * m] = np.eye(m)
Phi = Phi_full @ M
Qbar = np.kron(np.eye(Np), Q)
Rbar = np.kron(np.eye(Np), R)
H = Phi.T @ Qbar @ Phi + M.T @ Rbar @ M
# Cost Σ (x_i − r)ᵀQ(x_i − r) + Σ u_iᵀRu_i with X = F x + Φ m and r stacked Np times.
G_x = Phi.T @ Qbar @ F
G_r = -Phi.T @ Qbar @ np.vstack([np.eye(n)] * Np)
m_x = -np.linalg.solve(H, G_x)
m_r = -np.linalg.solve(H, G_r)
out["citation_mpc_first_move_gain_x"] = m_x[:m, :].ravel().tolist()
out["citation_mpc_first_move_gain_ref"] = m_r[:m, :].ravel().tolist()

# The nominal closed loop of that MPC on the 200 m altitude step, simulated independently:
# plant ZOH at 2 ms, first move recomputed every 1 s and held (the ±0.5 rad limit is never
# reached: the peak command is 0.19 rad).
dt = 0.002
Ad2, Bd2 = zoh(A, B, dt)
x = np.zeros(5)
ref = np.array([0, 0, 0, 0, 200.0])
kx, kr = m_x[:m, :], m_r[:m, :]
peak_alpha = peak_u = 0.0
u = np.zeros(1)
for k in range(int(60 / dt)):
    if k % 500 == 0:
        u = kx @ x + kr @ ref
        peak_u = max(peak_u, abs(u[0]))
    peak_alpha = max(peak_alpha, abs(x[1] / U0))
    x = Ad2 @ x + Bd2 @ u
out["citation_mpc_nominal_peak_alpha"] = float(peak_alpha)
out["citation_mpc_nominal_peak_cmd"] = float(peak_u)

# LQG at 0.05 s: discrete LQR (Q = diag(1,50,10,1,1), R = 1e4) and a Kalman predictor from
# h and q with process noise 1e-6·I and sensor noise 1e-4·I; the loop's eigenvalues are those
# of A − BK and A − LC (separation principle).
dt = 0.05
Ad, Bd = zoh(A, B, dt)
Ql, Rl = np.diag([1.0, 50, 10, 1, 1]), np.array([[1e4]])
X = sl.solve_discrete_are(Ad, Bd, Ql, Rl)
Kd = np.linalg.solve(Rl + Bd.T @ X @ Bd, Bd.T @ X @ Ad)
C = np.zeros((2, 5)); C[0, 4] = 1; C[1, 2] = 1
W, V = 1e-6 * np.eye(5), 1e-4 * np.eye(2)
P = sl.solve_discrete_are(Ad.T, C.T, W, V)
L = Ad @ P @ C.T @ np.linalg.inv(C @ P @ C.T + V)
ev = np.concatenate([np.linalg.eigvals(Ad - Bd @ Kd), np.linalg.eigvals(Ad - L @ C)])
out["citation_lqg_dt"] = dt
out["citation_lqg_radius"] = float(max(abs(ev)))
out["citation_lqg_eigen_moduli"] = sorted(float(v) for v in abs(ev))

with open("tests/data/control_reference.json", "w") as f:
    json.dump(out, f, indent=1)
print("wrote tests/data/control_reference.json")
