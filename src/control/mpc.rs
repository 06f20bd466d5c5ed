//! Condensed linear MPC (MODELS.md §6): prediction over N_p controller periods from θ,
//! N_c free moves, terminal cost variants, box / rate / mixer constraints in actuator space,
//! condensed into a `QpLaw` (and, unconstrained, an `AffineLaw`).
//!
//! Prediction: x_{i+1} = A x_i + B u_i + Bw w with the disturbance/reference channels held
//! at their current value (no preview yet), x_0 = x̂. Cost
//! Σ_{i=1..N_p} (x_i − x_ref)ᵀ W_i (x_i − x_ref) + Σ_{i=0..N_p−1} u_iᵀ R u_i with W_i = Q and a
//! terminal W_{N_p} chosen by [`Terminal`]. Moves after N_c follow [`AfterHorizon`].
//! Constraints apply to the N_c free moves (held moves equal the last one, so holding keeps
//! them feasible; an LQ tail is not constrained).

use nalgebra::{DMatrix, DVector};

use super::DesignError;
use super::law::{AffineLaw, QpLaw, ThetaLayout};
use crate::linalg;
use crate::model::{Actuation, StateSpace};

/// Terminal weight W_N.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Terminal {
    /// Traditional MPC: W_N = Q (no extra terminal term).
    None,
    /// MPC_IH: W_N = P with AᵀPA − P + Q = 0 (infinite horizon with u = 0 after N; needs a
    /// Schur-stable internal model).
    Lyapunov,
    /// MPC_LQG: W_N = the DARE solution (the LQ law continues after N).
    Lqr,
    /// MPC_LQG as Liu et al. write it (their Eq. 39): the LQ law continues after N and
    /// W_N = Q̂ with Âᵀ Q̂ Â − Q̂ + Q = 0, Â = A − B K_r: the tail's states are weighted, its
    /// control effort is not.
    LqTail,
}

/// What the inputs do after the control horizon.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AfterHorizon {
    /// Hold the last free move.
    Hold,
    /// Zero (trim).
    Zero,
    /// Follow the LQR gain u = −K_r (x − x_ref).
    Lqr,
}

/// MPC design parameters.
#[derive(Debug, Clone, PartialEq)]
pub struct MpcSettings {
    /// Prediction horizon N_p (controller periods).
    pub prediction_horizon: usize,
    /// Control horizon N_c ≤ N_p.
    pub control_horizon: usize,
    /// State weight (nx × nx).
    pub q: DMatrix<f64>,
    /// Output weights (output index, weight), added to `q` on the internal model at design
    /// time as Cᵢᵀ wᵢ Cᵢ (see [`crate::control::with_output_weights`]); the terminal cost and
    /// the LQ tail use the same total state weight.
    pub q_outputs: Vec<(usize, f64)>,
    /// Input weight (nu × nu).
    pub r: DMatrix<f64>,
    /// Terminal weight variant.
    pub terminal: Terminal,
    /// Moves after N_c.
    pub after: AfterHorizon,
    /// Whether to impose the actuator limits (position, rate, mixer) in the QP.
    pub constrained: bool,
    /// Gust preview: predict w from θ's preview block instead of holding the current w.
    pub preview: bool,
    /// Beyond a station's lead the preview holds the last value the probe measured (false:
    /// zero, the seed's rule). A simulation setting of the law (θ is the same).
    pub preview_hold: bool,
    /// Delay compensation du (controller periods; 0: none). du ≤ N_c.
    pub delay_compensation: usize,
}

impl MpcSettings {
    /// The θ layout of this MPC on a model of these sizes.
    pub fn layout(&self, nx: usize, nw: usize, nu: usize) -> ThetaLayout {
        let du = self.delay_compensation;
        let preview = if self.preview { du + self.prediction_horizon - 1 } else { 0 };
        ThetaLayout { preview, committed: du, ..ThetaLayout::plain(nx, nw, nu) }
    }
}

/// Affine map m ↦ P m + T θ.
struct Affine {
    p: DMatrix<f64>,
    t: DMatrix<f64>,
}

/// A condensed MPC: the QP, its sizes, and whether any constraint was imposed.
#[derive(Debug, Clone)]
pub struct Condensed {
    /// The QP law (its `unconstrained` field is the affine law without constraints).
    pub qp: QpLaw,
    /// Whether constraints were generated (false ⇒ the law is exactly `qp.unconstrained`).
    pub has_constraints: bool,
}

/// Builds the condensed MPC QP for `internal` (discrete, at the controller period) and the
/// nominal actuation.
pub fn condense(
    name: &str,
    internal: &StateSpace,
    actuation: &Actuation,
    s: &MpcSettings,
) -> Result<Condensed, DesignError> {
    let invalid = |message: String| DesignError::Invalid { controller: name.into(), message };
    let (nx, nu, nw) = (internal.nx(), internal.nu(), internal.nw());
    let (np, nc) = (s.prediction_horizon, s.control_horizon);
    if np == 0 || nc == 0 || nc > np {
        return Err(invalid(format!(
            "horizons must satisfy 1 ≤ control_horizon ≤ prediction_horizon, got N_c = {nc}, N_p = {np}"
        )));
    }
    let du = s.delay_compensation;
    if du > nc {
        return Err(invalid(format!(
            "delay compensation du = {du} needs at least du free moves: control_horizon is {nc}"
        )));
    }
    let dt = internal.dt_s.ok_or_else(|| invalid("internal model must be discrete".into()))?;
    let layout = s.layout(nx, nw, nu);
    let nm = nc * nu;
    let nt = layout.len();
    let (a, b, bw) = (&internal.a, &internal.b, &internal.bw);
    let needs_lqr =
        matches!(s.terminal, Terminal::Lqr | Terminal::LqTail) || s.after == AfterHorizon::Lqr;
    let (k_lqr, p_lqr) = if needs_lqr {
        let (k, p) = linalg::dlqr_gain(a, b, &s.q, &s.r)
            .map_err(|e| super::lqr::riccati_failure(name, internal, e))?;
        (Some(k), Some(p))
    } else {
        (None, None)
    };
    let w_terminal = match s.terminal {
        Terminal::None => s.q.clone(),
        Terminal::Lqr => p_lqr.clone().expect("computed above"),
        Terminal::LqTail => {
            let k = k_lqr.as_ref().expect("computed above");
            let closed = a - b * k;
            linalg::dlyap(&closed.transpose(), &s.q)
                .map_err(|e| DesignError::Riccati { controller: name.into(), cause: e })?
        }
        Terminal::Lyapunov => {
            let rho = linalg::spectral_radius(a);
            if !(rho < 1.0) {
                return Err(invalid(format!(
                    "terminal = \"lyapunov\" needs a Schur-stable internal model; its spectral \
                     radius is {rho:.6} (use terminal = \"lqr\")"
                )));
            }
            // dlyap solves A X Aᵀ − X + Q = 0; the terminal cost needs Aᵀ P A − P + Q = 0.
            linalg::dlyap(&a.transpose(), &s.q)
                .map_err(|e| DesignError::Riccati { controller: name.into(), cause: e })?
        }
    };
    let sel_x = layout.selector(layout.x(), nx);
    let sel_r = layout.selector(layout.x_ref(), nx);
    let sel_w = layout.selector(layout.w(), nw);
    let sel_up = layout.selector(layout.u_prev(), nu);
    let move_sel = |i: usize| {
        let mut e = DMatrix::zeros(nu, nm);
        for j in 0..nu {
            e[(j, i * nu + j)] = 1.0;
        }
        e
    };

    // The disturbance w_i of prediction step i: the current w, then held or previewed.
    let sel_w_at = |i: usize| {
        if i == 0 || !s.preview {
            sel_w.clone()
        } else {
            layout.selector(layout.preview_at() + (i - 1) * nw, nw)
        }
    };
    let committed = |i: usize| layout.selector(layout.committed_at() + i * nu, nu);

    let mut h = DMatrix::zeros(nm, nm);
    let mut f = DMatrix::zeros(nm, nt);
    let mut x = Affine { p: DMatrix::zeros(nx, nm), t: sel_x.clone() };
    // The committed moves: no cost (they and the states they reach do not depend on m).
    for i in 0..du {
        x = Affine { p: a * &x.p, t: a * &x.t + b * committed(i) + bw * sel_w_at(i) };
    }
    let mut last_u = Affine { p: DMatrix::zeros(nu, nm), t: DMatrix::zeros(nu, nt) };
    for i in 0..np {
        let u = if i < nc {
            Affine { p: move_sel(i), t: DMatrix::zeros(nu, nt) }
        } else {
            match s.after {
                AfterHorizon::Hold => Affine { p: last_u.p.clone(), t: last_u.t.clone() },
                AfterHorizon::Zero => {
                    Affine { p: DMatrix::zeros(nu, nm), t: DMatrix::zeros(nu, nt) }
                }
                AfterHorizon::Lqr => {
                    let k = k_lqr.as_ref().expect("computed above");
                    Affine { p: -(k * &x.p), t: -(k * (&x.t - &sel_r)) }
                }
            }
        };
        h += 2.0 * u.p.transpose() * &s.r * &u.p;
        f += 2.0 * u.p.transpose() * &s.r * &u.t;
        x = Affine { p: a * &x.p + b * &u.p, t: a * &x.t + b * &u.t + bw * sel_w_at(du + i) };
        let wi = if i + 1 == np { &w_terminal } else { &s.q };
        let et = &x.t - &sel_r;
        h += 2.0 * x.p.transpose() * wi * &x.p;
        f += 2.0 * x.p.transpose() * wi * &et;
        last_u = u;
    }
    h = (&h + h.transpose()) * 0.5;
    if !(h.iter().chain(f.iter()).all(|v| v.is_finite())) {
        // Prediction powers A^i overflow: an unstable internal model over a long horizon.
        let rho = linalg::spectral_radius(a);
        return Err(invalid(format!(
            "the condensed MPC overflows: the internal model's spectral radius ρ = {rho:.6} \
             raised to the prediction horizon N_p = {np} is {:.1e}; shorten the horizon or \
             check the model's scaling",
            rho.powf(np as f64)
        )));
    }
    let chol = h.clone().cholesky().ok_or_else(|| {
        invalid("the MPC Hessian is not positive definite (is R positive definite?)".into())
    })?;
    let m_of_theta = -chol.solve(&f);
    if !m_of_theta.iter().all(|v| v.is_finite()) {
        return Err(invalid(
            "the MPC Hessian is numerically singular (is R positive definite and well scaled?)"
                .into(),
        ));
    }
    // The moves applied per solve: one, or the du moves of the next du periods.
    let applied = layout.moves() * nu;
    let unconstrained =
        AffineLaw { k: m_of_theta.rows(0, applied).into_owned(), k0: DVector::zeros(applied) };

    // Constraints in actuator space: a_i = M u_i + trim within [lower, upper], and
    // |M (u_i − u_{i−1})| ≤ rate · T_c, for the N_c free moves.
    let mut g_rows: Vec<DVector<f64>> = Vec::new();
    let mut w_rows: Vec<f64> = Vec::new();
    let mut s_rows: Vec<DVector<f64>> = Vec::new();
    if s.constrained {
        let mx = &actuation.to_actuator;
        let na = actuation.len();
        let zero_t = DVector::zeros(nt);
        for i in 0..nc {
            let ai = mx * move_sel(i);
            let prev = if i == 0 { None } else { Some(mx * move_sel(i - 1)) };
            for j in 0..na {
                let row: DVector<f64> = ai.row(j).transpose();
                if actuation.upper[j].is_finite() {
                    g_rows.push(row.clone());
                    w_rows.push(actuation.upper[j] - actuation.trim[j]);
                    s_rows.push(zero_t.clone());
                }
                if actuation.lower[j].is_finite() {
                    g_rows.push(-row.clone());
                    w_rows.push(actuation.trim[j] - actuation.lower[j]);
                    s_rows.push(zero_t.clone());
                }
                let rate = actuation.rate_limit_per_s[j];
                if rate.is_finite() {
                    let bound = rate * dt;
                    // The first free move's rate from the last committed move (u_prev without
                    // delay compensation).
                    let before = if du > 0 { committed(du - 1) } else { sel_up.clone() };
                    let (drow, srow) = match &prev {
                        Some(p) => (&row - p.row(j).transpose(), zero_t.clone()),
                        None => (row.clone(), (mx * &before).row(j).transpose()),
                    };
                    g_rows.push(drow.clone());
                    w_rows.push(bound);
                    s_rows.push(srow.clone());
                    g_rows.push(-drow);
                    w_rows.push(bound);
                    s_rows.push(-srow);
                }
            }
        }
    }
    let ncons = g_rows.len();
    let g = DMatrix::from_fn(ncons, nm, |i, j| g_rows[i][j]);
    let s_mat = DMatrix::from_fn(ncons, nt, |i, j| s_rows[i][j]);
    Ok(Condensed {
        qp: QpLaw { h, f, g, w: DVector::from_vec(w_rows), s: s_mat, nu: applied, unconstrained },
        has_constraints: ncons > 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::state_space::matrix;

    fn scalar_plant(a: f64, b: f64) -> StateSpace {
        StateSpace {
            a: matrix(&[&[a]]),
            b: matrix(&[&[b]]),
            bw: DMatrix::zeros(1, 0),
            c: matrix(&[&[1.0]]),
            d: DMatrix::zeros(1, 1),
            dw: DMatrix::zeros(1, 0),
            dt_s: Some(1.0),
            states: vec!["x".into()],
            inputs: vec!["u".into()],
            disturbances: vec![],
            outputs: vec!["x".into()],
        }
    }

    fn settings(np: usize, nc: usize, terminal: Terminal, after: AfterHorizon) -> MpcSettings {
        MpcSettings {
            q_outputs: vec![],
            prediction_horizon: np,
            control_horizon: nc,
            q: matrix(&[&[1.0]]),
            r: matrix(&[&[0.5]]),
            terminal,
            after,
            constrained: false,
            preview: false,
            preview_hold: false,
            delay_compensation: 0,
        }
    }

    #[test]
    fn one_step_mpc_matches_hand_solution() {
        // N = 1: minimise q (a x + b u)² + r u² ⇒ u = −q a b x / (q b² + r).
        // With a = 1.2, b = 0.5, q = 1, r = 0.5: u = −0.6 x / 0.75 = −0.8 x.
        let p = scalar_plant(1.2, 0.5);
        let act = Actuation::direct(&p.inputs);
        let c = condense("t", &p, &act, &settings(1, 1, Terminal::None, AfterHorizon::Hold))
            .expect("condense");
        assert!((c.qp.unconstrained.k[(0, 0)] + 0.8).abs() < 1e-12);
        // The reference enters with the opposite sign (x_ref is a fixed point: a x_ref ≠ x_ref
        // here, so only the x̂ coefficient is checked against the closed form).
        assert!(!c.has_constraints);
    }

    #[test]
    fn lqr_terminal_and_tail_reproduce_the_lqr_gain() {
        // With W_N = P (DARE) and the LQ law after the horizon, the MPC is the LQR for any N.
        let p = scalar_plant(1.1, 1.0);
        let act = Actuation::direct(&p.inputs);
        let (k, _) =
            linalg::dlqr_gain(&p.a, &p.b, &matrix(&[&[1.0]]), &matrix(&[&[0.5]])).expect("dare");
        for (np, nc) in [(1, 1), (5, 2), (10, 10)] {
            let c = condense("t", &p, &act, &settings(np, nc, Terminal::Lqr, AfterHorizon::Lqr))
                .expect("condense");
            assert!((c.qp.unconstrained.k[(0, 0)] + k[(0, 0)]).abs() < 1e-9, "np={np} nc={nc}");
        }
    }

    /// Two states, one input, two disturbance channels: enough for preview and committed
    /// moves to be told apart.
    fn plant2() -> StateSpace {
        StateSpace {
            a: matrix(&[&[0.9, 0.2], &[-0.1, 0.8]]),
            b: matrix(&[&[0.3], &[1.0]]),
            bw: matrix(&[&[0.5, -0.2], &[0.1, 0.4]]),
            c: DMatrix::identity(2, 2),
            d: DMatrix::zeros(2, 1),
            dw: DMatrix::zeros(2, 2),
            dt_s: Some(0.1),
            states: vec!["x1".into(), "x2".into()],
            inputs: vec!["u".into()],
            disturbances: vec!["w1".into(), "w2".into()],
            outputs: vec!["x1".into(), "x2".into()],
        }
    }

    /// The cost by its definition (module doc), rolled out step by step from θ and m.
    fn rollout_cost(
        p: &StateSpace,
        s: &MpcSettings,
        lay: ThetaLayout,
        th: &[f64],
        m: &[f64],
    ) -> f64 {
        let (du, np, nc) = (s.delay_compensation, s.prediction_horizon, s.control_horizon);
        let col = |v: &[f64]| DVector::from_column_slice(v);
        let w_at = |i: usize| {
            if i == 0 || !s.preview {
                col(&th[lay.w()..lay.w() + 2])
            } else {
                let o = lay.preview_at() + (i - 1) * 2;
                col(&th[o..o + 2])
            }
        };
        let x_ref = col(&th[lay.x_ref()..lay.x_ref() + 2]);
        let mut x = col(&th[..2]);
        for i in 0..du {
            let u = col(&th[lay.committed_at() + i..lay.committed_at() + i + 1]);
            x = &p.a * &x + &p.b * u + &p.bw * w_at(i);
        }
        let mut j = 0.0;
        let mut u = col(&[0.0]);
        for i in 0..np {
            if i < nc {
                u = col(&m[i..i + 1]);
            }
            j += (u.transpose() * &s.r * &u)[(0, 0)];
            x = &p.a * &x + &p.b * &u + &p.bw * w_at(du + i);
            let e = &x - &x_ref;
            j += (e.transpose() * &s.q * &e)[(0, 0)];
        }
        j
    }

    #[test]
    fn preview_and_committed_moves_give_the_minimiser_of_the_rolled_out_cost() {
        // Terminal none, inputs held after N_c: the law's moves must zero the gradient of
        // the cost rolled out from its definition (central differences are exact for a
        // quadratic up to rounding); an off-by-one in the preview or the committed moves
        // leaves a gradient of the size of the cost.
        let p = plant2();
        let act = Actuation::direct(&p.inputs);
        for (preview, du) in [(true, 0), (false, 2), (true, 2), (true, 3)] {
            let mut s = settings(6, 4, Terminal::None, AfterHorizon::Hold);
            s.q = DMatrix::identity(2, 2);
            s.preview = preview;
            s.delay_compensation = du;
            let lay = s.layout(2, 2, 1);
            assert_eq!(lay.preview, if preview { du + 5 } else { 0 });
            let c = condense("t", &p, &act, &s).expect("condense");
            let th: Vec<f64> =
                (0..lay.len()).map(|i| ((i * 7 + 3) % 11) as f64 / 5.0 - 1.0).collect();
            let thv = DVector::from_column_slice(&th);
            let m = -c.qp.h.clone().cholesky().expect("pd").solve(&(&c.qp.f * &thv));
            assert_eq!(c.qp.unconstrained.k.nrows(), du.max(1));
            let applied = &c.qp.unconstrained.k * &thv;
            for r in 0..du.max(1) {
                assert!((applied[r] - m[r]).abs() < 1e-12, "applied move {r}");
            }
            let j0 = rollout_cost(&p, &s, lay, &th, m.as_slice());
            for d in 0..m.len() {
                let h = 1e-3;
                let mut mp = m.clone();
                mp[d] += h;
                let mut mm = m.clone();
                mm[d] -= h;
                let g = (rollout_cost(&p, &s, lay, &th, mp.as_slice())
                    - rollout_cost(&p, &s, lay, &th, mm.as_slice()))
                    / (2.0 * h);
                assert!(g.abs() < 1e-8 * j0.max(1.0), "preview {preview} du {du}: ∂J/∂m{d} = {g}");
            }
            // And the QP's own cost is the rolled-out one up to a constant in m.
            let q = |mv: &DVector<f64>| {
                0.5 * (mv.transpose() * &c.qp.h * mv)[(0, 0)]
                    + (mv.transpose() * &c.qp.f * &thv)[(0, 0)]
            };
            let mut m2 = m.clone();
            m2[0] += 0.7;
            let lhs = rollout_cost(&p, &s, lay, &th, m2.as_slice()) - j0;
            let rhs = q(&m2) - q(&m);
            assert!((lhs - rhs).abs() < 1e-9 * lhs.abs().max(1.0), "{lhs} vs {rhs}");
        }
    }

    #[test]
    fn lq_tail_terminal_weighs_the_tail_states_and_not_its_control() {
        // Liu et al.'s Eq. 39: after the N moves u = −K_r x forever, its states weighted by Q
        // and its control not. The law must zero the gradient of that cost rolled out over a
        // long tail; the DARE terminal (which also charges the tail's control) must not.
        let p = plant2();
        let act = Actuation::direct(&p.inputs);
        let (q, r) = (DMatrix::identity(2, 2), matrix(&[&[0.5]]));
        let (k, _) = linalg::dlqr_gain(&p.a, &p.b, &q, &r).expect("dare");
        let lay = ThetaLayout::plain(2, 2, 1);
        let theta: Vec<f64> = vec![1.0, -0.7, 0.0, 0.0, 0.0, 0.0, 0.0];
        let cost = |m: &[f64]| {
            let mut x = DVector::from_column_slice(&theta[..2]);
            let mut j = 0.0;
            for &mi in m {
                let u = DVector::from_element(1, mi);
                j += (u.transpose() * &r * &u)[(0, 0)];
                x = &p.a * &x + &p.b * &u;
                j += (x.transpose() * &q * &x)[(0, 0)];
            }
            for _ in 0..3000 {
                x = &p.a * &x - &p.b * (&k * &x);
                j += (x.transpose() * &q * &x)[(0, 0)];
            }
            j
        };
        let gradient_at = |terminal: Terminal| {
            let mut s = settings(4, 4, terminal, AfterHorizon::Lqr);
            s.q = q.clone();
            s.r = r.clone();
            let c = condense("t", &p, &act, &s).expect("condense");
            let th = DVector::from_column_slice(&theta);
            let m = -c.qp.h.clone().cholesky().expect("pd").solve(&(&c.qp.f * &th));
            let h = 1e-4;
            (0..m.len())
                .map(|d| {
                    let (mut mp, mut mm) = (m.clone(), m.clone());
                    mp[d] += h;
                    mm[d] -= h;
                    ((cost(mp.as_slice()) - cost(mm.as_slice())) / (2.0 * h)).abs()
                })
                .fold(0.0, f64::max)
        };
        assert_eq!(lay.len(), theta.len());
        let j0 = cost(&[0.0; 4]);
        let seed = gradient_at(Terminal::LqTail);
        assert!(seed < 1e-8 * j0, "lq_tail: ∂J/∂m up to {seed:e}");
        let dare = gradient_at(Terminal::Lqr);
        assert!(dare > 1e-4 * j0, "the DARE terminal charges the tail's control: {dare:e}");
    }

    #[test]
    fn delay_compensation_beyond_the_control_horizon_is_refused() {
        let p = plant2();
        let act = Actuation::direct(&p.inputs);
        let mut s = settings(6, 2, Terminal::None, AfterHorizon::Hold);
        s.q = DMatrix::identity(2, 2);
        s.delay_compensation = 3;
        let e = condense("t", &p, &act, &s).expect_err("du > N_c").to_string();
        assert!(e.contains("du = 3 needs at least du free moves: control_horizon is 2"), "{e}");
    }

    #[test]
    fn box_and_rate_constraints_are_generated_per_free_move() {
        let p = scalar_plant(0.9, 1.0);
        let mut act = Actuation::direct(&p.inputs);
        act.lower = vec![-1.0];
        act.upper = vec![2.0];
        act.rate_limit_per_s = vec![0.5];
        let mut s = settings(4, 2, Terminal::None, AfterHorizon::Hold);
        s.constrained = true;
        let c = condense("t", &p, &act, &s).expect("condense");
        // 2 moves × (upper, lower, ±rate) = 8 rows; first rate row involves u_prev.
        assert_eq!(c.qp.g.nrows(), 8);
        let up = ThetaLayout::plain(1, 0, 1).u_prev();
        assert!(c.qp.s.column(up).iter().any(|v| (v - 1.0).abs() < 1e-15));
        assert!(c.qp.w.iter().any(|v| (v - 2.0).abs() < 1e-15));
    }

    #[test]
    fn overflowing_prediction_names_the_spectral_radius_and_horizon() {
        // a = 100 over N_p = 200 steps: A^200 = 1e400 overflows, so does the Hessian.
        let p = scalar_plant(100.0, 1.0);
        let act = Actuation::direct(&p.inputs);
        let e = condense("t", &p, &act, &settings(200, 1, Terminal::None, AfterHorizon::Hold))
            .expect_err("overflow")
            .to_string();
        assert!(
            e.contains("spectral radius ρ = 100.000000 raised to the prediction horizon N_p = 200"),
            "{e}"
        );
    }

    #[test]
    fn lyapunov_terminal_rejects_unstable_internal_model() {
        let p = scalar_plant(1.1, 1.0);
        let act = Actuation::direct(&p.inputs);
        let e = condense("t", &p, &act, &settings(3, 3, Terminal::Lyapunov, AfterHorizon::Zero));
        assert!(e.is_err());
    }
}
