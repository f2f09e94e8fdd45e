//! The instruction-set level the map's hot loops run at.
//!
//! The tracer's lock-step lanes and the update pass are plain Rust written
//! so that the compiler vectorises them. Built for the x86-64 baseline
//! (SSE2) they are 128 bits wide and LLVM has to emulate the 64-bit
//! multiplies and compares they use; this module compiles the same source a
//! second and a third time for x86-64-v3 (AVX2) and x86-64-v4 (AVX-512) and
//! picks, once per process, the widest level the CPU has. One source, one
//! arithmetic: integer operations and IEEE operations without contraction
//! give the same bits at any vector width, so the map's content does not
//! depend on the pick (the equivalence tests run every level this CPU has
//! against the frozen reference). Other architectures run their baseline
//! build (aarch64's is NEON).

use std::sync::OnceLock;

/// An instruction-set level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub(crate) enum Isa {
    /// What the target was compiled for (SSE2 on x86-64, NEON on aarch64).
    Baseline,
    /// x86-64-v3: AVX2, FMA, BMI1/2, LZCNT, MOVBE.
    X86V3,
    /// x86-64-v4: v3 plus AVX-512 F, BW, CD, DQ, VL.
    X86V4,
}

impl Isa {
    /// Its name, for benchmark reports.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Isa::Baseline => "baseline",
            Isa::X86V3 => "x86-64-v3 (AVX2)",
            Isa::X86V4 => "x86-64-v4 (AVX-512)",
        }
    }

    /// The levels this CPU can run, lowest first.
    #[cfg(test)]
    pub(crate) fn available() -> Vec<Isa> {
        [Isa::Baseline, Isa::X86V3, Isa::X86V4]
            .into_iter()
            .filter(|&isa| isa <= detected())
            .collect()
    }
}

/// The widest level this CPU has (detected once).
pub(crate) fn detected() -> Isa {
    static DETECTED: OnceLock<Isa> = OnceLock::new();
    *DETECTED.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            let v3 = has!("avx2")
                && has!("fma")
                && has!("bmi1")
                && has!("bmi2")
                && has!("lzcnt")
                && has!("movbe");
            let v4 = v3
                && has!("avx512f")
                && has!("avx512bw")
                && has!("avx512cd")
                && has!("avx512dq")
                && has!("avx512vl");
            if v4 {
                return Isa::X86V4;
            }
            if v3 {
                return Isa::X86V3;
            }
        }
        Isa::Baseline
    })
}

#[cfg(test)]
thread_local! {
    /// A level a test forces on this thread (at most [`detected`]).
    static FORCED: std::cell::Cell<Option<Isa>> = const { std::cell::Cell::new(None) };
}

/// Runs `f` with the hot loops at `isa` on this thread (tests only).
#[cfg(test)]
pub(crate) fn forced<T>(isa: Isa, f: impl FnOnce() -> T) -> T {
    assert!(isa <= detected(), "{isa:?} is not available on this CPU");
    FORCED.with(|c| c.set(Some(isa)));
    let out = f();
    FORCED.with(|c| c.set(None));
    out
}

/// The level the hot loops use now.
pub(crate) fn current() -> Isa {
    #[cfg(test)]
    if let Some(isa) = FORCED.with(std::cell::Cell::get) {
        return isa;
    }
    detected()
}

/// A hot loop. `run` must be `#[inline(always)]`, and so must everything
/// it calls that should be vectorised: code is compiled for the level of
/// the function it is inlined into.
pub(crate) trait Kernel {
    type Output;
    fn run(self) -> Self::Output;
}

/// Runs `kernel` compiled for the [`current`] level.
#[inline]
pub(crate) fn dispatch<K: Kernel>(kernel: K) -> K::Output {
    match current() {
        #[cfg(target_arch = "x86_64")]
        Isa::X86V4 => {
            #[allow(unsafe_code)]
            // SAFETY: `run_x86_v4` needs exactly the features `detected`
            // found on this CPU for `X86V4` (and `forced` only lowers it).
            unsafe {
                run_x86_v4(kernel)
            }
        }
        #[cfg(target_arch = "x86_64")]
        Isa::X86V3 => {
            #[allow(unsafe_code)]
            // SAFETY: as above, for the `X86V3` features.
            unsafe {
                run_x86_v3(kernel)
            }
        }
        _ => kernel.run(),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma,bmi1,bmi2,lzcnt,movbe")]
fn run_x86_v3<K: Kernel>(kernel: K) -> K::Output {
    kernel.run()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(
    enable = "avx2,fma,bmi1,bmi2,lzcnt,movbe,avx512f,avx512bw,avx512cd,avx512dq,avx512vl"
)]
fn run_x86_v4<K: Kernel>(kernel: K) -> K::Output {
    kernel.run()
}
