//! A matrix over settings end to end: `for_each` over a simulation parameter
//! and a DQN setting, run by real workers into a real SQLite file, asked by
//! value with `xfer sql`, and `transfer_metrics` paired within each value.
use crate::common;
use std::collections::BTreeMap;

/// Two densities × two learning rates × two tasks × two seeds: scratch runs,
/// their 10-iteration checkpoints as pretrained nets, and the fine-tunes
/// between the two tasks at the same values.
const SPEC: &str = "tasks: [right, left]
seeds: [0, 1]
checkpoints: checkpoints/axes
defaults:
  dqn: { eval_at: [0, 10, 20], eval_episodes: 4, replay_capacity: 500 }
  train: { checkpoint_every: 10 }
stages:
  scratch:
    for_each: { density: { sim.arrival_probability: [0.1, 0.2, 0.4] }, lr: { dqn.learning_rate: [0.001, 0.0003] }, task: tasks }
    train: { task: task, iterations: 20 }
  pretrain:
    for_each: { density: { sim.arrival_probability: [0.1, 0.2, 0.4] }, lr: { dqn.learning_rate: [0.001, 0.0003] }, task: tasks }
    train: { task: task, iterations: 10 }
  finetune:
    for_each: { density: { sim.arrival_probability: [0.1, 0.2, 0.4] }, lr: { dqn.learning_rate: [0.001, 0.0003] }, source: tasks, target: tasks }
    where: source != target
    train: { task: target, iterations: 20, init: \"pretrain[density, lr, source]\" }
";

#[test]
fn a_matrix_over_settings_runs_and_is_asked_by_value() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(d.join("spec.yaml"), SPEC).unwrap();
    let (code, plan, err) = common::call(d, &["plan", "spec.yaml", "--db", "db/a.sqlite"]);
    assert_eq!(code, 0, "{err}");
    // pretrain's jobs are scratch's 10-iteration checkpoints: 24 runs of scratch, 24 fine-tunes.
    assert!(
        plan.contains("48 train run(s)")
            && plan.contains("(density 3 × lr 2 × source 2 × target 2 × seeds 2)"),
        "{plan}"
    );
    let out = common::run_spec(d, "db/a.sqlite");
    common::succeeded(&out);
    assert!(String::from_utf8_lossy(&out.stdout).contains("48 job(s) ran"));

    // Each job's values, once per axis.
    let axes = common::sql(
        d,
        "db/a.sqlite",
        "SELECT axis, COUNT(*) FROM job_axes GROUP BY 1 ORDER BY 1",
    );
    assert_eq!(axes, "axis,COUNT(*)\ndensity,48\nlr,48\n");
    // Settings are applied: a run's stored parameters hold its value.
    let applied = common::sql(
        d,
        "db/a.sqlite",
        "SELECT COUNT(*) FROM jobs j JOIN job_axes a ON a.job_id = j.id AND a.axis = 'density' \
         WHERE instr(j.params, 'arrival_probability: ' || a.value || char(10)) > 0",
    );
    assert_eq!(applied, "COUNT(*)\n48\n");

    // Grouped by value: 3 densities × 2 pairs, each over both learning rates and seeds.
    let grouped = common::sql(
        d,
        "db/a.sqlite",
        "SELECT density, source, target, COUNT(*), AVG(jumpstart) FROM transfer_metrics GROUP BY 1, 2, 3 ORDER BY 1, 2, 3",
    );
    let rows: Vec<&str> = grouped.lines().skip(1).collect();
    assert_eq!(rows.len(), 6, "{grouped}");
    assert!(
        rows.iter().all(|r| r.split(',').nth(3) == Some("4")),
        "{grouped}"
    );

    // By hand: each fine-tune against the scratch run of the same target, seed, density and lr.
    let curves = common::sql(
        d,
        "db/a.sqlite",
        "SELECT source, target, seed, density, lr, iteration, success_rate FROM finetune_curves ORDER BY iteration",
    );
    type Cell = (String, String, String, String, String);
    let mut first: BTreeMap<Cell, f64> = BTreeMap::new();
    for line in curves.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let key = (
            f[0].into(),
            f[1].into(),
            f[2].into(),
            f[3].into(),
            f[4].into(),
        );
        first.entry(key).or_insert(f[6].parse().unwrap());
    }
    let view = common::sql(
        d,
        "db/a.sqlite",
        "SELECT source, target, seed, density, lr, jumpstart FROM transfer_metrics",
    );
    let lines: Vec<&str> = view.lines().skip(1).collect();
    assert_eq!(lines.len(), 24, "{view}");
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let ft = first[&(
            f[0].into(),
            f[1].into(),
            f[2].into(),
            f[3].into(),
            f[4].into(),
        )];
        let sc = first[&(
            "scratch".into(),
            f[1].into(),
            f[2].into(),
            f[3].into(),
            f[4].into(),
        )];
        let got: f64 = f[5].parse().unwrap();
        assert!((got - (ft - sc)).abs() < 1e-9, "{line}: {ft} - {sc}");
    }
    // The report decides each finding within each combination. By hand, the
    // jumpstart at one (density, lr): per seed, the mean over the two pairs of
    // fine-tuned minus scratch first success; over the two seeds, its mean and
    // 95% t interval (t = 12.706 with one degree of freedom).
    let (code, _, err) = common::call(d, &["report", "--db", "db/a.sqlite", "--out", "rep"]);
    assert_eq!(code, 0, "{err}");
    let md = std::fs::read_to_string(d.join("rep/report.md")).unwrap();
    assert!(!md.contains("left out"), "each job in its own combination");
    let at = md
        .find("(along_fine_tuning_jumpstart.svg)")
        .expect("a figure of the jumpstart along the axes");
    assert!(d.join("rep/along_fine_tuning_jumpstart.svg").exists());
    let table: Vec<&str> = md[at..]
        .lines()
        .skip_while(|l| !l.starts_with("| density | lr | seeds |"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .collect();
    assert_eq!(table.len(), 6, "{}", &md[at..]);
    let number = |s: &str| -> f64 {
        s.trim()
            .trim_start_matches('+')
            .replace('−', "-")
            .parse()
            .unwrap()
    };
    for row in table {
        let f: Vec<&str> = row.split('|').map(str::trim).collect();
        let (density, lr) = (f[1], f[2]);
        assert!(
            md.contains(&format!("\n## density {density} · lr {lr}\n")),
            "{density} {lr}"
        );
        let diffs: Vec<f64> = ["0", "1"]
            .iter()
            .map(|seed| {
                let jump = |s: &str, t: &str| {
                    let key = |src: &str| {
                        (
                            src.to_string(),
                            t.to_string(),
                            seed.to_string(),
                            density.to_string(),
                            lr.to_string(),
                        )
                    };
                    first[&key(s)] - first[&key("scratch")]
                };
                (jump("right", "left") + jump("left", "right")) / 2.0
            })
            .collect();
        let mean = (diffs[0] + diffs[1]) / 2.0;
        let sd = ((diffs[0] - mean).powi(2) + (diffs[1] - mean).powi(2)).sqrt();
        let half = 12.706_204_7 * sd / 2f64.sqrt();
        let (lo, hi) = ((mean - half).max(-1.0), (mean + half).min(1.0));
        // "+12.5 points [−3.0, +28.0]"
        let (m, rest) = f[4].split_once(" points [").expect(f[4]);
        let (l, h) = rest.trim_end_matches(']').split_once(", ").unwrap();
        for (got, want) in [(m, mean), (l, lo), (h, hi)] {
            assert!(
                (number(got) - 100.0 * want).abs() < 0.051,
                "{row}: {got} vs {}",
                100.0 * want
            );
        }
        let verdict = if mean - half > 0.0 {
            "supported"
        } else if mean + half < 0.0 {
            "**not supported** (contradicted)"
        } else {
            "**not supported**"
        };
        assert_eq!(f[5], verdict, "{row}");
    }
}

#[test]
fn a_matrix_over_ten_thousand_jobs_needs_yes() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let values: Vec<String> = (1..=101)
        .map(|i| format!("{}", i as f64 / 1000.0))
        .collect();
    let spec = format!(
        "tasks: [right, left, left2, forward, challenge]\nseeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16, 17, 18, 19]\nstages:\n  scratch:\n    for_each: {{ lr: {{ dqn.learning_rate: [{}] }}, task: tasks }}\n    train: {{ task: task, iterations: 100 }}\n",
        values.join(", ")
    );
    std::fs::write(d.join("big.yaml"), spec).unwrap();
    let (code, out, err) = common::call(d, &["plan", "big.yaml", "--db", "db/b.sqlite"]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(
        err.contains("the plan has 10100 jobs") && err.contains("--yes"),
        "{err}"
    );
    let (code, out, err) = common::call(d, &["run", "big.yaml", "--db", "db/b.sqlite"]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(!d.join("db/b.sqlite").exists(), "nothing stored");
    let (code, out, err) = common::call(d, &["plan", "big.yaml", "--db", "db/b.sqlite", "--yes"]);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("(lr 101 × task 5 × seeds 20)"),
        "{}",
        &out[..out.len().min(2000)]
    );
}
