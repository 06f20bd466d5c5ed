//! Signal histories for figures, with bounded memory: a run records at most
//! [`MAX_POINTS`] points per signal whatever its length. Short runs are kept step by step;
//! longer ones are cut into buckets of whole steps and each bucket keeps its minimum and
//! maximum in time order, so peaks survive decimation and a plot drawn through the points
//! covers exactly the band the signal swept.

/// Most points kept per signal.
pub const MAX_POINTS: usize = 4000;

/// Recorded signal histories of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectory {
    /// Simulation steps per bucket (1: every step kept, and `time_s[i][k]` is step k).
    pub stride: usize,
    /// Times of the points of each signal (s).
    pub time_s: Vec<Vec<f64>>,
    /// Values of each signal, in `Plan::signals` order.
    pub signals: Vec<Vec<f64>>,
}

impl Trajectory {
    /// Heap bytes held.
    pub fn heap_bytes(&self) -> usize {
        let n: usize = self.time_s.iter().chain(&self.signals).map(Vec::capacity).sum();
        8 * n
    }
}

#[derive(Debug, Clone, Copy)]
struct Bucket {
    t_min: f64,
    v_min: f64,
    t_max: f64,
    v_max: f64,
}

/// Records the first `steps` steps of a run into a [`Trajectory`].
#[derive(Debug, Clone)]
pub struct Recorder {
    steps: usize,
    stride: usize,
    buckets: Vec<Option<Bucket>>,
    out: Trajectory,
}

impl Recorder {
    /// A recorder of `signals` signals over the first `steps` steps.
    pub fn new(signals: usize, steps: usize) -> Self {
        let stride = if steps <= MAX_POINTS { 1 } else { steps.div_ceil(MAX_POINTS / 2) };
        let cap = if stride == 1 { steps } else { 2 * steps.div_ceil(stride) };
        Recorder {
            steps,
            stride,
            buckets: vec![None; signals],
            out: Trajectory {
                stride,
                time_s: vec![Vec::with_capacity(cap); signals],
                signals: vec![Vec::with_capacity(cap); signals],
            },
        }
    }

    /// Adds step `k` at time `t` (steps at or beyond the recorded span are ignored).
    pub fn push(&mut self, k: usize, t: f64, values: &[f64]) {
        if k >= self.steps {
            return;
        }
        if self.stride == 1 {
            for (i, v) in values.iter().enumerate() {
                self.out.time_s[i].push(t);
                self.out.signals[i].push(*v);
            }
            return;
        }
        for (i, &v) in values.iter().enumerate() {
            let b =
                self.buckets[i].get_or_insert(Bucket { t_min: t, v_min: v, t_max: t, v_max: v });
            // `!(a >= b)` keeps a NaN visible as a minimum.
            if !(v >= b.v_min) {
                (b.t_min, b.v_min) = (t, v);
            }
            if v > b.v_max {
                (b.t_max, b.v_max) = (t, v);
            }
        }
        if (k + 1).is_multiple_of(self.stride) || k + 1 == self.steps {
            self.flush();
        }
    }

    fn flush(&mut self) {
        for (i, b) in self.buckets.iter_mut().enumerate() {
            if let Some(b) = b.take() {
                let (t, s) = (&mut self.out.time_s[i], &mut self.out.signals[i]);
                if b.t_min <= b.t_max {
                    t.extend([b.t_min, b.t_max]);
                    s.extend([b.v_min, b.v_max]);
                } else {
                    t.extend([b.t_max, b.t_min]);
                    s.extend([b.v_max, b.v_min]);
                }
            }
        }
    }

    /// The recorded histories (a run that stopped early ends where it stopped).
    pub fn finish(mut self) -> Trajectory {
        self.flush();
        self.out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_runs_are_kept_step_by_step() {
        let mut r = Recorder::new(1, 10);
        for k in 0..12 {
            r.push(k, k as f64, &[k as f64 * 2.0]);
        }
        let t = r.finish();
        assert_eq!(t.stride, 1);
        assert_eq!(t.signals[0], (0..10).map(|k| k as f64 * 2.0).collect::<Vec<_>>());
    }

    #[test]
    fn long_runs_keep_each_buckets_extremes_in_time_order_within_the_bound() {
        let steps = 1_000_003;
        let mut r = Recorder::new(2, steps);
        for k in 0..steps {
            let t = k as f64 * 1e-3;
            // A single spike at k = 500 001 must survive decimation.
            let spike = if k == 500_001 { 7.0 } else { 0.0 };
            r.push(k, t, &[(t * 3.0).sin() + spike, -(k as f64)]);
        }
        let t = r.finish();
        assert!(t.signals[0].len() <= MAX_POINTS && t.time_s[0].len() == t.signals[0].len());
        let peak = t.signals[0].iter().copied().fold(f64::NEG_INFINITY, f64::max);
        assert!((peak - (500.001f64 * 3.0).sin() - 7.0).abs() < 1e-12, "{peak}");
        assert!(t.time_s[0].windows(2).all(|w| w[0] <= w[1]), "points in time order");
        // A monotone signal keeps its ends.
        assert_eq!(t.signals[1].first().copied(), Some(0.0));
        assert_eq!(t.signals[1].last().copied(), Some(-(steps as f64 - 1.0)));
    }
}
