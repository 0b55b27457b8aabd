//! Which compiled variant of a hot loop runs: the instruction sets the Rust
//! kernels are compiled for (AVX-512, AVX2, the x86-64 baseline), and the
//! macro that compiles one method for each and picks one at run time.
//!
//! Every kernel compiled this way runs lane-independent loops without fused
//! multiply-adds, so all variants give the same bits (`tests/isa.rs` checks
//! each kernel's, and reports a variant this CPU cannot run as ignored);
//! only the speed differs.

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

/// A compiled variant.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Variant {
    Avx512,
    Avx2,
    Baseline,
}

impl Variant {
    pub const ALL: [Variant; 3] = [Variant::Avx512, Variant::Avx2, Variant::Baseline];

    pub fn name(self) -> &'static str {
        match self {
            Variant::Avx512 => "avx512",
            Variant::Avx2 => "avx2",
            Variant::Baseline => "baseline",
        }
    }

    /// The CPU feature this variant needs (none for the baseline).
    pub fn feature(self) -> Option<&'static str> {
        match self {
            Variant::Avx512 => Some("avx512f"),
            Variant::Avx2 => Some("avx2"),
            Variant::Baseline => None,
        }
    }

    /// Whether this CPU can run it.
    pub fn available(self) -> bool {
        match self {
            #[cfg(target_arch = "x86_64")]
            Variant::Avx512 => std::arch::is_x86_feature_detected!("avx512f"),
            #[cfg(target_arch = "x86_64")]
            Variant::Avx2 => std::arch::is_x86_feature_detected!("avx2"),
            #[cfg(not(target_arch = "x86_64"))]
            Variant::Avx512 | Variant::Avx2 => false,
            Variant::Baseline => true,
        }
    }

    /// The `Isa` that picks this variant where the CPU has it.
    pub fn isa(self) -> Isa {
        match self {
            Variant::Avx512 => Isa::Best,
            Variant::Avx2 => Isa::Avx2,
            Variant::Baseline => Isa::Baseline,
        }
    }
}

impl Isa {
    /// The variant `self` runs on this CPU: the widest it allows that the
    /// CPU has. `multiversion!` dispatches on it.
    pub fn variant(self) -> Variant {
        let allowed: &[Variant] = match self {
            Isa::Best => &Variant::ALL,
            Isa::Avx2 => &Variant::ALL[1..],
            Isa::Baseline => &Variant::ALL[2..],
        };
        allowed
            .iter()
            .copied()
            .find(|v| v.available())
            .unwrap_or(Variant::Baseline)
    }
}

/// `multiversion!(pub fn name(&mut self: Type, arg: T, …) -> R = inner);`
/// defines `name(&mut self, arg: T, …, isa: Isa) -> R`, which runs the
/// `#[inline(always)]` method `inner(&mut self, arg, …)` compiled for
/// `isa.variant()`: the widest instruction set that both `isa` and the CPU
/// allow.
macro_rules! multiversion {
    ($(#[$meta:meta])* $vis:vis fn $name:ident(&mut self: $ty:ty $(, $arg:ident: $arg_ty:ty)*) $(-> $ret:ty)? = $inner:ident) => {
        $(#[$meta])*
        $vis fn $name(&mut self, $($arg: $arg_ty,)* isa: $crate::rl::isa::Isa) $(-> $ret)? {
            #[cfg(target_arch = "x86_64")]
            {
                use $crate::rl::isa::Variant;
                #[target_feature(enable = "avx512f")]
                unsafe fn avx512(this: &mut $ty $(, $arg: $arg_ty)*) $(-> $ret)? {
                    this.$inner($($arg),*)
                }
                #[target_feature(enable = "avx2")]
                unsafe fn avx2(this: &mut $ty $(, $arg: $arg_ty)*) $(-> $ret)? {
                    this.$inner($($arg),*)
                }
                match isa.variant() {
                    // SAFETY: `variant` picks AVX-512 only where the CPU has AVX-512F.
                    Variant::Avx512 => return unsafe { avx512(self $(, $arg)*) },
                    // SAFETY: `variant` picks AVX2 only where the CPU has it.
                    Variant::Avx2 => return unsafe { avx2(self $(, $arg)*) },
                    Variant::Baseline => {}
                }
            }
            #[cfg(not(target_arch = "x86_64"))]
            let _ = isa;
            self.$inner($($arg),*)
        }
    };
}
pub(crate) use multiversion;
