//! Which compiled variant of a hot loop runs: the instruction sets the Rust
//! kernels are compiled for (AVX-512, AVX2, the x86-64 baseline), and the
//! macro that compiles one method for each and picks one at run time.
//!
//! Every kernel compiled this way runs lane-independent loops without fused
//! multiply-adds, so all variants give the same bits (each kernel's tests
//! check that); only the speed differs.

/// Which compiled variant may run. All give the same bits.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// The widest the CPU has: AVX-512, else AVX2, else the baseline.
    Best,
    /// AVX2 at most.
    Avx2,
    /// The x86-64 baseline (SSE2).
    Baseline,
}

/// `multiversion!(pub fn name(&mut self: Type, arg: T, …) -> R = inner);`
/// defines `name(&mut self, arg: T, …, isa: Isa) -> R`, which runs the
/// `#[inline(always)]` method `inner(&mut self, arg, …)` compiled for the
/// widest instruction set that both `isa` and the CPU allow.
macro_rules! multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident(&mut self: $ty:ty $(, $arg:ident: $arg_ty:ty)*) $(-> $ret:ty)? = $inner:ident) => {
        $(#[$meta])*
        $vis fn $name(&mut self, $($arg: $arg_ty,)* isa: $crate::rl::isa::Isa) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                use $crate::rl::isa::Isa;
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512(this: &mut $ty $(, $arg: $arg_ty)*) $(-> $ret)? {
                    this.$inner($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                unsafe fn avx2(this: &mut $ty $(, $arg: $arg_ty)*) $(-> $ret)? {
                    this.$inner($($arg),*)
                }
                if isa == Isa::Best && std::arch::is_x86_feature_detected!("avx512f") {
                    // SAFETY: the CPU has AVX-512F, checked just above.
                    return unsafe { avx512(self $(, $arg)*) };
                }
                if isa != Isa::Baseline && std::arch::is_x86_feature_detected!("avx2") {
                    // SAFETY: the CPU has AVX2, checked just above.
                    return unsafe { avx2(self $(, $arg)*) };
                }
            }
            #[cfg(not(target_arch = "x86_64"))]
            let _ = isa;
            self.$inner($($arg),*)
        }
    };
}
pub(crate) use multiversion;
