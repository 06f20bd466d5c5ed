//! Splitting a batch of lanes into chunks that fit the device: every per-lane buffer within
//! the storage-binding and buffer-size limits, the grid within the workgroups-per-dimension
//! limit, the chunk's memory within a budget. A batch larger than the device is split, never
//! refused; only a single lane too large for a binding is an error.

use std::ops::Range;

use super::GpuError;
use super::context::DeviceLimits;
use super::shader::WORKGROUP_SIZE;

/// The limits one chunk must respect.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ChunkLimits {
    /// Largest buffer binding, bytes (the device's storage-binding limit).
    pub max_binding_bytes: u64,
    /// Largest buffer, bytes.
    pub max_buffer_bytes: u64,
    /// Largest number of lanes one dispatch can cover (workgroups per dimension × size).
    pub max_dispatch_lanes: u64,
    /// Budget for all of a chunk's per-lane buffers together, bytes.
    pub max_chunk_bytes: u64,
    /// An explicit cap on lanes per chunk (tests force tiny chunks with it).
    pub max_lanes: Option<usize>,
}

impl ChunkLimits {
    /// The limits of `device` with a memory budget of `max_chunk_bytes` per chunk.
    pub fn for_device(
        device: &DeviceLimits,
        max_chunk_bytes: u64,
        max_lanes: Option<usize>,
    ) -> Self {
        ChunkLimits {
            max_binding_bytes: device.max_storage_buffer_binding_size,
            max_buffer_bytes: device.max_buffer_size,
            max_dispatch_lanes: u64::from(device.max_compute_workgroups_per_dimension)
                * u64::from(WORKGROUP_SIZE),
            max_chunk_bytes,
            max_lanes,
        }
    }
}

/// Lanes per chunk for buffers of `per_lane_bytes[i]` bytes per lane each (the largest count
/// that satisfies every limit), or an error naming the buffer when a single lane does not fit.
pub fn lanes_per_chunk(
    per_lane_bytes: &[(&str, u64)],
    limits: &ChunkLimits,
) -> Result<usize, GpuError> {
    let binding = limits.max_binding_bytes.min(limits.max_buffer_bytes);
    let mut lanes = limits.max_dispatch_lanes;
    for &(name, bytes) in per_lane_bytes {
        if bytes == 0 {
            continue;
        }
        if bytes > binding {
            return Err(GpuError::Unsupported(format!(
                "one lane's `{name}` needs {bytes} bytes, over the device's {binding}-byte buffer binding limit"
            )));
        }
        lanes = lanes.min(binding / bytes);
    }
    let total: u64 = per_lane_bytes.iter().map(|(_, b)| b).sum();
    if let Some(per_budget) = limits.max_chunk_bytes.checked_div(total) {
        // The budget never cuts a chunk below one lane: that lane already fits the bindings.
        lanes = lanes.min(per_budget.max(1));
    }
    if let Some(cap) = limits.max_lanes {
        lanes = lanes.min(cap.max(1) as u64);
    }
    Ok(usize::try_from(lanes.max(1)).unwrap_or(usize::MAX))
}

/// `0..total` in consecutive ranges of at most `per_chunk` (none when `total` is 0).
pub fn chunks(total: usize, per_chunk: usize) -> impl Iterator<Item = Range<usize>> {
    let step = per_chunk.max(1);
    (0..total).step_by(step).map(move |start| start..(start + step).min(total))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn limits(binding: u64) -> ChunkLimits {
        ChunkLimits {
            max_binding_bytes: binding,
            max_buffer_bytes: 1 << 40,
            max_dispatch_lanes: 65535 * 64,
            max_chunk_bytes: 1 << 40,
            max_lanes: None,
        }
    }

    #[test]
    fn largest_buffer_decides_and_budget_and_cap_apply() {
        // A: 96² f64 = 73 728 bytes per lane in a 128 MiB binding → 1820 lanes.
        let a = 96 * 96 * 8;
        let bufs = [("a", a), ("state", 96 * 8)];
        assert_eq!(lanes_per_chunk(&bufs, &limits(128 << 20)), Ok((128 << 20) / a as usize));
        let mut l = limits(1 << 40);
        assert_eq!(lanes_per_chunk(&bufs, &l), Ok(65535 * 64), "the grid limit");
        l.max_chunk_bytes = 10 * (a + 96 * 8);
        assert_eq!(lanes_per_chunk(&bufs, &l), Ok(10), "the memory budget");
        l.max_lanes = Some(3);
        assert_eq!(lanes_per_chunk(&bufs, &l), Ok(3), "the explicit cap");
        l.max_chunk_bytes = 1;
        l.max_lanes = None;
        assert_eq!(lanes_per_chunk(&bufs, &l), Ok(1), "never below one lane");
    }

    #[test]
    fn one_lane_over_a_binding_is_refused_with_the_buffer_named() {
        let e = lanes_per_chunk(&[("a", 1000)], &limits(999));
        assert!(matches!(e, Err(GpuError::Unsupported(m)) if m.contains("`a`")));
    }

    #[test]
    fn chunks_cover_the_batch_in_order() {
        let c: Vec<_> = chunks(10, 4).collect();
        assert_eq!(c, vec![0..4, 4..8, 8..10]);
        assert_eq!(chunks(0, 4).count(), 0);
        assert_eq!(chunks(3, 0).collect::<Vec<_>>(), vec![0..1, 1..2, 2..3]);
    }
}
