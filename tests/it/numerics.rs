//! Results that do not depend on the node: each checkpoint records the
//! numeric signature it was made under; resuming under another one is
//! refused unless allowed (and then recorded); a portable run gives the same
//! bits whatever the caller's environment sets. Real binary, SUMO, libtorch.
use crate::common;
use std::path::Path;
use std::process::Output;

/// What a newer node, or a user's shell, might set: AVX2 everywhere.
const PINNED: [(&str, &str); 3] = [
    ("ATEN_CPU_CAPABILITY", "avx2"),
    ("ONEDNN_MAX_CPU_ISA", "AVX2"),
    ("MKL_CBWR", "AVX2"),
];
const CLEAN: [&str; 4] = [
    "ATEN_CPU_CAPABILITY",
    "ONEDNN_MAX_CPU_ISA",
    "MKL_CBWR",
    "XFER_ALLOW_MIXED_NUMERICS",
];

fn spec(iterations: u64, numerics: &str) -> String {
    format!("tasks: [right]\ndefaults:\n  dqn: {{ eval_every: 0, replay_capacity: 1000, numerics: {numerics} }}\n  train: {{ checkpoint_every: 50 }}\nstages:\n  scratch:\n    train: {{ task: right, iterations: {iterations} }}\n")
}

fn run(dir: &Path, env: &[(&str, &str)]) -> Output {
    let mut c = common::xfer(dir);
    c.args(["run", "spec.yaml", "--db", "x.sqlite"]);
    for k in CLEAN {
        c.env_remove(k);
    }
    c.envs(env.iter().copied());
    c.output().unwrap()
}

#[test]
fn a_run_started_natively_and_resumed_under_pinned_instruction_sets_is_refused_unless_allowed() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("spec.yaml"), spec(50, "native")).unwrap();
    let out = run(dir.path(), &[]);
    common::succeeded(&out);
    // The budget is raised; the run resumes from its 50 checkpoint on "another node".
    std::fs::write(dir.path().join("spec.yaml"), spec(100, "native")).unwrap();
    let out = run(dir.path(), &PINNED);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("was written under")
            && err.contains("aten avx2")
            && err.contains("numerics: portable"),
        "{err}"
    );
    let out = run(
        dir.path(),
        &[
            PINNED[0],
            PINNED[1],
            PINNED[2],
            ("XFER_ALLOW_MIXED_NUMERICS", "1"),
        ],
    );
    common::succeeded(&out);
    let sigs = common::sql(
        dir.path(),
        "x.sqlite",
        "SELECT COUNT(DISTINCT numerics) FROM checkpoints",
    );
    assert_eq!(
        sigs.lines().nth(1),
        Some("2"),
        "each checkpoint keeps its own signature: {sigs}"
    );
}

#[test]
fn a_portable_run_is_bit_identical_whatever_the_callers_environment_sets() {
    let q = "SELECT iteration, sha256, numerics FROM checkpoints ORDER BY iteration";
    let mut got = Vec::new();
    for env in [&[][..], &PINNED[..]] {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("spec.yaml"), spec(100, "portable")).unwrap();
        let out = run(dir.path(), env);
        common::succeeded(&out);
        got.push(common::sql(dir.path(), "x.sqlite", q));
    }
    assert_eq!(got[0], got[1]);
    assert!(
        got[0].contains("aten default, onednn sse41, mkl compatible"),
        "{}",
        got[0]
    );
}
