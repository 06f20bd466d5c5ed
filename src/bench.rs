//! TEMPORARY placeholder: the LTI benchmark (replaced before commit).
#![allow(missing_docs)]
pub struct LtiBenchConfig {
    pub states: usize,
    pub samples: usize,
    pub steps: usize,
    pub f32: bool,
    pub seed: u64,
}
pub fn run_lti_bench(_cfg: &LtiBenchConfig) -> serde_json::Value {
    serde_json::json!({})
}
