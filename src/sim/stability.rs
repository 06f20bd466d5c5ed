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
use crate::simd::{Isa, isa_flavours, run_isa};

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
    let mut job = MonodromyJob { variant, controller, simulation_delay, m: DMatrix::zeros(0, 0) };
    run_isa(Isa::best(), &monodromy_flavours::kernels(), &mut job);
    job.m
}

/// What [`monodromy`] builds from, and the matrix.
struct MonodromyJob<'a> {
    variant: &'a Variant,
    controller: &'a Controller,
    simulation_delay: usize,
    m: DMatrix<f64>,
}

isa_flavours!(monodromy_flavours, 'a, MonodromyJob<'a>, monodromy_of);

/// y = A x by nalgebra's `gemv` arithmetic (y = A₀ x₀, then y = Aⱼ xⱼ + y column by column),
/// the arithmetic of `&A * &x`, compiled into each ISA flavour of [`monodromy`].
#[inline(always)]
fn gemv(y: &mut DVector<f64>, a: &DMatrix<f64>, x: &DVector<f64>) {
    let n = a.nrows();
    let (y, x) = (y.as_mut_slice(), x.as_slice());
    if n == 0 {
        return;
    }
    if a.ncols() == 0 {
        y.fill(0.0);
        return;
    }
    for (j, col) in a.as_slice().chunks_exact(n).enumerate() {
        let xj = x[j];
        if j == 0 {
            for (yi, &aij) in y.iter_mut().zip(col) {
                *yi = aij * xj;
            }
        } else {
            for (yi, &aij) in y.iter_mut().zip(col) {
                *yi += aij * xj;
            }
        }
    }
}

/// The body of [`monodromy`].
#[inline(always)]
fn monodromy_of(job: &mut MonodromyJob<'_>) {
    let (variant, controller, simulation_delay) =
        (job.variant, job.controller, job.simulation_delay);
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
    // Every product below is `gemv` into a buffer kept across columns and steps (the
    // arithmetic of `&A * &x`, which is nalgebra's gemv into a new vector), and every sum and
    // difference the same element-wise operation in the same order as the expressions in
    // the comments: the matrix is the one those expressions give, bit for bit, with no
    // allocation per step. The delay line and the committed moves are rings (oldest at
    // `fifo_at`, `ring_at`).
    let zeros = |n: usize| DVector::<f64>::zeros(n);
    let (mut x, mut x_next, mut x_in) = (zeros(nx), zeros(nx), zeros(nx));
    let (mut xe, mut xe_next) = (zeros(nxe), zeros(nxe));
    let (mut xe_u, mut xe_l) = (zeros(nxe), zeros(nxe));
    let (mut u_hold, mut u_app) = (zeros(nu), zeros(nu));
    let mut fifo: Vec<DVector<f64>> = vec![zeros(nu); delay_steps];
    let mut ring: Vec<DVector<f64>> = vec![zeros(nu); du];
    let mut flat = zeros(du * nu);
    let (mut schedule, mut sched_u, mut sched_c) =
        (zeros(moves * nu), zeros(moves * nu), zeros(moves * nu));
    let nm = measured.as_ref().map_or(0, |[cm, ..]| cm.nrows());
    let (mut y, mut y_u, mut innov, mut pred) = (zeros(nm), zeros(nm), zeros(nm), zeros(nm));
    let mut u_plant = zeros(nu);
    let mut z = zeros(nz);
    let mut m = DMatrix::zeros(nz, nz);
    for col in 0..nz {
        // The loop state starts at the unit vector e_col, its parts laid out as the column.
        z.fill(0.0);
        z[col] = 1.0;
        x.copy_from(&z.rows(0, nx));
        xe.copy_from(&z.rows(nx, nxe));
        u_hold.copy_from(&z.rows(o_u, nu));
        for (i, f) in fifo.iter_mut().enumerate() {
            f.copy_from(&z.rows(o_fifo + i * nu, nu));
        }
        for (i, r) in ring.iter_mut().enumerate() {
            r.copy_from(&z.rows(o_ring + i * nu, nu));
        }
        let (mut fifo_at, mut ring_at) = (0, 0);
        for tick in 0..moves {
            for s in 0..controller.period_steps {
                if s == 0 {
                    if tick == 0 {
                        // schedule = kx est + kup u_hold + kc [ring, oldest first]
                        let est = if kalman.is_some() { &xe } else { &x };
                        for r in 0..du {
                            flat.rows_mut(r * nu, nu).copy_from(&ring[(ring_at + r) % du]);
                        }
                        gemv(&mut schedule, &kx, est);
                        gemv(&mut sched_u, &kup, &u_hold);
                        gemv(&mut sched_c, &kc, &flat);
                        schedule += &sched_u;
                        schedule += &sched_c;
                    }
                    u_hold.copy_from(&schedule.rows(tick * nu, nu));
                }
                // u_app = alloc u_hold; the delay line's oldest entry reaches the plant.
                gemv(&mut u_app, &alloc, &u_hold);
                if delay_steps == 0 {
                    u_plant.copy_from(&u_app);
                } else {
                    u_plant.copy_from(&fifo[fifo_at]);
                    fifo[fifo_at].copy_from(&u_app);
                    fifo_at = (fifo_at + 1) % delay_steps;
                }
                if s == 0 {
                    // A law compensating du periods feeds its estimator the command it applied
                    // du periods ago (what the plant receives when the delay is du periods).
                    let u_est = if du > 0 { &ring[ring_at] } else { &u_app };
                    if let (Some(k), Some([cm, dm, cmi, dmi])) = (kalman, &measured) {
                        // y = cm x + dm u_plant; innov = y − cmi x̂ − dmi u_est;
                        // x̂ = Ai x̂ + Bi u_est + L innov
                        let im = &k.model;
                        gemv(&mut y, cm, &x);
                        gemv(&mut y_u, dm, &u_plant);
                        y += &y_u;
                        gemv(&mut pred, cmi, &xe);
                        innov.copy_from(&y);
                        innov -= &pred;
                        gemv(&mut pred, dmi, u_est);
                        innov -= &pred;
                        gemv(&mut xe_next, &im.a, &xe);
                        gemv(&mut xe_u, &im.b, u_est);
                        gemv(&mut xe_l, &k.l, &innov);
                        xe_next += &xe_u;
                        xe_next += &xe_l;
                        std::mem::swap(&mut xe, &mut xe_next);
                    }
                    if du > 0 {
                        ring[ring_at].copy_from(&u_app);
                        ring_at = (ring_at + 1) % du;
                    }
                }
                // x = A x + B u_plant
                gemv(&mut x_next, &p.a, &x);
                gemv(&mut x_in, &p.b, &u_plant);
                x_next += &x_in;
                std::mem::swap(&mut x, &mut x_next);
            }
        }
        let mut out = m.column_mut(col);
        out.rows_mut(0, nx).copy_from(&x);
        out.rows_mut(nx, nxe).copy_from(&xe);
        out.rows_mut(o_u, nu).copy_from(&u_hold);
        for i in 0..delay_steps {
            out.rows_mut(o_fifo + i * nu, nu).copy_from(&fifo[(fifo_at + i) % delay_steps]);
        }
        for i in 0..du {
            out.rows_mut(o_ring + i * nu, nu).copy_from(&ring[(ring_at + i) % du]);
        }
    }
    job.m = m;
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gemv_is_nalgebras_product_bit_for_bit() {
        // Mixed magnitudes and signs, a −0 and a non-finite entry: every rounding and sign
        // of `&A * &x` must come out the same.
        let mut state = 11u64;
        let mut next = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 10f64.powi((state % 9) as i32)
        };
        let mut a = DMatrix::from_fn(7, 5, |_, _| next());
        a[(3, 2)] = -0.0;
        a[(6, 4)] = f64::INFINITY;
        let x = DVector::from_fn(5, |_, _| next());
        let mut y = DVector::from_element(7, 3.0);
        gemv(&mut y, &a, &x);
        let want = &a * &x;
        assert_eq!(
            y.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            want.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
        let mut none = DVector::from_element(7, 3.0);
        gemv(&mut none, &DMatrix::zeros(7, 0), &DVector::zeros(0));
        assert_eq!(none, DVector::zeros(7));
    }
}
