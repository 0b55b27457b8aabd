//! `xfer run` end to end on the smoke spec: real workers, SUMO, libtorch and SQLite.
use crate::common;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

fn workspace(spec: &str) -> (tempfile::TempDir, PathBuf) {
    let dir = tempfile::tempdir().unwrap();
    let root = common::root();
    // The spec's recordings are relative to experiments/.
    let text = std::fs::read_to_string(root.join(spec))
        .unwrap()
        .replace("../recordings/", &format!("{}/recordings/", root.display()));
    let file = dir.path().join("spec.yaml");
    std::fs::write(&file, text).unwrap();
    (dir, file)
}

/// experiments/smoke.yaml with its first seed only: 15 jobs of every stage
/// kind, what the fault tests interrupt and compare with `clean_smoke()`. The
/// second seed would only run each of those jobs once more.
fn fault_workspace() -> (tempfile::TempDir, PathBuf) {
    let (dir, file) = workspace("experiments/smoke.yaml");
    let text = std::fs::read_to_string(&file).unwrap();
    assert!(
        text.contains("\nseeds: [0, 1]\n"),
        "smoke.yaml's seeds changed"
    );
    std::fs::write(&file, text.replace("\nseeds: [0, 1]\n", "\nseeds: [0]\n")).unwrap();
    (dir, file)
}

/// Everything a sweep stores as results, in a canonical order.
fn results(dir: &Path, db: &str) -> String {
    [
        "SELECT job_id, episodes, successes, collisions, timeouts, mean_time_to_cross FROM evaluations ORDER BY job_id",
        "SELECT job_id, eval_task, iteration, episodes, successes, collisions, timeouts FROM curve_points ORDER BY job_id, eval_task, iteration",
        "SELECT job_id, iteration, sha256 FROM checkpoints ORDER BY job_id, iteration",
        "SELECT * FROM direct_copy ORDER BY source, target, seed",
        "SELECT * FROM reverse_transfer ORDER BY source, target, seed",
    ]
    .iter()
    .map(|q| common::sql(dir, db, q))
    .collect::<Vec<_>>()
    .join("\n")
}

/// `results` of one uninterrupted run of `fault_workspace()`'s spec by this
/// build of xfer, which the fault tests compare against. It is made once per
/// build and kept in cargo's target tmp folder (a lock file makes parallel tests wait for
/// the first), since every one of them would otherwise spend half a minute
/// remaking the same run.
fn clean_smoke() -> String {
    use std::hash::{Hash, Hasher};
    let (dir, file) = fault_workspace();
    let bin = std::fs::metadata(env!("CARGO_BIN_EXE_xfer")).unwrap();
    let mut h = std::collections::hash_map::DefaultHasher::new();
    std::fs::read(&file).unwrap().hash(&mut h);
    (bin.len(), bin.modified().unwrap()).hash(&mut h);
    let kept = Path::new(env!("CARGO_TARGET_TMPDIR"));
    std::fs::create_dir_all(kept).unwrap();
    let path = kept.join(format!("clean-smoke-{:016x}.txt", h.finish()));
    let lock = std::fs::File::create(path.with_extension("lock")).unwrap();
    // SAFETY: flock on a descriptor this function owns; released when `lock` closes.
    assert_eq!(
        unsafe { libc::flock(std::os::fd::AsRawFd::as_raw_fd(&lock), libc::LOCK_EX) },
        0
    );
    if let Ok(text) = std::fs::read_to_string(&path) {
        return text;
    }
    common::succeeded(&common::run_spec(dir.path(), "db.sqlite"));
    let text = results(dir.path(), "db.sqlite");
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, &text).unwrap();
    std::fs::rename(&tmp, &path).unwrap();
    text
}

/// Jobs of the smoke spec: per seed 7 runs (2 scratch, 2 fine-tunes, the
/// sim-to-real pair, the real-to-sim fine-tune) and 8 evaluations (4 direct
/// copies, 2 reverse, 2 recording nets on left); two seeds.
const SMOKE_JOBS: usize = 30;

#[test]
fn smoke_sweep_runs_and_a_second_run_does_nothing() {
    let (dir, _) = workspace("experiments/smoke.yaml");
    let out = common::run_spec(dir.path(), "db/x.sqlite");
    common::succeeded(&out);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("{SMOKE_JOBS} job(s) ran")),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let again = common::run_spec(dir.path(), "db/x.sqlite");
    assert!(again.status.success());
    assert!(
        String::from_utf8_lossy(&again.stdout).contains("0 job(s) ran"),
        "{}",
        String::from_utf8_lossy(&again.stdout)
    );
    let direct = common::sql(
        dir.path(),
        "db/x.sqlite",
        "SELECT COUNT(*) FROM direct_copy",
    );
    // 4 pairs × 2 seeds, and the view also holds the recording-only net on left (the report keeps it apart).
    assert_eq!(direct.lines().nth(1), Some("10"));
    let attempts = common::sql(dir.path(), "db/x.sqlite", "SELECT COUNT(*) FROM attempts");
    assert_eq!(
        attempts.lines().nth(1),
        Some(SMOKE_JOBS.to_string().as_str())
    );
    // The curves are evaluated at the spec's eval_at points, and only there.
    let points = common::sql(
        dir.path(),
        "db/x.sqlite",
        "SELECT DISTINCT iteration FROM curve_points ORDER BY iteration",
    );
    assert_eq!(points, "iteration\n0\n5\n10\n20\n40\n60\n");
    transfer_metrics_view_matches_the_library(dir.path(), "db/x.sqlite");
    report_is_written_from_the_database(dir.path(), "db/x.sqlite");
    an_axis_at_the_default_value_reruns_nothing(dir.path(), "db/x.sqlite");
}

/// smoke.yaml with `scratch` and `direct` over `sim.arrival_probability` at
/// its default (0.2) only: the same jobs, so nothing is planned or run; the
/// views then carry the axis, and `transfer_metrics`, now paired by axis
/// values, still equals the library's metrics.
fn an_axis_at_the_default_value_reruns_nothing(dir: &Path, db: &str) {
    let text = std::fs::read_to_string(dir.join("spec.yaml")).unwrap();
    let axis = "density: { sim.arrival_probability: [0.2] }";
    let with = text
        .replace(
            "  scratch:\n    for_each: { task: tasks }",
            &format!("  scratch:\n    for_each: {{ {axis}, task: tasks }}"),
        )
        .replace(
            "  direct:\n    for_each: { source: tasks, target: tasks }\n    evaluate: { model: \"scratch[source]\", task: target }",
            &format!("  direct:\n    for_each: {{ {axis}, source: tasks, target: tasks }}\n    evaluate: {{ model: \"scratch[density, source]\", task: target }}"),
        );
    assert_eq!(
        with.matches(axis).count(),
        2,
        "smoke.yaml's stages changed:\n{text}"
    );
    std::fs::write(dir.join("axis.yaml"), with).unwrap();
    let (code, out, err) = common::call(dir, &["plan", "axis.yaml", "--db", db]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("to run: 0\n") && out.contains("(density 1 × task 2 × seeds 2)"),
        "{out}"
    );
    let (code, out, err) = common::call(dir, &["run", "axis.yaml", "--db", db]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("0 job(s) ran"), "{out}");
    let rows = common::sql(
        dir,
        db,
        "SELECT axis, value, COUNT(*) FROM job_axes GROUP BY 1, 2",
    );
    // 2 scratch runs and 4 direct evaluations per seed.
    assert_eq!(rows, "axis,value,COUNT(*)\ndensity,0.2,12\n");
    let direct = common::sql(
        dir,
        db,
        "SELECT density, COUNT(*) FROM direct_copy GROUP BY 1 ORDER BY 1",
    );
    // The recording-only net's evaluation has no axis: NULL.
    assert_eq!(direct, "density,COUNT(*)\n,2\n0.2,8\n");
    transfer_metrics_view_matches_the_library(dir, db);
}

fn report_is_written_from_the_database(dir: &Path, db: &str) {
    let out = common::xfer(dir)
        .args(["report", "--db", db, "--out", "rep"])
        .output()
        .unwrap();
    common::succeeded(&out);
    let html = std::fs::read_to_string(dir.join("rep/report.html")).unwrap();
    let figures = [
        "direct_copy",
        "finetune_right",
        "finetune_left",
        "transfer_bars",
        "sim_to_real_real_train",
        "real_to_sim_left",
    ];
    for fig in figures {
        assert!(
            html.contains(&format!("<figure id=\"{fig}\">")),
            "{fig} missing from the page"
        );
        for ext in ["svg", "png"] {
            let f = dir.join(format!("rep/{fig}.{ext}"));
            assert!(
                std::fs::metadata(&f)
                    .map(|m| m.len() > 500)
                    .unwrap_or(false),
                "{} missing or empty",
                f.display()
            );
        }
    }
    // The simulated matrix shows the SUMO tasks only.
    for (fig, shows) in [
        ("direct_copy", ">right<"),
        ("transfer_bars", ">right<"),
        ("finetune_left", ">from right<"),
    ] {
        let svg = std::fs::read_to_string(dir.join(format!("rep/{fig}.svg"))).unwrap();
        assert!(
            svg.contains(shows) && !svg.contains("real_train"),
            "{fig} must show the SUMO matrix only"
        );
    }
    common::report_renders_in_headless_chromium(&dir.join("rep"), &figures);
    let md = std::fs::read_to_string(dir.join("rep/report.md")).unwrap();
    assert!(
        md.contains("Seeds: 0, 1 (2 seeds)") && !md.contains("One seed only"),
        "{md}"
    );
    // The paper-vs-xfer table: every finding with the paper's words, numbers with intervals, seeds and episodes, a verdict.
    let table: Vec<&str> = md
        .split("## Paper vs xfer")
        .nth(1)
        .unwrap()
        .lines()
        .skip(4)
        .take_while(|l| l.starts_with('|'))
        .collect();
    assert_eq!(table.len(), 9, "{md}");
    for row in &table {
        assert!(
            row.contains("2 seeds; ") && row.contains(" episodes per evaluation"),
            "{row}"
        );
        assert!(
            row.contains(" [")
                && (row.contains("| supported |") || row.contains("**not supported**")),
            "{row}"
        );
    }
    assert!(md.contains("\"a network trained on one type of intersection generally is not able to generalize to other intersections\""), "{md}");
    assert!(
        md.contains("consistently timed out") && md.contains("95% Student t interval"),
        "{md}"
    );
    // The 2 simulated pairs in the Fig. 3 table, the pairs with a recording apart.
    let fig3 = md
        .split("## Fine-tuning (Fig. 3)")
        .nth(1)
        .unwrap()
        .split("\n## ")
        .next()
        .unwrap();
    assert!(
        fig3.contains("| right → left |")
            && fig3.contains("| left → right |")
            && !fig3.contains("real_train"),
        "{fig3}"
    );
    let apart = md
        .split("### Transfer metrics of the pairs with a recording")
        .nth(1)
        .unwrap();
    assert!(
        apart.contains("| real_train → left |") && apart.contains("| left → real_train |"),
        "{apart}"
    );
    assert!(
        md.contains("### Real-to-sim: direct application") && md.contains("timeout"),
        "{md}"
    );
}

/// The SQL view and `report::metrics` agree on the stored curves.
fn transfer_metrics_view_matches_the_library(dir: &Path, db: &str) {
    let curves = common::sql(dir, db, "SELECT source, target, seed, iteration, success_rate FROM finetune_curves ORDER BY source, target, seed, iteration");
    let mut by: std::collections::BTreeMap<(String, String, String), Vec<(u64, f64)>> =
        Default::default();
    for line in curves.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        by.entry((f[0].to_owned(), f[1].to_owned(), f[2].to_owned()))
            .or_default()
            .push((f[3].parse().unwrap(), f[4].parse().unwrap()));
    }
    let view = common::sql(dir, db, "SELECT source, target, seed, jumpstart, asymptotic_gain, area_ratio, transfer_to_threshold, scratch_to_threshold FROM transfer_metrics ORDER BY source, target, seed");
    let rows: Vec<&str> = view.lines().skip(1).collect();
    // 2 simulated pairs, 1 sim-to-real and 1 real-to-sim pair, 2 seeds each.
    assert_eq!(rows.len(), 8, "{view}");
    for row in rows {
        let f: Vec<&str> = row.split(',').collect();
        let ft = &by[&(f[0].to_owned(), f[1].to_owned(), f[2].to_owned())];
        let sc = &by[&("scratch".to_owned(), f[1].to_owned(), f[2].to_owned())];
        let m = xfer::report::metrics::transfer_metrics(ft, sc, 0.9, 1).unwrap();
        let num = |s: &str| s.parse::<f64>().ok();
        assert!(
            (num(f[3]).unwrap() - m.jumpstart).abs() < 1e-9,
            "{row} vs {m:?}"
        );
        assert!(
            (num(f[4]).unwrap() - m.asymptotic_gain).abs() < 1e-9,
            "{row} vs {m:?}"
        );
        match (num(f[5]), m.area_ratio) {
            (Some(a), Some(b)) => assert!((a - b).abs() < 1e-9, "{row} vs {m:?}"),
            (a, b) => assert_eq!(a.is_some(), b.is_some(), "{row} vs {m:?}"),
        }
        assert_eq!(f[6].parse::<u64>().ok(), m.transfer_to_threshold, "{row}");
        assert_eq!(f[7].parse::<u64>().ok(), m.scratch_to_threshold, "{row}");
    }
}

#[test]
fn fewer_seeds_first_then_all_reuses_every_finished_job() {
    let (dir, _) = workspace("experiments/smoke.yaml");
    let d = dir.path();
    let out = common::xfer(d)
        .args(["run", "spec.yaml", "--db", "x.sqlite", "--seeds", "0"])
        .output()
        .unwrap();
    common::succeeded(&out);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("{} job(s) ran", SMOKE_JOBS / 2)),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let seed0 = common::sql(
        d,
        "x.sqlite",
        "SELECT id, checkpoint_sha256 FROM jobs WHERE seed = 0 ORDER BY id",
    );
    assert_eq!(
        common::sql(d, "x.sqlite", "SELECT DISTINCT seed FROM jobs"),
        "seed\n0\n"
    );
    // The spec's own seeds: seed 0's jobs are done, seed 1's run.
    let plan = common::xfer(d)
        .args(["plan", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap();
    let plan = String::from_utf8_lossy(&plan.stdout);
    assert!(
        plan.contains(&format!("done: {}", SMOKE_JOBS / 2))
            && plan.contains(&format!("to run: {}", SMOKE_JOBS / 2))
            && !plan.contains(" seed 0 "),
        "{plan}"
    );
    let out = common::run_spec(d, "x.sqlite");
    common::succeeded(&out);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains(&format!("{} job(s) ran", SMOKE_JOBS / 2)),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    // Nothing of seed 0 ran again or changed.
    assert_eq!(
        common::sql(
            d,
            "x.sqlite",
            "SELECT id, checkpoint_sha256 FROM jobs WHERE seed = 0 ORDER BY id"
        ),
        seed0
    );
    assert_eq!(common::sql(d, "x.sqlite", "SELECT COUNT(*) AS n FROM (SELECT job_id FROM attempts GROUP BY job_id HAVING COUNT(*) > 1) AS twice"), "n\n0\n");
    assert_eq!(
        common::sql(d, "x.sqlite", "SELECT COUNT(*) AS n FROM jobs"),
        format!("n\n{SMOKE_JOBS}\n")
    );
    // A seed given twice is bad input.
    let twice = common::xfer(d)
        .args(["run", "spec.yaml", "--db", "x.sqlite", "--seeds", "1,1"])
        .output()
        .unwrap();
    assert_eq!(twice.status.code(), Some(2));
    assert!(
        String::from_utf8_lossy(&twice.stderr).contains("seed 1 is given twice"),
        "{}",
        String::from_utf8_lossy(&twice.stderr)
    );
}

#[test]
fn resume_after_kill_9_of_the_orchestrator_equals_an_uninterrupted_run() {
    let clean = clean_smoke();

    let (dir, _) = fault_workspace();
    let mut child = common::xfer(dir.path())
        .args(["run", "spec.yaml", "--db", "db/x.sqlite"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Kill it once some checkpoints exist, mid-sweep.
    common::wait_until(
        || {
            std::fs::read_dir(dir.path().join("checkpoints/smoke"))
                .map(|d| d.count() >= 2)
                .unwrap_or(false)
        },
        Duration::from_secs(60),
    );
    common::kill9(&mut child);
    let out = common::run_spec(dir.path(), "db/x.sqlite");
    common::succeeded(&out);
    assert_eq!(results(dir.path(), "db/x.sqlite"), clean);
    let stale = common::sql(
        dir.path(),
        "db/x.sqlite",
        "SELECT COUNT(*) FROM attempts WHERE status = 'running'",
    );
    assert_eq!(stale.lines().nth(1), Some("0"));
}

#[test]
fn a_crashed_worker_is_recorded_as_failed_and_independent_jobs_finish() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("spec.yaml"),
        "tasks: [right, left]\nworkers: 2\ndefaults:\n  dqn: { eval_every: 0, replay_capacity: 2000 }\n  train: { checkpoint_every: 100 }\nstages:\n  scratch:\n    for_each: { task: tasks }\n    train: { task: task, iterations: 400 }\n",
    )
    .unwrap();
    let child = common::xfer(dir.path())
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    // Both workers have begun their attempts (journaled `started`).
    common::wait_until(
        || common::journals_with(dir.path(), "\"started\"") >= 2,
        Duration::from_secs(60),
    );
    let victim = common::children(pid)[0];
    unsafe { libc::kill(victim as i32, libc::SIGKILL) };
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("1 job(s) failed") && err.contains("killed by a signal"),
        "{err}"
    );
    let states = common::sql(
        dir.path(),
        "x.sqlite",
        "SELECT status, COUNT(*) FROM jobs GROUP BY status ORDER BY status",
    );
    assert_eq!(states, "status,COUNT(*)\ndone,1\nfailed,1\n");
    let attempt = common::sql(
        dir.path(),
        "x.sqlite",
        "SELECT error FROM attempts WHERE status = 'failed'",
    );
    assert!(attempt.contains("killed by a signal"), "{attempt}");
}

#[test]
fn a_second_run_on_the_same_database_is_refused() {
    let (dir, _) = workspace("experiments/smoke.yaml");
    let mut first = common::xfer(dir.path())
        .args(["run", "spec.yaml", "--db", "db/x.sqlite"])
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    common::wait_until(
        || dir.path().join("db/x.sqlite.lock").exists() && !common::children(first.id()).is_empty(),
        Duration::from_secs(60),
    );
    let second = common::run_spec(dir.path(), "db/x.sqlite");
    common::kill9(&mut first);
    assert_eq!(second.status.code(), Some(4));
    let err = String::from_utf8_lossy(&second.stderr);
    assert!(err.contains("another `xfer run` is using"), "{err}");
}

#[test]
fn editing_one_parameter_reruns_only_the_jobs_it_affects() {
    let (dir, file) = workspace("experiments/smoke.yaml");
    assert!(common::run_spec(dir.path(), "db/x.sqlite").status.success());
    let text = std::fs::read_to_string(&file).unwrap();
    let edited = text.replace(
        "train: { task: target, iterations: 60, init: \"pretrain[source]\" }",
        "train: { task: target, iterations: 60, init: \"pretrain[source]\", dqn: { learning_rate: 0.001 } }",
    );
    assert_ne!(text, edited);
    std::fs::write(&file, edited).unwrap();
    let plan = common::xfer(dir.path())
        .args(["plan", "spec.yaml", "--db", "db/x.sqlite"])
        .output()
        .unwrap();
    let plan = String::from_utf8_lossy(&plan.stdout);
    // 2 fine-tunes and their 2 reverse evaluations, on each of 2 seeds.
    assert!(plan.contains("to run: 8"), "{plan}");
    assert!(plan.contains("parameters changed"), "{plan}");
    let out = common::run_spec(dir.path(), "db/x.sqlite");
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("8 job(s) ran"),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn an_invalid_spec_runs_nothing_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        common::root().join("tests/fixtures/bad.yaml"),
        dir.path().join("spec.yaml"),
    )
    .unwrap();
    let out = common::run_spec(dir.path(), "db/x.sqlite");
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("spec.yaml:1:16: unknown task `lefty`"));
    assert!(
        !dir.path().join("db").exists(),
        "nothing is written for an invalid spec"
    );
}

/// Who a stop signal goes to.
enum Stop {
    /// Ctrl-C at the terminal: SIGINT to the orchestrator.
    CtrlC,
    /// What scancel, cluster time limits and systemd send: SIGTERM to one worker.
    TermWorker,
}

/// Runs the 600-iteration scratch stage of `tasks` once uninterrupted and
/// once stopped, when every job has journaled its curve point at iteration
/// 100, by `stop`; then checks the stopped one as `stopped_then_resumed_equals`.
fn stopped_at_100_then_resumed(tasks: &[&str], stop: Stop) {
    let spec = format!(
        "tasks: [{}]\nworkers: 2\ndefaults:\n  dqn: {{ eval_every: 100, eval_episodes: 5, replay_capacity: 2000 }}\n  train: {{ checkpoint_every: 1000 }}\nstages:\n  scratch:\n    for_each: {{ task: tasks }}\n    train: {{ task: task, iterations: 600 }}\n",
        tasks.join(", ")
    );
    let (clean, stopped) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    for d in [&clean, &stopped] {
        std::fs::write(d.path().join("spec.yaml"), &spec).unwrap();
    }
    assert!(common::run_spec(clean.path(), "x.sqlite").status.success());
    let child = common::xfer(stopped.path())
        .args(["run", "spec.yaml", "--db", "x.sqlite"])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    common::wait_until(
        || common::journals_with(stopped.path(), "\"iteration\":100,") >= tasks.len(),
        Duration::from_secs(120),
    );
    let (to, signal) = match stop {
        Stop::CtrlC => (pid, libc::SIGINT),
        Stop::TermWorker => (common::children(pid)[0], libc::SIGTERM),
    };
    unsafe { libc::kill(to as i32, signal) };
    let out = child.wait_with_output().unwrap();
    assert_eq!(
        out.status.code(),
        Some(130),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stopped_then_resumed_equals(clean.path(), stopped.path(), tasks.len());
}

#[test]
fn ctrl_c_checkpoints_and_the_rerun_finishes_identically() {
    stopped_at_100_then_resumed(&["right", "left"], Stop::CtrlC);
}

/// Each of `jobs` runs of `stopped` checkpointed where it was stopped, before
/// its 600-iteration budget, as a checkpoint of its own kind: journaled
/// (`stop_checkpoint`), on disk, and not a result (no `checkpoints` row).
/// The rerun resumes from those files and ends with every result table equal
/// to the uninterrupted run's in `clean`.
fn stopped_then_resumed_equals(clean: &Path, stopped: &Path, jobs: usize) {
    assert_eq!(common::journals_with(stopped, "\"stop_checkpoint\""), jobs);
    let rows = common::sql(stopped, "x.sqlite", "SELECT COUNT(*) AS n FROM checkpoints");
    assert_eq!(rows, "n\n0\n", "a stop checkpoint is not a result");
    assert!(common::run_spec(stopped, "x.sqlite").status.success());
    for journal in common::journals(stopped) {
        // The second attempt went on from where the first stopped (iteration
        // 100 or later), so it never evaluated iteration 100 again.
        let second = journal.rsplit("\"started\"").next().unwrap();
        assert!(!second.contains("\"iteration\":100,"), "{journal}");
    }
    assert_eq!(results(stopped, "x.sqlite"), results(clean, "x.sqlite"));
}

#[test]
fn report_on_an_empty_database_says_what_is_missing() {
    let dir = tempfile::tempdir().unwrap();
    drop(xfer::store::Store::open_writer(&dir.path().join("empty.sqlite").into()).unwrap());
    let out = common::xfer(dir.path())
        .args(["report", "--db", "empty.sqlite", "--out", "rep"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("holds no results yet") && err.contains("xfer run"),
        "{err}"
    );
    assert!(!dir.path().join("rep").exists());
}

#[test]
fn stages_in_reverse_dependency_order_plan_and_run() {
    // Regression: a stage referring to one defined further down panicked in plan/graph.rs.
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("spec.yaml"),
        "tasks: [right]\ndefaults:\n  dqn: { eval_every: 0, replay_capacity: 500 }\n  train: { checkpoint_every: 10 }\n  evaluate: { episodes: 5 }\nstages:\n  check:\n    evaluate: { model: tuned, task: right }\n  tuned:\n    train: { task: right, iterations: 20, init: base@10 }\n  base:\n    train: { task: right, iterations: 20 }\n",
    )
    .unwrap();
    let plan = common::xfer(dir.path())
        .args(["plan", "spec.yaml", "--db", "x.sqlite"])
        .output()
        .unwrap();
    common::succeeded(&plan);
    assert!(
        String::from_utf8_lossy(&plan.stdout).contains("to run: 3"),
        "{}",
        String::from_utf8_lossy(&plan.stdout)
    );
    let out = common::run_spec(dir.path(), "x.sqlite");
    common::succeeded(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("3 job(s) ran"));
    assert_eq!(
        common::sql(dir.path(), "x.sqlite", "SELECT COUNT(*) FROM evaluations")
            .lines()
            .nth(1),
        Some("1")
    );
}

#[test]
fn sigterm_to_a_worker_checkpoints_it_like_ctrl_c_and_the_rerun_finishes_identically() {
    stopped_at_100_then_resumed(&["right"], Stop::TermWorker);
}

#[test]
fn a_deleted_checkpoint_that_other_jobs_need_is_made_again_exactly() {
    let clean = clean_smoke();
    let (dir, _) = fault_workspace();
    assert!(common::run_spec(dir.path(), "db/x.sqlite").status.success());
    // The 20-iteration checkpoints of the scratch runs serve `pretrain`.
    let q = "SELECT DISTINCT init_job FROM jobs WHERE init_iteration = 20 ORDER BY init_job";
    let sources: Vec<String> = common::sql(dir.path(), "db/x.sqlite", q)
        .lines()
        .skip(1)
        .map(str::to_owned)
        .collect();
    assert_eq!(sources.len(), 2, "the scratch runs of 2 tasks, one seed");
    let gone = dir
        .path()
        .join("checkpoints/smoke")
        .join(&sources[0])
        .join("iter-000000020.ckpt");
    std::fs::remove_file(&gone).unwrap();
    let plan = common::xfer(dir.path())
        .args(["plan", "spec.yaml", "--db", "db/x.sqlite"])
        .output()
        .unwrap();
    let plan = String::from_utf8_lossy(&plan.stdout);
    assert!(
        plan.contains("to run: 1")
            && plan.contains("(checkpoint @20 for finetune[")
            && plan.contains(" is not on disk: made again in 20 iteration(s) from scratch)"),
        "{plan}"
    );
    let out = common::run_spec(dir.path(), "db/x.sqlite");
    common::succeeded(&out);
    assert!(gone.exists());
    assert_eq!(results(dir.path(), "db/x.sqlite"), clean);
}

/// Holds `db` the way a user's sqlite3 session or notebook would: a read
/// transaction open throughout, and, on the first line on stdin, a write
/// lock (`BEGIN IMMEDIATE`) until the second line.
const HOLDER: &str = r#"
import sqlite3, sys
db = sys.argv[1]
reader = sqlite3.connect(db, isolation_level=None)
reader.execute("BEGIN")
reader.execute("SELECT count(*) FROM jobs").fetchall()
print("reading", flush=True)
sys.stdin.readline()
writer = sqlite3.connect(db, isolation_level=None, timeout=600)
writer.execute("BEGIN IMMEDIATE")
print("locked", flush=True)
sys.stdin.readline()
writer.execute("COMMIT")
print("released", flush=True)
sys.stdin.readline()
reader.execute("COMMIT")
"#;

#[test]
fn a_database_held_by_a_reader_and_then_locked_by_another_process_is_waited_for() {
    use std::io::{BufRead, BufReader, Write};
    use std::process::Stdio;
    let clean = clean_smoke();

    let (dir, _) = fault_workspace();
    let d = dir.path();
    let mut sweep = common::xfer(d)
        .args(["run", "spec.yaml", "--db", "db.sqlite"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = common::Said::collect(&mut sweep);
    let has = |needle: &str| said.has(needle);
    // Once a job has started, the database and its tables are there.
    common::wait_until(|| has("started"), Duration::from_secs(120));
    let python = common::root().join(".venv/bin/python");
    let mut holder = Command::new(python)
        .args(["-c", HOLDER, &d.join("db.sqlite").to_string_lossy()])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut to_holder = holder.stdin.take().unwrap();
    let mut from_holder = BufReader::new(holder.stdout.take().unwrap()).lines();
    let mut expect = |what: &str| assert_eq!(from_holder.next().unwrap().unwrap(), what);
    expect("reading");
    writeln!(to_holder).unwrap();
    expect("locked");
    // The sweep meets the lock at its next write: it says so and waits.
    common::wait_until(
        || has("is locked by another process"),
        Duration::from_secs(300),
    );
    assert!(
        sweep.try_wait().unwrap().is_none(),
        "the sweep must wait, not exit:\n{}",
        said.text()
    );
    writeln!(to_holder).unwrap();
    expect("released");
    let status = sweep.wait().unwrap();
    let out = said.finish();
    assert!(status.success() && out.contains("is free again"), "{out}");
    // The reader's transaction is still open; the results are an uninterrupted run's.
    assert_eq!(results(d, "db.sqlite"), clean);
    writeln!(to_holder).unwrap();
    assert!(holder.wait().unwrap().success());
}

/// A size-limited tmpfs mounted at a folder, unmounted when dropped.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Result<Tmpfs, String> {
        std::fs::create_dir_all(at).map_err(|e| e.to_string())?;
        let out = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .output()
            .map_err(|e| format!("mount: {e}"))?;
        if !out.status.success() {
            return Err(format!(
                "mount -t tmpfs refused: {}",
                String::from_utf8_lossy(&out.stderr).trim()
            ));
        }
        Ok(Tmpfs(at.to_owned()))
    }

    fn resize(&self, size: &str) {
        self.remount(&format!("size={size}"));
    }

    /// Mounts it again with these options (`ro`, `rw`, `size=…`).
    fn remount(&self, options: &str) {
        let out = Command::new("mount")
            .args(["-o", &format!("remount,{options}")])
            .arg(&self.0)
            .output()
            .unwrap();
        common::succeeded(&out);
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// A fault test that cannot be set up here is counted, not passed: its
/// reason goes to target/tmp/skipped-faults.txt, which ./test.sh prints.
fn skipped(test: &str, why: &str) {
    use std::io::Write;
    let path = Path::new(env!("CARGO_TARGET_TMPDIR")).join("skipped-faults.txt");
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .unwrap();
    writeln!(f, "{test}: {why}").unwrap();
    eprintln!("SKIPPED {test}: {why}");
}

#[test]
fn a_full_checkpoint_filesystem_stops_the_sweep_naming_it_and_the_rerun_finishes_identically() {
    let (dir, _) = fault_workspace();
    let d = dir.path();
    // Room for about three checkpoints (1.8 MB each) of the sweep's dozens.
    let fs = match Tmpfs::mount(&d.join("checkpoints"), "6m") {
        Ok(fs) => fs,
        Err(why) => return skipped("a_full_checkpoint_filesystem", &why),
    };
    let out = common::run_spec(d, "db.sqlite");
    let said = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(out.status.code(), Some(1), "{said}");
    assert!(
        said.contains("a filesystem is full")
            && said.contains("No space left on device")
            && said.contains("checkpoints"),
        "{said}"
    );
    let attempts = || -> u64 {
        common::sql(d, "db.sqlite", "SELECT count(*) FROM attempts")
            .lines()
            .last()
            .unwrap()
            .parse()
            .unwrap()
    };
    let before = attempts();
    // Room again: one run finishes, and everything equals an uninterrupted run's.
    fs.resize("512m");
    let out = common::run_spec(d, "db.sqlite");
    common::succeeded(&out);
    let clean = clean_smoke();
    assert_eq!(results(d, "db.sqlite"), clean);
    assert!(attempts() > before, "the rerun ran the stopped jobs");
}

/// Rows a sweep stored as results, counted: all zero when nothing was stored.
fn stored(dir: &Path, db: &str) -> String {
    common::sql(
        dir,
        db,
        "SELECT (SELECT count(*) FROM evaluations), (SELECT count(*) FROM curve_points), (SELECT count(*) FROM checkpoints)",
    )
    .lines()
    .last()
    .unwrap()
    .to_owned()
}

#[test]
fn a_read_only_checkpoint_folder_stops_the_sweep_naming_it_and_the_rerun_finishes_identically() {
    let (dir, _) = fault_workspace();
    let d = dir.path();
    let fs = match Tmpfs::mount(&d.join("checkpoints"), "512m") {
        Ok(fs) => fs,
        Err(why) => return skipped("a_read_only_checkpoint_folder", &why),
    };
    fs.remount("ro");
    let out = common::run_spec(d, "db.sqlite");
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{said}");
    let folder = d.join("checkpoints/smoke").display().to_string();
    assert!(
        said.contains("a folder cannot be written")
            && said.contains("Read-only file system")
            && said.contains(&folder)
            && said.contains("remount its filesystem read-write"),
        "{said}"
    );
    // Stopped at once: at most one failure per worker, nothing stored.
    let failed: u64 = common::sql(d, "db.sqlite", "SELECT count(*) FROM attempts")
        .lines()
        .last()
        .unwrap()
        .parse()
        .unwrap();
    assert!(failed <= 2, "{failed} attempts:\n{said}");
    assert_eq!(stored(d, "db.sqlite"), "0,0,0");
    // Writable again: one run finishes, and everything equals an uninterrupted run's.
    fs.remount("rw");
    let out = common::run_spec(d, "db.sqlite");
    common::succeeded(&out);
    let clean = clean_smoke();
    assert_eq!(results(d, "db.sqlite"), clean);
}

#[test]
fn a_database_folder_that_cannot_be_written_is_named_and_nothing_runs() {
    let (dir, _) = fault_workspace();
    let d = dir.path();
    let fs = match Tmpfs::mount(&d.join("db"), "64m") {
        Ok(fs) => fs,
        Err(why) => return skipped("a_database_folder_that_cannot_be_written", &why),
    };
    fs.remount("ro");
    let out = common::run_spec(d, "db/x.sqlite");
    let said = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(1), "{said}");
    assert!(
        said.contains("cannot use db/x.sqlite.lock: Read-only file system")
            && said.contains("mounted read-write"),
        "{said}"
    );
    assert!(
        !d.join("checkpoints").exists(),
        "nothing ran, so no job folder was made"
    );
    fs.remount("rw");
    let out = common::run_spec(d, "db/x.sqlite");
    common::succeeded(&out);
}

/// One training run (about 10 s, four checkpoints) and an evaluation of it.
const ONE_RUN: &str = "tasks: [right]\ncheckpoints: ck\ndefaults:\n  dqn: { eval_every: 500, eval_episodes: 5, replay_capacity: 2000 }\n  train: { checkpoint_every: 500 }\n  evaluate: { episodes: 5 }\nstages:\n  scratch:\n    train: { task: right, iterations: 2000 }\n  check:\n    evaluate: { model: scratch, task: right }\n";

fn one_run() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("spec.yaml"), ONE_RUN).unwrap();
    dir
}

#[test]
fn a_sweep_run_from_another_directory_is_refused_naming_where_it_ran_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A relative folder of two parts: the directory to run from is two levels up.
    let spec = ONE_RUN.replace("checkpoints: ck", "checkpoints: out/ck");
    std::fs::write(d.join("spec.yaml"), spec).unwrap();
    common::succeeded(&common::run_spec(d, "db.sqlite"));
    let jobs = "SELECT id, status, journal_offset, checkpoint_sha256 FROM jobs ORDER BY id";
    let before = common::sql(d, "db.sqlite", jobs);
    let sub = d.join("sub");
    std::fs::create_dir(&sub).unwrap();
    let db = d.join("db.sqlite").display().to_string();
    let ran_in = d.canonicalize().unwrap().display().to_string();
    for cmd in ["plan", "status", "run"] {
        let (code, out, err) = common::call(&sub, &[cmd, "../spec.yaml", "--db", &db]);
        assert_eq!(code, 2, "xfer {cmd}: {out}{err}");
        assert!(
            err.contains(&format!(
                "{ran_in}/out/ck, but `checkpoints: out/ck` in the spec names"
            )) && err.contains(&format!("run from {ran_in}, where this plan ran")),
            "xfer {cmd}: {err}"
        );
    }
    assert_eq!(
        common::sql(d, "db.sqlite", jobs),
        before,
        "nothing was written"
    );
    assert!(!sub.join("out").exists());
    // From where it ran, everything is done.
    let (code, out, err) = common::call(d, &["plan", "spec.yaml", "--db", "db.sqlite"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("to run: 0"), "{out}");
}

#[test]
fn a_job_folder_deleted_while_its_job_runs_fails_that_job_naming_it_and_the_rerun_finishes_identically(
) {
    use std::process::Stdio;
    let clean = one_run();
    assert!(common::run_spec(clean.path(), "db.sqlite").status.success());

    let dir = one_run();
    let d = dir.path();
    let mut sweep = common::xfer(d)
        .args(["run", "spec.yaml", "--db", "db.sqlite"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = common::Said::collect(&mut sweep);
    // The training run's folder, once its first checkpoint is journaled.
    let mut folder = None;
    common::wait_until(
        || {
            folder = std::fs::read_dir(d.join("ck"))
                .into_iter()
                .flatten()
                .flatten()
                .map(|e| e.path())
                .find(|p| {
                    std::fs::read_to_string(p.join("events.jsonl"))
                        .is_ok_and(|j| j.contains("{\"checkpoint\":"))
                });
            folder.is_some()
        },
        Duration::from_secs(120),
    );
    let folder = folder.unwrap();
    std::fs::remove_dir_all(&folder).unwrap();
    let status = sweep.wait().unwrap();
    let out = said.finish();
    assert_eq!(status.code(), Some(1), "{out}");
    assert!(
        out.contains("was deleted or moved while")
            && out.contains(&folder.display().to_string())
            && out.contains("run `xfer run` again"),
        "{out}"
    );
    assert!(
        !folder.exists(),
        "the worker made no new folder for a checkpoint its journal would not see"
    );
    assert_eq!(
        common::sql(d, "db.sqlite", "SELECT count(*) FROM evaluations"),
        "count(*)\n0\n",
        "the evaluation waiting on it never ran"
    );
    let out = common::run_spec(d, "db.sqlite");
    common::succeeded(&out);
    assert_eq!(results(d, "db.sqlite"), results(clean.path(), "db.sqlite"));
}

#[test]
fn a_full_database_filesystem_stops_the_sweep_naming_it_and_the_rerun_finishes_identically() {
    use std::io::Write;
    use std::process::Stdio;
    let (dir, _) = fault_workspace();
    let d = dir.path();
    let fs = match Tmpfs::mount(&d.join("db"), "16m") {
        Ok(fs) => fs,
        Err(why) => return skipped("a_full_database_filesystem", &why),
    };
    let mut sweep = common::xfer(d)
        .args(["run", "spec.yaml", "--db", "db/x.sqlite"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = common::Said::collect(&mut sweep);
    // Once a job has started the tables are there; then the filesystem fills up.
    common::wait_until(|| said.has("started"), Duration::from_secs(120));
    let filler = d.join("db/filler");
    {
        let mut f = std::fs::File::create(&filler).unwrap();
        let block = vec![0u8; 64 << 10];
        while f.write_all(&block).is_ok() {}
        let _ = f.sync_all();
    }
    let status = sweep.wait().unwrap();
    let out = said.finish();
    assert_eq!(status.code(), Some(1), "{out}");
    assert!(
        out.contains("the database's filesystem is full")
            && out.contains(&format!(
                "the filesystem mounted at {} that holds the database db/x.sqlite is full",
                d.join("db").canonicalize().unwrap().display()
            ))
            && out.contains("free space where the database lives"),
        "{out}"
    );
    assert_eq!(common::integrity(&d.join("db/x.sqlite")), "ok");
    // Room again: one run finishes, and everything equals an uninterrupted run's.
    std::fs::remove_file(&filler).unwrap();
    let out = common::run_spec(d, "db/x.sqlite");
    common::succeeded(&out);
    let clean = clean_smoke();
    // The jobs stopped when the store failed checkpointed where they were
    // (as after Ctrl-C), as stop checkpoints, which are not results.
    assert_eq!(results(d, "db/x.sqlite"), clean);
    drop(fs);
}
