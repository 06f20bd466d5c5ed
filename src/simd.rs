//! Run-time selection of the CPU kernels' instruction set, shared by the batched kernels
//! ([`crate::sim::cpu::batched`], [`crate::sim::cpu::lti`]) and the exact stability test
//! (the loop monodromy of [`crate::sim::stability`] and the eigenvalues of
//! [`crate::linalg::eigenvalues`]): each kernel is compiled once per flavour as a
//! `#[target_feature]` function, and [`run_isa`] calls the flavour the running CPU supports.
//! A flavour changes how wide the vectors are, never the arithmetic: Rust neither fuses a
//! multiply and an add nor reorders a sum unless the source says so, so the flavours of a
//! kernel give the same bits (the batched `f32` products fuse in every flavour alike).
//! The binary stays portable (no `target-cpu=native`); the only `unsafe` of the crate is the
//! call in [`run_isa`], after the feature check that created the [`Isa`].

/// Instruction-set choice, kept in its own module so that an AVX value can only come from a
/// successful run-time feature check (the safety argument of [`run_isa`] rests on this).
mod isa {
    /// Which compiled flavour of the kernels to run.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    #[cfg_attr(
        not(target_arch = "x86_64"),
        allow(dead_code, reason = "only x86-64 detects the AVX flavours")
    )]
    pub enum IsaKind {
        /// 512-bit vectors, `avx512f` + `fma`.
        Avx512,
        /// 256-bit vectors, `avx2` + `fma`.
        Avx2,
        /// Whatever the compilation target guarantees.
        Portable,
    }

    /// A kernel flavour verified to be supported by the running CPU.
    #[derive(Clone, Copy, Debug, PartialEq, Eq)]
    pub struct Isa(IsaKind);

    impl Isa {
        /// The flavour this `Isa` selects.
        pub fn kind(self) -> IsaKind {
            self.0
        }

        /// Short name for reports.
        pub fn name(self) -> &'static str {
            match self.0 {
                IsaKind::Avx512 => "avx512",
                IsaKind::Avx2 => "avx2",
                IsaKind::Portable => "portable",
            }
        }

        /// All flavours the running CPU supports, fastest first (portable always last).
        pub fn available() -> Vec<Isa> {
            let mut v = Vec::new();
            #[cfg(target_arch = "x86_64")]
            {
                if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma")
                {
                    v.push(Isa(IsaKind::Avx512));
                }
                if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
                    v.push(Isa(IsaKind::Avx2));
                }
            }
            v.push(Isa(IsaKind::Portable));
            v
        }

        /// The fastest flavour the running CPU supports.
        pub fn best() -> Isa {
            Self::available().first().copied().unwrap_or(Isa(IsaKind::Portable))
        }
    }
}

pub use isa::{Isa, IsaKind};

/// The kernel flavours of one element type, as function pointers.
pub struct IsaKernels<J> {
    /// Compiled with `avx512f,fma` enabled.
    #[cfg(target_arch = "x86_64")]
    pub avx512: unsafe fn(&mut J),
    /// Compiled with `avx2,fma` enabled.
    #[cfg(target_arch = "x86_64")]
    pub avx2: unsafe fn(&mut J),
    /// Compiled for the base target.
    pub portable: fn(&mut J),
}

/// Runs `job` with the flavour `isa` selects. The one place where `unsafe` is needed: calling a
/// `#[target_feature]` function is only sound on a CPU that has those features.
#[allow(unsafe_code, reason = "calls #[target_feature] kernels after run-time feature detection")]
pub fn run_isa<J>(isa: Isa, kernels: &IsaKernels<J>, job: &mut J) {
    match isa.kind() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: an `Isa` of kind `Avx512` is only created by `Isa::available` after
        // `is_x86_feature_detected!` confirmed `avx512f` and `fma`, and `kernels.avx512` is
        // always a function compiled with exactly `#[target_feature(enable = "avx512f,fma")]`
        // (every constructor — `lti`'s kernels and [`isa_flavours`], which builds the others —
        // takes it from a function declared with that attribute). It takes only safe
        // references.
        IsaKind::Avx512 => unsafe { (kernels.avx512)(job) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above, for `avx2` + `fma` and `kernels.avx2`.
        IsaKind::Avx2 => unsafe { (kernels.avx2)(job) },
        #[cfg(not(target_arch = "x86_64"))]
        IsaKind::Avx512 | IsaKind::Avx2 => (kernels.portable)(job),
        IsaKind::Portable => (kernels.portable)(job),
    }
}

/// `mod $name` with `kernels()`: the [`IsaKernels`] of `$body` (a function of `&mut $job`,
/// which should be `#[inline(always)]` so that each flavour compiles all of it for its ISA),
/// with the job's lifetime, if it has one, named first: `isa_flavours!(m, 'a, Job<'a>, f)`.
macro_rules! isa_flavours {
    ($name:ident, $lt:lifetime, $job:ty, $body:expr) => {
        isa_flavours!(@ $name, [$lt], $job, $body);
    };
    ($name:ident, $job:ty, $body:expr) => {
        isa_flavours!(@ $name, [], $job, $body);
    };
    (@ $name:ident, [$($lt:lifetime)?], $job:ty, $body:expr) => {
        mod $name {
            use super::*;

            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx512f,fma")]
            fn avx512$(<$lt>)?(job: &mut $job) {
                ($body)(job)
            }

            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = "avx2,fma")]
            fn avx2$(<$lt>)?(job: &mut $job) {
                ($body)(job)
            }

            fn portable$(<$lt>)?(job: &mut $job) {
                ($body)(job)
            }

            pub(super) fn kernels$(<$lt>)?() -> $crate::simd::IsaKernels<$job> {
                $crate::simd::IsaKernels {
                    #[cfg(target_arch = "x86_64")]
                    avx512,
                    #[cfg(target_arch = "x86_64")]
                    avx2,
                    portable,
                }
            }
        }
    };
}
pub(crate) use isa_flavours;
