//! Exact stability of a linear closed loop: the spectral radius of its monodromy matrix,
//! the linear map of the loop state over one solve cycle (one controller period, or du
//! periods under delay compensation) with limiters ignored.
//!
//! The loop state is updated in the order of the CPU step function (see `cpu::closed_loop`):
//! at the first step of a period the law computes u_hold from θ (x̂ or x, u_prev = u_hold,
//! the committed moves), the estimator updates from the measurement, then every step the
//! held command enters the delay line and the plant.
//! Exogenous inputs (references, disturbances) do not affect stability and are zero here.

use nalgebra::{DMatrix, DVector};

use super::plan::Variant;
use crate::control::{Controller, Estimator};
use crate::linalg;

/// The monodromy matrix of `controller` closing `variant` in a simulation with
/// `simulation_delay` steps of transport delay (the controller's own delay instead, when it
/// has one), over one solve cycle: one controller period, or du periods for a law with delay
/// compensation (solved at the cycle's first period, its du moves applied one per period).
///
/// Loop state z = [x; x̂ (Kalman only); u_hold; delay line (d·nu); committed moves
/// (du·nu, the applied commands of the last du periods, the oldest first)].
pub fn monodromy(
    variant: &Variant,
    controller: &Controller,
    simulation_delay: usize,
) -> DMatrix<f64> {
    let delay_steps = controller.loop_delay(simulation_delay);
    let p = &variant.plant;
    let (nx, nu) = (p.nx(), p.nu());
    let lay = controller.layout;
    let (du, moves) = (lay.committed, lay.moves());
    let law = controller.law.linear_part(lay);
    let kx = law.k.columns(lay.x(), lay.nx).into_owned();
    let kup = law.k.columns(lay.u_prev(), lay.nu).into_owned();
    let kc = law.k.columns(lay.committed_at(), du * nu).into_owned();
    let kalman = match &controller.estimator {
        Estimator::Kalman(k) => Some(k),
        Estimator::FullState => None,
    };
    // Limiters ignored: u_app = to_input (true) · to_actuator (controller's) · u_hold.
    let alloc = &variant.actuation.to_input * &controller.actuation.to_actuator;
    let nxe = if kalman.is_some() { nx } else { 0 };
    let (o_u, o_fifo) = (nx + nxe, nx + nxe + nu);
    let o_ring = o_fifo + delay_steps * nu;
    let nz = o_ring + du * nu;
    // The measured rows of the plant's and the estimator model's C and D.
    let measured = kalman.map(|k| {
        let (im, meas) = (&k.model, &k.measured);
        [
            DMatrix::from_fn(meas.len(), nx, |i, j| p.c[(meas[i], j)]),
            DMatrix::from_fn(meas.len(), nu, |i, j| p.d[(meas[i], j)]),
            DMatrix::from_fn(meas.len(), nx, |i, j| im.c[(meas[i], j)]),
            DMatrix::from_fn(meas.len(), nu, |i, j| im.d[(meas[i], j)]),
        ]
    });
    let mut m = DMatrix::zeros(nz, nz);
    for col in 0..nz {
        let mut z = DVector::zeros(nz);
        z[col] = 1.0;
        let mut x = z.rows(0, nx).into_owned();
        let mut xe = z.rows(nx, nxe).into_owned();
        let mut u_hold = z.rows(o_u, nu).into_owned();
        let mut fifo: Vec<DVector<f64>> =
            (0..delay_steps).map(|i| z.rows(o_fifo + i * nu, nu).into_owned()).collect();
        let mut ring: Vec<DVector<f64>> =
            (0..du).map(|i| z.rows(o_ring + i * nu, nu).into_owned()).collect();
        let mut schedule = DVector::zeros(moves * nu);
        for tick in 0..moves {
            for s in 0..controller.period_steps {
                if s == 0 {
                    if tick == 0 {
                        let est = if kalman.is_some() { &xe } else { &x };
                        let flat = DVector::from_iterator(
                            du * nu,
                            ring.iter().flat_map(|r| r.iter().copied()),
                        );
                        schedule = &kx * est + &kup * &u_hold + &kc * flat;
                    }
                    u_hold = schedule.rows(tick * nu, nu).into_owned();
                }
                let u_app = &alloc * &u_hold;
                let u_plant = if delay_steps == 0 {
                    u_app.clone()
                } else {
                    fifo.push(u_app.clone());
                    fifo.remove(0)
                };
                if s == 0 {
                    // A law compensating du periods feeds its estimator the command it applied
                    // du periods ago (what the plant receives when the delay is du periods).
                    let u_est = if du > 0 { ring[0].clone() } else { u_app.clone() };
                    if let (Some(k), Some([cm, dm, cmi, dmi])) = (kalman, &measured) {
                        let im = &k.model;
                        let y = cm * &x + dm * &u_plant;
                        let innov = y - cmi * &xe - dmi * &u_est;
                        xe = &im.a * &xe + &im.b * &u_est + &k.l * innov;
                    }
                    if du > 0 {
                        ring.remove(0);
                        ring.push(u_app.clone());
                    }
                }
                x = &p.a * &x + &p.b * &u_plant;
            }
        }
        let mut out = DVector::zeros(nz);
        out.rows_mut(0, nx).copy_from(&x);
        out.rows_mut(nx, nxe).copy_from(&xe);
        out.rows_mut(o_u, nu).copy_from(&u_hold);
        for (i, f) in fifo.iter().enumerate() {
            out.rows_mut(o_fifo + i * nu, nu).copy_from(f);
        }
        for (i, r) in ring.iter().enumerate() {
            out.rows_mut(o_ring + i * nu, nu).copy_from(r);
        }
        m.set_column(col, &out);
    }
    m
}

/// The loop's growth factor per controller period: the spectral radius of the monodromy
/// matrix, to the power 1/du for a law solved every du periods (so ρ < 1 is stability either
/// way and figures of laws with and without compensation compare); NaN if the eigenvalue
/// solver fails.
pub fn spectral_radius(variant: &Variant, controller: &Controller, simulation_delay: usize) -> f64 {
    let rho = linalg::spectral_radius(&monodromy(variant, controller, simulation_delay));
    match controller.layout.moves() {
        1 => rho,
        moves => rho.powf(1.0 / moves as f64),
    }
}
