//! The numeric signature of a training process: what decides libtorch's
//! floating-point results besides the inputs — the torch version, the
//! instruction sets ATen, oneDNN and MKL use, and the CPU. Two processes with
//! the same signature compute the same bits; a different CPU or a different
//! `ATEN_CPU_CAPABILITY` / `ONEDNN_MAX_CPU_ISA` / `MKL_CBWR` can change them.
//!
//! `dqn.numerics: portable` pins all three to their baseline before libtorch
//! loads (the worker re-executes itself with them set), so a run gives the
//! same numbers on any x86-64 CPU, at a cost in speed; `native` (the default)
//! takes what the machine and the caller's environment give.
use serde::{Deserialize, Serialize};

/// The torch that tch 0.26 is built against (scripts/requirements.txt).
pub const TORCH_VERSION: &str = "2.13.0";

/// The environment that pins libtorch's instruction sets in portable mode.
pub const PORTABLE_ENV: [(&str, &str); 3] = [
    ("ATEN_CPU_CAPABILITY", "default"),
    ("ONEDNN_MAX_CPU_ISA", "SSE41"),
    ("MKL_CBWR", "COMPATIBLE"),
];

/// Set to 1 to resume a run under a different signature anyway (recorded).
pub const ALLOW_MIXED_ENV: &str = "XFER_ALLOW_MIXED_NUMERICS";

/// How a run's floating point is set up.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Numerics {
    /// Whatever the machine and the environment give: fastest, numbers tied to the CPU.
    #[default]
    Native,
    /// Instruction sets pinned to the baseline: the same numbers on any x86-64 CPU.
    Portable,
}

impl Numerics {
    pub fn is_native(&self) -> bool {
        *self == Numerics::Native
    }

    /// Whether this process's environment already is what the mode needs.
    pub fn environment_is_set(self) -> bool {
        match self {
            Numerics::Native => true,
            Numerics::Portable => PORTABLE_ENV
                .iter()
                .all(|(k, v)| std::env::var(k).ok().as_deref() == Some(*v)),
        }
    }
}

fn cpu_flags_and_model() -> (Vec<String>, String) {
    let info = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let field = |name: &str| {
        info.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split(':').nth(1))
            .map(|s| s.trim().to_owned())
            .unwrap_or_default()
    };
    (
        field("flags")
            .split_whitespace()
            .map(str::to_owned)
            .collect(),
        field("model name"),
    )
}

/// This process's signature, e.g.
/// `torch 2.13.0, aten avx512, onednn avx512_core, mkl auto, cpu AMD EPYC`.
/// The instruction sets are the environment's caps where set, else the best
/// the CPU has (what libtorch then dispatches to).
pub fn signature() -> String {
    let (flags, model) = cpu_flags_and_model();
    let has = |f: &str| flags.iter().any(|x| x == f);
    let avx512 = ["avx512f", "avx512bw", "avx512vl", "avx512dq"]
        .iter()
        .all(|f| has(f));
    let avx2 = has("avx2") && has("fma");
    let env = |k: &str| {
        std::env::var(k)
            .ok()
            .filter(|v| !v.is_empty())
            .map(|v| v.to_ascii_lowercase())
    };
    let aten = env("ATEN_CPU_CAPABILITY").unwrap_or_else(|| {
        (if avx512 {
            "avx512"
        } else if avx2 {
            "avx2"
        } else {
            "default"
        })
        .to_owned()
    });
    let onednn = env("ONEDNN_MAX_CPU_ISA").unwrap_or_else(|| {
        (if avx512 {
            "avx512_core"
        } else if avx2 {
            "avx2"
        } else {
            "sse41"
        })
        .to_owned()
    });
    let mkl = env("MKL_CBWR").unwrap_or_else(|| "auto".to_owned());
    format!("torch {TORCH_VERSION}, aten {aten}, onednn {onednn}, mkl {mkl}, cpu {model}")
}

/// The part of a signature that decides the numbers: in portable mode the
/// CPU model does not (it is recorded, not compared).
pub fn comparable(signature: &str, mode: Numerics) -> &str {
    match mode {
        Numerics::Native => signature,
        Numerics::Portable => signature.split(", cpu ").next().unwrap_or(signature),
    }
}

/// What a training attempt does with a checkpoint it builds on (one it
/// resumes from, or the `init` weights of a fine-tune) that was written
/// under another signature than its own.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mixing {
    /// The same arithmetic (as far as `mode` compares): go on.
    Same,
    /// Different, and `XFER_ALLOW_MIXED_NUMERICS=1`: go on, and say so.
    Allowed,
    /// Different: refuse, naming both signatures.
    Refused,
}

/// Judges a checkpoint written under `recorded` used by a run of `mode`
/// under `own`; `allow` is whether `XFER_ALLOW_MIXED_NUMERICS=1` is set.
/// A resume and a fine-tune's initial weights are judged alike: either way
/// the run's numbers would come from two kinds of arithmetic. (An
/// evaluation is not judged: its decisions are xfer's own kernels, the same
/// bits under any signature.)
pub fn judge(recorded: &str, own: &str, mode: Numerics, allow: bool) -> Mixing {
    if comparable(recorded, mode) == comparable(own, mode) {
        Mixing::Same
    } else if allow {
        Mixing::Allowed
    } else {
        Mixing::Refused
    }
}

/// Whether this process's environment allows mixing (`XFER_ALLOW_MIXED_NUMERICS=1`).
pub fn mixing_allowed() -> bool {
    std::env::var(ALLOW_MIXED_ENV).ok().as_deref() == Some("1")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_of_other_arithmetic_is_refused_unless_allowed_and_portable_runs_ignore_the_cpu()
    {
        let native = "torch 2.13.0, aten avx2, onednn avx2, mkl auto, cpu AMD EPYC";
        let pinned = "torch 2.13.0, aten avx2, onednn avx2, mkl avx2, cpu AMD EPYC";
        assert_eq!(judge(native, native, Numerics::Native, false), Mixing::Same);
        assert_eq!(
            judge(native, pinned, Numerics::Native, false),
            Mixing::Refused
        );
        assert_eq!(
            judge(native, pinned, Numerics::Native, true),
            Mixing::Allowed
        );
        let (a, b) = (
            "torch 2.13.0, aten default, onednn sse41, mkl compatible, cpu AMD EPYC",
            "torch 2.13.0, aten default, onednn sse41, mkl compatible, cpu Intel Xeon",
        );
        assert_eq!(judge(a, b, Numerics::Portable, false), Mixing::Same);
        assert_eq!(judge(a, b, Numerics::Native, false), Mixing::Refused);
        // A portable run on a native run's weights: other instruction sets, whatever the CPU.
        assert_eq!(judge(native, a, Numerics::Portable, false), Mixing::Refused);
    }

    #[test]
    fn portable_signatures_compare_without_the_cpu() {
        let a = "torch 2.13.0, aten default, onednn sse41, mkl compatible, cpu AMD EPYC";
        let b = "torch 2.13.0, aten default, onednn sse41, mkl compatible, cpu Intel Xeon";
        assert_eq!(
            comparable(a, Numerics::Portable),
            comparable(b, Numerics::Portable)
        );
        assert_ne!(
            comparable(a, Numerics::Native),
            comparable(b, Numerics::Native)
        );
        assert!(signature().starts_with("torch 2.13.0, aten "));
    }
}
