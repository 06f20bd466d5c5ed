//! Rust mirrors of the WGSL structs the host fills, with explicit padding.
//!
//! Each struct has the name of its WGSL twin (`shaders/common.wgsl` or a kernel file), is
//! `#[repr(C)]` + [`bytemuck::Pod`], and uses only `u32` members, so one mirror serves the
//! f32 and the f64 module. WGSL's uniform layout rounds struct sizes up to 16 bytes; the
//! `_pad` members make that explicit rather than leaving it to chance. The test at the bottom
//! parses every composed module with naga (the version wgpu-core itself uses), validates it,
//! and compares every mirror's size and member offsets with naga's layout.

use bytemuck::{Pod, Zeroable};

/// `StepWindow` (common.wgsl): the slice of a run one dispatch advances.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct StepWindow {
    /// First step of this dispatch (index into the run's input signal).
    pub step_begin: u32,
    /// Steps this dispatch advances.
    pub step_count: u32,
    /// Steps of the whole run.
    pub total_steps: u32,
    /// Pads to 16 bytes.
    pub _pad: u32,
}

/// `LtiShape` (lti_step.wgsl): the lanes of one chunk and the system pool they read.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct LtiShape {
    /// Lanes in the chunk: the stride of the state and accumulator arrays.
    pub systems: u32,
    /// States per system.
    pub states: u32,
    /// Outputs per system.
    pub outputs: u32,
    /// Systems in the matrix buffers: their stride.
    pub pool_size: u32,
    /// Lane `s` of the chunk runs system `(pool_offset + s) mod pool_size`.
    pub pool_offset: u32,
    /// Pads to 32 bytes (uniform structs are multiples of 16).
    pub _pad0: u32,
    /// Padding.
    pub _pad1: u32,
    /// Padding.
    pub _pad2: u32,
}

/// `LtiParams` (lti_step.wgsl): the uniform of one `lti_step` dispatch.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct LtiParams {
    /// The chunk's shape.
    pub shape: LtiShape,
    /// This dispatch's steps.
    pub window: StepWindow,
}

/// `ClosedLoopParams` (closed_loop.wgsl): the uniform of one `closed_loop` dispatch — the
/// chunk's dimensions and the offsets of every section of its buffers (see the shader's
/// header for what each names). All `u32`; the host fills it once per chunk and changes only
/// `window` between dispatches.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct ClosedLoopParams {
    /// This dispatch's steps.
    pub window: StepWindow,
    /// `lanes` (see closed_loop.wgsl).
    pub lanes: u32,
    /// `nx` (see closed_loop.wgsl).
    pub nx: u32,
    /// `nu` (see closed_loop.wgsl).
    pub nu: u32,
    /// `nw` (see closed_loop.wgsl).
    pub nw: u32,
    /// `ny` (see closed_loop.wgsl).
    pub ny: u32,
    /// `na` (see closed_loop.wgsl).
    pub na: u32,
    /// `nm` (see closed_loop.wgsl).
    pub nm: u32,
    /// `nmet` (see closed_loop.wgsl).
    pub nmet: u32,
    /// `period` (see closed_loop.wgsl).
    pub period: u32,
    /// `delay` (see closed_loop.wgsl).
    pub delay: u32,
    /// `mixer` (see closed_loop.wgsl).
    pub mixer: u32,
    /// `zero_law` (see closed_loop.wgsl).
    pub zero_law: u32,
    /// `kalman` (see closed_loop.wgsl).
    pub kalman: u32,
    /// `n_refin` (see closed_loop.wgsl).
    pub n_refin: u32,
    /// `seg_s2` (see closed_loop.wgsl).
    pub seg_s2: u32,
    /// `seg_s3` (see closed_loop.wgsl).
    pub seg_s3: u32,
    /// `r_loops` (see closed_loop.wgsl).
    pub r_loops: u32,
    /// `loop_stride` (see closed_loop.wgsl).
    pub loop_stride: u32,
    /// Offset of a block in a loop record (`o_mx`).
    pub o_mx: u32,
    /// Offset of a block in a loop record (`o_my`).
    pub o_my: u32,
    /// Offset of a block in a loop record (`o_k`).
    pub o_k: u32,
    /// Offset of a block in a loop record (`o_k0`).
    pub o_k0: u32,
    /// Offset of a block in a loop record (`o_kex`).
    pub o_kex: u32,
    /// Offset of a block in a loop record (`o_key`).
    pub o_key: u32,
    /// Offset of a block in a loop record (`o_kel`).
    pub o_kel: u32,
    /// Offset of a block in a loop record (`o_alloc`).
    pub o_alloc: u32,
    /// Offset of a block in a loop record (`o_atrim`).
    pub o_atrim: u32,
    /// Offset of a block in a loop record (`o_dlo`).
    pub o_dlo: u32,
    /// Offset of a block in a loop record (`o_dhi`).
    pub o_dhi: u32,
    /// Offset of a block in a loop record (`o_lo`).
    pub o_lo: u32,
    /// Offset of a block in a loop record (`o_hi`).
    pub o_hi: u32,
    /// Offset of a block in a loop record (`o_back`).
    pub o_back: u32,
    /// Offset of a block in a loop record (`o_trim`).
    pub o_trim: u32,
    /// Offset of a block in a loop record (`o_rstep`).
    pub o_rstep: u32,
    /// Offset of a block in a loop record (`o_rfin`).
    pub o_rfin: u32,
    /// Offset of a block in a loop record (`o_ltol`).
    pub o_ltol: u32,
    /// First word of the `metrics` section of `words`.
    pub w_metrics: u32,
    /// First word of the `measured` section of `words`.
    pub w_measured: u32,
    /// First word of the `refin` section of `words`.
    pub w_refin: u32,
    /// First `state` slot of `macc`.
    pub s_macc: u32,
    /// First `state` slot of `track`.
    pub s_track: u32,
    /// First `state` slot of `x`.
    pub s_x: u32,
    /// First `state` slot of `xn`.
    pub s_xn: u32,
    /// First `state` slot of `xe`.
    pub s_xe: u32,
    /// First `state` slot of `xref`.
    pub s_xref: u32,
    /// First `state` slot of `w`.
    pub s_w: u32,
    /// First `state` slot of `uhold`.
    pub s_uhold: u32,
    /// First `state` slot of `unew`.
    pub s_unew: u32,
    /// First `state` slot of `acmd`.
    pub s_acmd: u32,
    /// First `state` slot of `a`.
    pub s_a: u32,
    /// First `state` slot of `adev`.
    pub s_adev: u32,
    /// First `state` slot of `uapp`.
    pub s_uapp: u32,
    /// First `state` slot of `fifo`.
    pub s_fifo: u32,
    /// First `state` slot of `uplant`.
    pub s_uplant: u32,
    /// First `state` slot of `y`.
    pub s_y: u32,
    /// First `state` slot of `pred`.
    pub s_pred: u32,
    /// First `state` slot of `innov`.
    pub s_innov: u32,
    /// First `state` slot of `v`.
    pub s_v: u32,
    /// First `state` slot of `ext`.
    pub s_ext: u32,
    /// First `state` slot of `turb`.
    pub s_turb: u32,
    /// First `state` slot of `sigma`.
    pub s_sigma: u32,
    /// First `state` slot of `scale`.
    pub s_scale: u32,
    /// First `state` slot of `mref`.
    pub s_mref: u32,
    /// First `state` slot of `tref`.
    pub s_tref: u32,
    /// First `state` slot of `tcoef`.
    pub s_tcoef: u32,
    /// First `state` slot of `nstd`: the sensor-noise standard deviation per output.
    pub s_nstd: u32,
    /// First `istate` slot of `alive`.
    pub i_alive: u32,
    /// First `istate` slot of `reason`.
    pub i_reason: u32,
    /// First `istate` slot of `stop_k`.
    pub i_stop_k: u32,
    /// First `istate` slot of `stop_sig`.
    pub i_stop_sig: u32,
    /// First `istate` slot of `limited`.
    pub i_limited: u32,
    /// First `istate` slot of `count`.
    pub i_count: u32,
    /// First `istate` slot of `sat`.
    pub i_sat: u32,
    /// First `istate` slot of `anysat`.
    pub i_anysat: u32,
    /// First `istate` slot of `atlim`.
    pub i_atlim: u32,
    /// First `istate` slot of `anyat`.
    pub i_anyat: u32,
    /// First `istate` slot of `macc`.
    pub i_macc: u32,
    /// First `istate` slot of `track`.
    pub i_track: u32,
    /// First `istate` slot of `loop`.
    pub i_loop: u32,
    /// First `istate` slot of `refnext`.
    pub i_refnext: u32,
    /// First `istate` slot of `refcount`.
    pub i_refcount: u32,
    /// First `istate` slot of `refw`.
    pub i_refw: u32,
    /// First `istate` slot of `refr`.
    pub i_refr: u32,
    /// First `istate` slot of `gust`: 0 when the lane has a gust (its pool samples hold
    /// every disturbance channel per step), `NONE` without.
    pub i_gust: u32,
    /// First `istate` slot of `gbegin`.
    pub i_gbegin: u32,
    /// First `istate` slot of `glen`.
    pub i_glen: u32,
    /// First `istate` slot of `groff`.
    pub i_groff: u32,
    /// `istate` slot of the turbulence field's depth D (its ring holds D + 1 values; NONE:
    /// no turbulence).
    pub i_tdepth: u32,
    /// First `istate` slot of `seed_lo`.
    pub i_seed_lo: u32,
    /// First `istate` slot of `seed_hi`.
    pub i_seed_hi: u32,
    /// First `istate` slot of `stream_lo`.
    pub i_stream_lo: u32,
    /// First `istate` slot of `stream_hi`.
    pub i_stream_hi: u32,
    /// First `istate` slot of `scale_until`.
    pub i_scale_until: u32,
    /// First `istate` slot of `noise`: 0 when the lane has sensor noise, `NONE` without.
    pub i_noise: u32,
    /// First `istate` slot of `nseed_lo`.
    pub i_nseed_lo: u32,
    /// First `istate` slot of `nseed_hi`.
    pub i_nseed_hi: u32,
    /// First `istate` slot of `nstream_lo` (the stream XOR `SensorNoise::STREAM_TAG`).
    pub i_nstream_lo: u32,
    /// First `istate` slot of `nstream_hi`.
    pub i_nstream_hi: u32,
    /// Future periods in the preview block (0: no preview).
    pub n_prev: u32,
    /// Committed moves du (0: no delay compensation).
    pub du: u32,
    /// Moves per solve, max(du, 1).
    pub moves: u32,
    /// Beyond a station's lead the preview holds the last covered value (1) or is zero (0).
    pub prev_hold: u32,
    /// First state slot of the preview (n_prev · nw).
    pub s_prev: u32,
    /// First state slot of the committed moves (du · nu).
    pub s_comm: u32,
    /// First state slot of the estimator's input (nu).
    pub s_uest: u32,
    /// First `istate` slot of the periods each channel's lead covers (nw; NONE: held).
    pub i_nlead: u32,
    /// A QP law (1) or not (0).
    pub qp: u32,
    /// The unconstrained shortcut is tried first (1).
    pub shortcut: u32,
    /// Rows of the unconstrained gain U (all moves).
    pub nmv: u32,
    /// Constraint rows of the QP.
    pub ncon: u32,
    /// Loop-record offset of U (nmv × nθ, row-major).
    pub o_ug: u32,
    /// Loop-record offset of G (ncon × nmv).
    pub o_g: u32,
    /// Loop-record offset of w (ncon).
    pub o_gw: u32,
    /// Loop-record offset of S (ncon × nθ).
    pub o_gs: u32,
    /// First state slot of θ (nθ).
    pub s_theta: u32,
    /// First state slot of m_u (nmv).
    pub s_mu: u32,
    /// `istate` slot of the lane's next step.
    pub i_k: u32,
    /// `istate` slot: parked for the host's QP solver (1).
    pub i_park: u32,
    /// `istate` slot: the parked lane's gather position.
    pub i_pslot: u32,
    /// `istate` total: steps served on the device by region 0.
    pub i_qunc: u32,
    /// `istate` total: steps served on the device by another region.
    pub i_qexp: u32,
    /// The partition is searched on the device (1).
    pub tab: u32,
    /// First region searched.
    pub t_first: u32,
    /// Regions of the partition.
    pub t_regions: u32,
    /// Root of the search tree (NONE: sequential search).
    pub t_root: u32,
    /// `words` offset of the row starts (regions + 1).
    pub w_trs: u32,
    /// `words` offset of the tree's nodes (direction, child 0, child 1).
    pub w_tnodes: u32,
    /// `words` offset of the leaf starts (leaves + 1).
    pub w_tleafs: u32,
    /// `words` offset of the leaf region lists.
    pub w_tleafr: u32,
    /// `reals` offset of the half-space normals (rows × nθ).
    pub r_ta: u32,
    /// `reals` offset of the half-space bounds.
    pub r_tb: u32,
    /// `reals` offset of the laws' gains ((region · nout + k) × nθ).
    pub r_tgain: u32,
    /// `reals` offset of the laws' offsets.
    pub r_toff: u32,
    /// `reals` offset of the box (lo, then hi).
    pub r_tbox: u32,
    /// `reals` offset of the tree's directions (nθ each).
    pub r_tdirs: u32,
    /// `reals` offset of the tree's node values.
    pub r_tvals: u32,
    /// First `istate` slot of each channel's turbulence delay behind the probe (nw; NONE:
    /// not a turbulence station).
    pub i_tdel: u32,
    /// First `state` slot of the turbulence ring: field index m at m mod (D + 1).
    pub s_tring: u32,
    /// Pads to a multiple of 16 bytes.
    pub _pad0: u32,
}

/// `ExplicitParams` (explicit_eval.wgsl): the uniform of one `explicit_eval` dispatch — the
/// chunk's points, the table's shape and the window of regions this dispatch searches.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct ExplicitParams {
    /// Points in the chunk: the stride of the θ and command arrays.
    pub points: u32,
    /// Length of θ.
    pub n_theta: u32,
    /// Commands per region law.
    pub nu: u32,
    /// Regions of the table.
    pub regions: u32,
    /// The search starts at this region (`PwaTable::locate_from`'s `first`).
    pub first: u32,
    /// First region this dispatch tests.
    pub region_begin: u32,
    /// One past the last region this dispatch tests.
    pub region_end: u32,
    /// The search tree's root (a node index, or `TREE_LEAF | leaf`), or `NO_TREE` for the
    /// sequential search.
    pub tree_root: u32,
    /// Where the tree's nodes (direction, child 0, child 1: three words each) start in the
    /// `row_start` words.
    pub w_nodes: u32,
    /// Where its leaf starts (leaves + 1) start in the `row_start` words.
    pub w_leaf_start: u32,
    /// Where its leaves' region lists start in the `row_start` words.
    pub w_leaf_regions: u32,
    /// Where its directions (n_theta reals each) start in `bounds`.
    pub r_dirs: u32,
    /// Where its node values start in `bounds`.
    pub r_values: u32,
    /// Pads to 64 bytes (uniform structs are multiples of 16).
    pub _pad0: u32,
    /// See `_pad0`.
    pub _pad1: u32,
    /// See `_pad0`.
    pub _pad2: u32,
}

/// Size and member offsets of one mirror, as Rust lays it out (for the naga comparison).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MirrorLayout {
    /// Struct name, identical in WGSL and Rust.
    pub name: &'static str,
    /// `size_of`.
    pub size: usize,
    /// `(member, offset_of)` in declaration order.
    pub members: Vec<(&'static str, usize)>,
}

/// Builds a [`MirrorLayout`] from a struct and its member list.
macro_rules! mirror {
    ($ty:ident { $($field:ident),* $(,)? }) => {
        MirrorLayout {
            name: stringify!($ty),
            size: std::mem::size_of::<$ty>(),
            members: vec![$((stringify!($field), std::mem::offset_of!($ty, $field))),*],
        }
    };
}

/// Every mirrored struct (the test checks each against naga; add new ones here).
pub fn mirrors() -> Vec<MirrorLayout> {
    vec![
        mirror!(StepWindow { step_begin, step_count, total_steps, _pad }),
        mirror!(LtiShape { systems, states, outputs, pool_size, pool_offset, _pad0, _pad1, _pad2 }),
        mirror!(LtiParams { shape, window }),
        mirror!(ExplicitParams {
            points,
            n_theta,
            nu,
            regions,
            first,
            region_begin,
            region_end,
            tree_root,
            w_nodes,
            w_leaf_start,
            w_leaf_regions,
            r_dirs,
            r_values,
            _pad0,
            _pad1,
            _pad2
        }),
        mirror!(ClosedLoopParams {
            window,
            lanes,
            nx,
            nu,
            nw,
            ny,
            na,
            nm,
            nmet,
            period,
            delay,
            mixer,
            zero_law,
            kalman,
            n_refin,
            seg_s2,
            seg_s3,
            r_loops,
            loop_stride,
            o_mx,
            o_my,
            o_k,
            o_k0,
            o_kex,
            o_key,
            o_kel,
            o_alloc,
            o_atrim,
            o_dlo,
            o_dhi,
            o_lo,
            o_hi,
            o_back,
            o_trim,
            o_rstep,
            o_rfin,
            o_ltol,
            w_metrics,
            w_measured,
            w_refin,
            s_macc,
            s_track,
            s_x,
            s_xn,
            s_xe,
            s_xref,
            s_w,
            s_uhold,
            s_unew,
            s_acmd,
            s_a,
            s_adev,
            s_uapp,
            s_fifo,
            s_uplant,
            s_y,
            s_pred,
            s_innov,
            s_v,
            s_ext,
            s_turb,
            s_sigma,
            s_scale,
            s_mref,
            s_tref,
            s_tcoef,
            s_nstd,
            i_alive,
            i_reason,
            i_stop_k,
            i_stop_sig,
            i_limited,
            i_count,
            i_sat,
            i_anysat,
            i_atlim,
            i_anyat,
            i_macc,
            i_track,
            i_loop,
            i_refnext,
            i_refcount,
            i_refw,
            i_refr,
            i_gust,
            i_gbegin,
            i_glen,
            i_groff,
            i_tdepth,
            i_seed_lo,
            i_seed_hi,
            i_stream_lo,
            i_stream_hi,
            i_scale_until,
            i_noise,
            i_nseed_lo,
            i_nseed_hi,
            i_nstream_lo,
            i_nstream_hi,
            n_prev,
            du,
            moves,
            prev_hold,
            s_prev,
            s_comm,
            s_uest,
            i_nlead,
            qp,
            shortcut,
            nmv,
            ncon,
            o_ug,
            o_g,
            o_gw,
            o_gs,
            s_theta,
            s_mu,
            i_k,
            i_park,
            i_pslot,
            i_qunc,
            i_qexp,
            tab,
            t_first,
            t_regions,
            t_root,
            w_trs,
            w_tnodes,
            w_tleafs,
            w_tleafr,
            r_ta,
            r_tb,
            r_tgain,
            r_toff,
            r_tbox,
            r_tdirs,
            r_tvals,
            i_tdel,
            s_tring,
            _pad0
        }),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::Precision;
    use crate::sim::gpu::context::Binding;
    use crate::sim::gpu::shader::{Kernel, MAX_OUTPUTS, MAX_STATES, WORKGROUP_SIZE, compose};
    use naga::valid::{Capabilities, ValidationFlags, Validator};

    /// Parses and validates `source` with the capabilities `precision` needs (f32 modules
    /// must validate *without* FLOAT64: they run on every adapter).
    fn validated(label: &str, precision: Precision, source: &str) -> naga::Module {
        let module = naga::front::wgsl::parse_str(source)
            .unwrap_or_else(|e| panic!("{label}: {}", e.emit_to_string(source)));
        let caps = match precision {
            Precision::F32 => Capabilities::empty(),
            Precision::F64 => Capabilities::FLOAT64,
        };
        if let Err(e) = Validator::new(ValidationFlags::all(), caps).validate(&module) {
            panic!("{label} ({precision:?}): {}", e.emit_to_string(source));
        }
        module
    }

    fn modules() -> Vec<(Kernel, Precision, naga::Module)> {
        let mut out = vec![];
        for kernel in Kernel::ALL {
            for precision in [Precision::F32, Precision::F64] {
                let m = validated(kernel.label(), precision, &kernel.module(precision));
                out.push((kernel, precision, m));
            }
        }
        out
    }

    /// The struct named `name` in `module`: (span, [(member, offset)]).
    fn naga_struct(module: &naga::Module, name: &str) -> Option<(u32, Vec<(String, u32)>)> {
        module.types.iter().find_map(|(_, ty)| match (&ty.name, &ty.inner) {
            (Some(n), naga::TypeInner::Struct { members, span }) if n == name => Some((
                *span,
                members.iter().map(|m| (m.name.clone().unwrap_or_default(), m.offset)).collect(),
            )),
            _ => None,
        })
    }

    fn u32_constant(module: &naga::Module, name: &str) -> Option<u32> {
        module.constants.iter().find_map(|(_, c)| {
            if c.name.as_deref() != Some(name) {
                return None;
            }
            match module.global_expressions[c.init] {
                naga::Expression::Literal(naga::Literal::U32(v)) => Some(v),
                _ => None,
            }
        })
    }

    #[test]
    fn every_shader_module_validates_and_mirrors_match_naga_layout() {
        let mods = modules();
        for mirror in mirrors() {
            // Each mirror must appear in at least one module, with the same layout in all.
            let mut seen = 0;
            for (kernel, precision, module) in &mods {
                let Some((span, members)) = naga_struct(module, mirror.name) else { continue };
                seen += 1;
                let at = format!("{} in {} ({precision:?})", mirror.name, kernel.label());
                assert_eq!(span as usize, mirror.size, "{at}: size");
                let rust: Vec<(String, usize)> =
                    mirror.members.iter().map(|(n, o)| (n.to_string(), *o)).collect();
                let wgsl: Vec<(String, usize)> =
                    members.into_iter().map(|(n, o)| (n, o as usize)).collect();
                assert_eq!(rust, wgsl, "{at}: members and offsets");
            }
            assert!(seen > 0, "{} is mirrored but no shader declares it", mirror.name);
        }
    }

    #[test]
    fn shader_constants_and_entry_points_match_the_host() {
        for (kernel, precision, module) in modules() {
            let at = format!("{} ({precision:?})", kernel.label());
            assert_eq!(u32_constant(&module, "WORKGROUP_SIZE"), Some(WORKGROUP_SIZE), "{at}");
            assert_eq!(u32_constant(&module, "MAX_STATES"), Some(MAX_STATES as u32), "{at}");
            assert_eq!(u32_constant(&module, "MAX_OUTPUTS"), Some(MAX_OUTPUTS as u32), "{at}");
            let ep = module.entry_points.iter().find(|e| e.name == kernel.label());
            let ep = ep.unwrap_or_else(|| panic!("{at}: no entry point named like the kernel"));
            assert_eq!(ep.stage, naga::ShaderStage::Compute, "{at}");
            assert_eq!(ep.workgroup_size, [WORKGROUP_SIZE, 1, 1], "{at}");
            if kernel == Kernel::ExplicitEval {
                use crate::sim::gpu::explicit::{NO_REGION, SEARCHING};
                assert_eq!(u32_constant(&module, "NO_REGION"), Some(NO_REGION), "{at}");
                assert_eq!(u32_constant(&module, "SEARCHING"), Some(SEARCHING), "{at}");
            }
        }
    }

    #[test]
    fn host_bind_group_layouts_match_the_shader_globals() {
        // The host declares every kernel's bind-group layout explicitly (no `layout: None`);
        // it must say exactly what the shader's globals are, binding by binding.
        for (kernel, precision, module) in modules() {
            let mut globals: Vec<(u32, Binding)> = module
                .global_variables
                .iter()
                .filter_map(|(_, g)| {
                    let rb = g.binding.as_ref()?;
                    assert_eq!(rb.group, 0, "{}: one bind group", kernel.label());
                    let kind = match g.space {
                        naga::AddressSpace::Uniform => Binding::Uniform,
                        naga::AddressSpace::Storage { access }
                            if access.contains(naga::StorageAccess::STORE) =>
                        {
                            Binding::Storage
                        }
                        naga::AddressSpace::Storage { .. } => Binding::ReadOnlyStorage,
                        other => panic!("{}: unexpected space {other:?}", kernel.label()),
                    };
                    Some((rb.binding, kind))
                })
                .collect();
            globals.sort_by_key(|(b, _)| *b);
            let host: Vec<(u32, Binding)> =
                kernel.bindings().iter().enumerate().map(|(i, b)| (i as u32, *b)).collect();
            assert_eq!(globals, host, "{} ({precision:?})", kernel.label());
        }
    }

    #[test]
    fn f64_modules_need_float64_and_f32_modules_do_not() {
        // The f64 module must be rejected without the capability (so a device without
        // SHADER_F64 is refused up front, not at dispatch), and a broken module must fail.
        let source = Kernel::LtiStep.module(Precision::F64);
        let module = naga::front::wgsl::parse_str(&source).expect("parses");
        let v = Validator::new(ValidationFlags::all(), Capabilities::empty()).validate(&module);
        assert!(v.is_err(), "f64 module validated without FLOAT64");
        let broken = compose(Precision::F32, "fn f() -> u32 { return 1.5; }");
        let parsed = naga::front::wgsl::parse_str(&broken);
        let rejected = parsed.map_or(true, |m| {
            Validator::new(ValidationFlags::all(), Capabilities::empty()).validate(&m).is_err()
        });
        assert!(rejected, "a mistyped module passed naga");
    }
}
