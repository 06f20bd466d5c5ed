//! Statistics of Monte Carlo results: summaries, exact failure-probability bounds and rank
//! sensitivities.
//!
//! Every function here is deterministic (sequential loops in input order, total-order sorts)
//! and skips non-finite values, reporting how many it skipped, because a diverged simulation
//! shows up as NaN or infinity and must be counted, not averaged.
//!
//! * [`mod@quantile`]: numpy-compatible linear quantiles and the finite/sorted filter.
//! * [`mod@moments`]: mean, sample standard deviation (ddof = 1), min, max.
//! * [`summary`]: [`MetricSummary`] of one metric, with the worst sample's index.
//! * [`binomial`]: Clopper–Pearson intervals and zero-failure sample sizes.
//! * [`correlation`]: Spearman rank correlation with average ranks for ties.
//! * [`special`]: log-gamma, log-beta and the regularized incomplete beta function.

pub mod binomial;
pub mod correlation;
pub mod moments;
pub mod quantile;
pub mod special;
pub mod summary;

pub use binomial::{clopper_pearson, clopper_pearson_upper, samples_needed};
pub use correlation::{average_ranks, pearson, spearman};
pub use moments::{Moments, moments};
pub use quantile::{FiniteSorted, count_non_finite, quantile, quantile_sorted};
pub use special::{inverse_regularized_incomplete_beta, regularized_incomplete_beta};
pub use summary::{MetricSummary, Worst, summarise};
