//! Spec validation: every problem at once, with file:line:col and a hint.
use std::path::Path;

use xfer::spec;

fn errors(file: &str) -> String {
    spec::load(Path::new(file)).unwrap_err().to_string()
}

#[test]
fn the_shipped_experiments_are_valid() {
    for (f, stages) in [
        ("experiments/full.yaml", 12),
        ("experiments/smoke.yaml", 10),
        ("experiments/real.yaml", 3),
    ] {
        let s = spec::load(Path::new(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert_eq!(s.stages.len(), stages, "{f}");
    }
}

#[test]
fn all_problems_of_a_bad_spec_are_reported_with_locations() {
    insta::assert_snapshot!(errors("tests/fixtures/bad.yaml"));
}

#[test]
fn cycles_between_stages_are_found() {
    insta::assert_snapshot!(errors("tests/fixtures/cycle.yaml"));
}

#[test]
fn yaml_syntax_errors_point_at_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("broken.yaml");
    std::fs::write(&f, "tasks: [right\nstages: {}\n").unwrap();
    let e = spec::load(&f).unwrap_err();
    assert_eq!(e.0.len(), 1);
    assert!(e.0[0].message.contains("not valid YAML"), "{e}");
    assert!(e.0[0].at.line >= 1);
}

#[test]
fn the_full_plan_has_the_paper_shape_with_pretrains_served_by_scratch_runs() {
    let mut s = spec::load(Path::new("experiments/full.yaml")).unwrap();
    assert_eq!(s.seeds, [0, 1, 2]);
    // Learning curves at chosen points, dense early, on every simulated run.
    let xfer::spec::model::StageJob::Train(scratch) = &s.stage("scratch").unwrap().job else {
        panic!("scratch trains")
    };
    assert_eq!(
        (scratch.dqn.eval_every, &scratch.dqn.eval_at.points()[..7]),
        (0, &[0, 100, 200, 300, 500, 700, 1000][..])
    );
    assert_eq!(scratch.dqn.eval_at.points().last(), Some(&25_000));
    let all_seeds = xfer::plan::Plan::build(&s);
    s.seeds = vec![0];
    let plan = xfer::plan::Plan::build(&s);
    // Per seed: 5 scratch runs (the 10k pretrains are their prefixes) + 20 fine-tunes,
    // the sim-to-real fine-tune and scratch run on the train recording, and
    // the real-to-sim fine-tune on left.
    assert_eq!(plan.runs.len(), 28);
    assert_eq!(all_seeds.runs.len(), 3 * 28);
    // 25 direct-copy + 20 reverse-transfer evaluations, the two recording nets on left, and
    // blind go and TTC on each recording (one job each, shared by every seed).
    assert_eq!(plan.evals.len(), 51);
    assert_eq!(all_seeds.evals.len(), 3 * 47 + 4);
    // 5 + 5 + 20 + 25 + 20 + 1 + 1 + 1 + 1 + 1 + 2 + 2 stage entries.
    assert_eq!(plan.entries.len(), 84);
    let pre: Vec<_> = plan
        .entries
        .iter()
        .filter(|e| e.stage == "pretrain")
        .collect();
    let scratch: Vec<_> = plan
        .entries
        .iter()
        .filter(|e| e.stage == "scratch")
        .collect();
    for (p, s) in pre.iter().zip(&scratch) {
        assert_eq!(p.job, s.job, "pretrain is served by the scratch run");
        assert_eq!((p.iteration, s.iteration), (Some(10_000), Some(25_000)));
    }
    let order = plan.order();
    assert_eq!(order.len(), 79);
    // Every fine-tune waits for its source's run; the sim-to-real one starts from left's 10k checkpoint.
    let finetunes = plan
        .runs
        .iter()
        .enumerate()
        .filter(|(_, r)| r.spec.init.is_some())
        .count();
    assert_eq!(finetunes, 22);
    let real = plan
        .runs
        .iter()
        .find(|r| r.spec.task.name() == "real_train" && r.spec.init.is_some())
        .unwrap();
    let left = plan
        .entries
        .iter()
        .find(|e| e.stage == "pretrain" && e.bindings == "task=left")
        .unwrap();
    assert_eq!(
        real.spec.init.as_ref().map(|m| (&m.run, m.iteration)),
        Some((&left.job, 10_000))
    );
    // The real-to-sim run on left starts from the final net trained on the recording from scratch.
    let real_scratch = plan
        .entries
        .iter()
        .find(|e| e.stage == "real_scratch")
        .unwrap();
    let r2s = plan
        .runs
        .iter()
        .find(|r| {
            r.spec.task.name() == "left"
                && r.spec
                    .init
                    .as_ref()
                    .is_some_and(|m| m.run == real_scratch.job)
        })
        .unwrap();
    assert_eq!(r2s.spec.init.as_ref().map(|m| m.iteration), Some(5000));
    assert!(plan.dot().starts_with("digraph"));
}

#[test]
fn fewer_seeds_plan_a_subset_of_the_same_jobs() {
    let mut s = spec::load(Path::new("experiments/full.yaml")).unwrap();
    let all = xfer::plan::Plan::build(&s);
    s.seeds = vec![0];
    let one = xfer::plan::Plan::build(&s);
    let ids = |p: &xfer::plan::Plan| -> std::collections::BTreeSet<String> {
        p.runs
            .iter()
            .map(|r| r.id.to_string())
            .chain(p.evals.iter().map(|e| e.id.to_string()))
            .collect()
    };
    assert!(ids(&one).is_subset(&ids(&all)));
    // Every job is per seed but the baselines' (blind go and TTC on a recording), which are one for all seeds.
    let baselines = one
        .evals
        .iter()
        .filter(|e| matches!(e.spec.of, xfer::plan::job::Evaluated::Policy(_)))
        .count();
    assert_eq!(baselines, 4);
    assert_eq!(
        ids(&all).len(),
        3 * (ids(&one).len() - baselines) + baselines
    );
}

#[test]
fn identical_jobs_in_two_stages_are_one_job() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("dup.yaml");
    std::fs::write(
        &f,
        "tasks: [right, left]\nstages:\n  a:\n    for_each: { task: tasks }\n    train: { task: task, iterations: 100 }\n  b:\n    for_each: { t: [right] }\n    train: { task: t, iterations: 100 }\n",
    )
    .unwrap();
    let plan = xfer::plan::Plan::build(&spec::load(&f).unwrap());
    assert_eq!(plan.runs.len(), 2);
    assert_eq!(plan.entries.len(), 3);
}
