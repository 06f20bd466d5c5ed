//! Exact stability of a linear closed loop: the spectral radius of its monodromy matrix,
//! the linear map of the loop state over one controller period with limiters ignored.
//!
//! Loop state z = [x; x̂ (Kalman only); u_hold; delay line (d·nu)], in the order the CPU
//! step function updates them (see `cpu::closed_loop`): at the first step of a period the
//! law computes u_hold from θ (x̂ or x, and u_prev = u_hold), the estimator updates from the
//! measurement, then every step the held command enters the delay line and the plant.
//! Exogenous inputs (references, disturbances) do not affect stability and are zero here.

use nalgebra::{DMatrix, DVector};

use super::plan::Variant;
use crate::control::{Controller, Estimator};
use crate::linalg;

/// The monodromy matrix of `controller` closing `variant` with `delay_steps` of transport
/// delay.
pub fn monodromy(variant: &Variant, controller: &Controller, delay_steps: usize) -> DMatrix<f64> {
    let p = &variant.plant;
    let (nx, nu) = (p.nx(), p.nu());
    let law = controller.law.linear_part(controller.layout);
    let lay = controller.layout;
    let kx = law.k.columns(lay.x(), lay.nx).into_owned();
    let kup = law.k.columns(lay.u_prev(), lay.nu).into_owned();
    let kalman = match &controller.estimator {
        Estimator::Kalman(k) => Some(k),
        Estimator::FullState => None,
    };
    // Limiters ignored: u_app = to_input (true) · to_actuator (controller's) · u_hold.
    let alloc = &variant.actuation.to_input * &controller.actuation.to_actuator;
    let nxe = if kalman.is_some() { nx } else { 0 };
    let nz = nx + nxe + nu + delay_steps * nu;
    let mut m = DMatrix::zeros(nz, nz);
    for col in 0..nz {
        let mut z = DVector::zeros(nz);
        z[col] = 1.0;
        let mut x = z.rows(0, nx).into_owned();
        let mut xe = z.rows(nx, nxe).into_owned();
        let mut u_hold = z.rows(nx + nxe, nu).into_owned();
        let mut fifo: Vec<DVector<f64>> =
            (0..delay_steps).map(|i| z.rows(nx + nxe + nu + i * nu, nu).into_owned()).collect();
        for s in 0..controller.period_steps {
            if s == 0 {
                let est = if kalman.is_some() { &xe } else { &x };
                u_hold = &kx * est + &kup * &u_hold;
            }
            let u_app = &alloc * &u_hold;
            let u_plant = if delay_steps == 0 {
                u_app.clone()
            } else {
                fifo.push(u_app.clone());
                fifo.remove(0)
            };
            if s == 0
                && let Some(k) = kalman
            {
                let im = &k.model;
                let cm = DMatrix::from_fn(k.measured.len(), nx, |i, j| p.c[(k.measured[i], j)]);
                let dm = DMatrix::from_fn(k.measured.len(), nu, |i, j| p.d[(k.measured[i], j)]);
                let cmi = DMatrix::from_fn(k.measured.len(), nx, |i, j| im.c[(k.measured[i], j)]);
                let dmi = DMatrix::from_fn(k.measured.len(), nu, |i, j| im.d[(k.measured[i], j)]);
                let y = &cm * &x + &dm * &u_plant;
                let innov = y - &cmi * &xe - &dmi * &u_app;
                xe = &im.a * &xe + &im.b * &u_app + &k.l * innov;
            }
            x = &p.a * &x + &p.b * &u_plant;
        }
        let mut out = DVector::zeros(nz);
        out.rows_mut(0, nx).copy_from(&x);
        out.rows_mut(nx, nxe).copy_from(&xe);
        out.rows_mut(nx + nxe, nu).copy_from(&u_hold);
        for (i, f) in fifo.iter().enumerate() {
            out.rows_mut(nx + nxe + nu + i * nu, nu).copy_from(f);
        }
        m.set_column(col, &out);
    }
    m
}

/// Spectral radius of the monodromy matrix (NaN if the eigenvalue solver fails).
pub fn spectral_radius(variant: &Variant, controller: &Controller, delay_steps: usize) -> f64 {
    linalg::spectral_radius(&monodromy(variant, controller, delay_steps))
}
