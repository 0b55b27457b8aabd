//! The DQN on real SUMO and real libtorch, with tiny budgets; and the
//! direction of the imports between `src/rl/`'s modules.
use crate::common;
use std::path::Path;

use xfer::rl::checkpoint::{self, CheckpointError};
use xfer::rl::config::DqnConfig;
use xfer::rl::dqn::{evaluate, Trainer};
use xfer::rl::train::{self, TrainRequest};
use xfer::rng::Rng;
use xfer::sim::policy::Random;
use xfer::sim::{rollout, Action, Intersection, SimParams, SumoTask, Task};

fn request(dir: &Path, iterations: u64, eval_every: u64) -> TrainRequest {
    TrainRequest {
        task: Task::Sumo(SumoTask::Right),
        curve_on: Vec::new(),
        sim: SimParams::default(),
        config: DqnConfig {
            eval_every,
            eval_episodes: 5,
            replay_capacity: 500,
            ..DqnConfig::default()
        },
        seed: 11,
        iterations,
        out: dir.to_owned(),
        init: None,
        checkpoint_every: 10,
        extra_checkpoints: Default::default(),
        stop: None,
    }
}

fn run(req: &TrainRequest) -> Trainer {
    let mut env = xfer::sim::open(&req.task, req.sim.clone()).unwrap();
    train::train(req, env.as_mut(), |_| {}).unwrap()
}

#[test]
fn actions_map_to_the_five_q_outputs() {
    assert_eq!(
        Action::ALL,
        [
            Action::Go,
            Action::Wait(1),
            Action::Wait(2),
            Action::Wait(4),
            Action::Wait(8)
        ]
    );
    for (i, a) in Action::ALL.iter().enumerate() {
        assert_eq!(Action::from_index(i), Some(*a));
        assert_eq!(a.index(), Some(i));
    }
    assert_eq!(Action::from_index(5), None);
}

#[test]
fn resumed_training_equals_a_straight_run_bit_for_bit() {
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    let straight = run(&request(a.path(), 40, 20));
    // Stop at 20, then the same command to 40 resumes from the checkpoint.
    run(&request(b.path(), 20, 20));
    let resumed = run(&request(b.path(), 40, 20));
    assert!(
        straight.same_state(&resumed),
        "resume diverged from the straight run"
    );
    assert_eq!(straight.curve, resumed.curve);
    // Evaluations draw from streams of their own: a run without them ends the same.
    let quiet = run(&request(c.path(), 40, 0));
    assert_eq!(
        straight.net.export(),
        quiet.net.export(),
        "evaluation disturbed training"
    );
    assert!(straight.replay == quiet.replay && straight.sampler == quiet.sampler);
    // The 20-iteration checkpoint of the 40-iteration run is the 20-iteration run.
    let (at20, _) = checkpoint::load(&train::checkpoint_path(a.path(), 20)).unwrap();
    let (short, _) = checkpoint::load(&train::checkpoint_path(b.path(), 20)).unwrap();
    assert!(at20.same_state(&short));
}

#[test]
fn a_run_with_eval_at_resumed_between_points_gives_identical_curves_and_weights() {
    use xfer::rl::schedule::EvalAt;
    let with_points = |dir: &Path, iterations: u64| {
        let mut r = request(dir, iterations, 0);
        r.config.eval_at = EvalAt::from_points(&[0, 3, 7, 13, 25, 40]).unwrap();
        r
    };
    let (a, b, c) = (
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
        tempfile::tempdir().unwrap(),
    );
    let straight = run(&with_points(a.path(), 40));
    assert_eq!(
        straight
            .curve
            .iter()
            .map(|p| p.iteration)
            .collect::<Vec<_>>(),
        [0, 3, 7, 13, 25, 40]
    );
    // Interrupted at 20 (between two points, after a checkpoint at 20) and resumed.
    let mut stopped = with_points(b.path(), 40);
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    stopped.stop = Some(stop.clone());
    // One simulation per process: this run's env is closed before the next opens one.
    let e = {
        let mut env = xfer::sim::open(&stopped.task, stopped.sim.clone()).unwrap();
        train::train(&stopped, env.as_mut(), |ev| {
            if let train::TrainEvent::Iteration { iteration: 17, .. } = ev {
                stop.store(true, std::sync::atomic::Ordering::SeqCst);
            }
        })
        .unwrap_err()
    };
    assert!(
        matches!(e, train::TrainError::Interrupted { iteration: 17 }),
        "{e}"
    );
    let resumed = run(&with_points(b.path(), 40));
    assert!(
        straight.same_state(&resumed),
        "resume diverged from the straight run"
    );
    assert_eq!(straight.curve, resumed.curve);
    // The evaluation points do not disturb training: the same weights as a run without a curve.
    let quiet = run(&request(c.path(), 40, 0));
    assert_eq!(straight.net.export(), quiet.net.export());
}

#[test]
fn corrupt_truncated_and_foreign_checkpoints_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let t = run(&request(dir.path(), 10, 0));
    let good = train::checkpoint_path(dir.path(), 10);
    let (loaded, _) = checkpoint::load(&good).unwrap();
    assert!(loaded.same_state(&t));
    let bytes = std::fs::read(&good).unwrap();

    let corrupt = dir.path().join("corrupt.ckpt");
    let mut flipped = bytes.clone();
    let i = flipped.len() / 2;
    flipped[i] ^= 0x40;
    std::fs::write(&corrupt, &flipped).unwrap();
    assert!(matches!(
        checkpoint::load(&corrupt),
        Err(CheckpointError::Corrupt { .. })
    ));

    let truncated = dir.path().join("truncated.ckpt");
    std::fs::write(&truncated, &bytes[..bytes.len() - 100]).unwrap();
    let e = checkpoint::load(&truncated).unwrap_err();
    assert!(matches!(e, CheckpointError::Truncated { .. }), "{e}");
    assert!(e.to_string().contains("truncated"), "{e}");

    let foreign = dir.path().join("foreign.ckpt");
    std::fs::write(&foreign, b"not a checkpoint at all").unwrap();
    assert!(matches!(
        checkpoint::load(&foreign),
        Err(CheckpointError::NotACheckpoint { .. })
    ));
}

#[test]
fn init_really_starts_from_the_given_weights() {
    let (src, dst) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let source = run(&request(src.path(), 10, 0));
    let mut req = request(dst.path(), 0, 0);
    req.task = Task::Sumo(SumoTask::Left);
    req.seed = 99;
    req.init = Some(train::checkpoint_path(src.path(), 10));
    let started = run(&req);
    assert_eq!(started.net.export(), source.net.export());
    assert_ne!(
        Trainer::new("left".into(), SimParams::default(), req.config.clone(), 99)
            .net
            .export(),
        source.net.export()
    );
    assert!(
        started.replay.is_empty(),
        "fine-tuning starts with an empty replay buffer"
    );
    assert!(started.init.is_some());
}

#[test]
fn a_few_hundred_iterations_beat_a_random_policy_on_right() {
    let dir = tempfile::tempdir().unwrap();
    let mut req = request(dir.path(), 300, 0);
    req.config.replay_capacity = 100_000;
    req.checkpoint_every = 300;
    let t = run(&req);
    let mut env = Intersection::new(SumoTask::Right, SimParams::default()).unwrap();
    let learned = evaluate(&t.net, &mut env, 200, 5).unwrap();
    let random = rollout::run(&mut env, &mut Random { rng: Rng::new(1) }, 200, 5).unwrap();
    assert!(
        learned.successes > random.successes + 10,
        "learned {:?} vs random {:?}",
        learned.success(),
        random.success()
    );
}

#[test]
fn a_different_run_in_the_same_folder_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    run(&request(dir.path(), 10, 0));
    let mut other = request(dir.path(), 20, 0);
    other.seed = 12;
    let mut env = Intersection::new(SumoTask::Right, SimParams::default()).unwrap();
    let e = train::train(&other, &mut env, |_| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("different run") && e.contains("seed"), "{e}");
}

/// A checkpoint written before the `backend` setting (format 2, no
/// `backend` in its settings) is a tch run: it loads as one and resumes as
/// one, bit for bit.
#[test]
fn a_format_2_checkpoint_resumes_as_the_tch_run_it_was() {
    use sha2::{Digest, Sha256};
    use xfer::rl::config::Backend;
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let tch = |dir: &Path, iterations| TrainRequest {
        config: DqnConfig {
            backend: Backend::Tch,
            ..request(dir, iterations, 0).config
        },
        ..request(dir, iterations, 0)
    };
    let straight = run(&tch(a.path(), 80));
    run(&tch(b.path(), 70));
    // Rewrite the 70-iteration checkpoint as format 2 wrote it.
    let path = train::checkpoint_path(b.path(), 70);
    let file = std::fs::read(&path).unwrap();
    let body = &file[52..];
    let meta_len = u64::from_le_bytes(body[..8].try_into().unwrap()) as usize;
    let meta = std::str::from_utf8(&body[8..8 + meta_len]).unwrap();
    assert!(meta.contains("  backend: tch\n"), "{meta}");
    let old_meta = meta.replace("  backend: tch\n", "");
    let mut old_body = (old_meta.len() as u64).to_le_bytes().to_vec();
    old_body.extend(old_meta.as_bytes());
    old_body.extend(&body[8 + meta_len..]);
    let mut old = b"XFERCKPT".to_vec();
    old.extend(2u32.to_le_bytes());
    old.extend((old_body.len() as u64).to_le_bytes());
    old.extend(Sha256::digest(&old_body));
    old.extend(&old_body);
    std::fs::write(&path, old).unwrap();
    for ckpt in [10, 20, 30, 40, 50, 60] {
        std::fs::remove_file(train::checkpoint_path(b.path(), ckpt)).unwrap();
    }
    let (loaded, _) = checkpoint::load(&path).unwrap();
    assert_eq!(loaded.config.backend, Backend::Tch);
    // The default (rust) settings do not match it; tch's resume it exactly.
    let mut env = xfer::sim::open(&Task::Sumo(SumoTask::Right), SimParams::default()).unwrap();
    let refused = train::train(&request(b.path(), 80, 0), env.as_mut(), |_| {})
        .unwrap_err()
        .to_string();
    drop(env); // libsumo runs one simulation per process
    assert!(
        refused.contains("`backend: tch`") && refused.contains("--dqn backend=tch"),
        "{refused}"
    );
    let resumed = run(&tch(b.path(), 80));
    assert!(
        straight.same_state(&resumed),
        "the format-2 run did not resume exactly"
    );
}

/// `src/rl/` imports one way: each module only from those before it in
/// this order (the one `rl/mod.rs` states), so there is no cycle and `arch`
/// is the leaf. What `rl/mod.rs` re-exports from the core crate
/// (`config`, `checkpoint_file`, …) stands below all of them.
#[test]
fn rl_modules_import_only_from_those_below_them() {
    const ORDER: [&str; 13] = [
        "arch",
        "isa",
        "replay",
        "layout",
        "inference",
        "rmsprop",
        "tch_net",
        "backprop",
        "network",
        "backend",
        "dqn",
        "checkpoint",
        "train",
    ];
    let dir = common::root().join("src/rl");
    let root = std::fs::read_to_string(dir.join("mod.rs")).unwrap();
    let core: Vec<&str> = root
        .lines()
        .find_map(|l| l.strip_prefix("pub use xfer_core::rl::{"))
        .expect("rl/mod.rs re-exports the core's modules")
        .trim_end_matches("};")
        .split(", ")
        .collect();
    assert!(core.contains(&"config"), "{core:?}");
    let mut files: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    files.sort();
    let mut edges = 0;
    for file in files.iter().filter(|f| *f != "mod.rs") {
        let module = file.strip_suffix(".rs").unwrap();
        let rank = ORDER
            .iter()
            .position(|m| *m == module)
            .unwrap_or_else(|| panic!("src/rl/{file} is not in ORDER"));
        let text = std::fs::read_to_string(dir.join(file)).unwrap();
        for line in text.lines() {
            let Some(path) = line
                .trim()
                .strip_prefix("use super::")
                .or_else(|| line.trim().strip_prefix("use crate::rl::"))
            else {
                continue;
            };
            let target = path
                .split(|c: char| !(c.is_alphanumeric() || c == '_'))
                .next()
                .unwrap();
            if target.is_empty() || core.contains(&target) {
                continue;
            }
            let to = ORDER.iter().position(|m| *m == target).unwrap_or_else(|| {
                panic!("src/rl/{file} imports `{target}`, which is not in ORDER")
            });
            assert!(
                to < rank,
                "src/rl/{file} imports `{target}`, which comes after it: `{line}`"
            );
            edges += 1;
        }
    }
    assert!(
        edges > 20,
        "only {edges} imports found: is the parsing broken?"
    );
}
