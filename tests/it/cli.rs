//! The `xfer` binary: user-facing messages and exit codes.
use crate::common;

#[test]
fn unknown_task_lists_the_valid_ones() {
    let (code, _, err) = common::call(common::root(), &["sim", "lefty", "--episodes", "1"]);
    assert_eq!(code, 2);
    insta::assert_snapshot!(err);
}

#[test]
fn invalid_parameters_are_all_reported_with_a_nonzero_exit() {
    let (code, _, err) = common::call(
        common::root(),
        &[
            "sim",
            "right",
            "--set",
            "arrival_probability=-0.1",
            "--set",
            "lanes=0",
            "--set",
            "step_length=0",
        ],
    );
    assert_eq!(code, 2);
    insta::assert_snapshot!(err);
}

#[test]
fn unknown_parameter_names_the_valid_keys() {
    let (code, _, err) = common::call(common::root(), &["sim", "right", "--set", "arrival=0.3"]);
    assert_eq!(code, 2);
    assert!(err.contains("arrival_probability"), "{err}");
}

#[test]
fn sim_prints_rates_with_wilson_intervals_and_time_to_cross() {
    let (code, out, err) = common::call(
        common::root(),
        &[
            "sim",
            "forward",
            "--policy",
            "ttc",
            "--episodes",
            "20",
            "--seed",
            "3",
        ],
    );
    assert_eq!(code, 0, "{err}");
    for needle in [
        "success",
        "collision",
        "timeout",
        "95% Wilson",
        "mean time to cross",
    ] {
        assert!(out.contains(needle), "{needle} missing from:\n{out}");
    }
}

#[test]
fn render_writes_an_svg_with_the_ego_and_traffic() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("left.svg");
    let (code, _, err) = common::call(
        common::root(),
        &[
            "sim",
            "left",
            "--episodes",
            "0",
            "--render",
            path.to_str().unwrap(),
        ],
    );
    assert_eq!(code, 0, "{err}");
    let svg = std::fs::read_to_string(&path).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("#1f6fd6") && svg.matches("<rect").count() >= 3
    );
}

#[test]
fn run_on_a_missing_spec_says_which_file() {
    let (code, _, err) = common::call(
        common::root(),
        &["run", "no/such/spec.yaml", "--db", "/nonexistent/x.sqlite"],
    );
    assert_eq!(code, 2);
    assert!(
        err.contains("no/such/spec.yaml:1:1: cannot read the spec"),
        "{err}"
    );
}

#[test]
fn a_stall_timeout_flag_must_be_a_positive_finite_number_of_seconds() {
    for (given, says) in [
        ("0", "must be a positive number of seconds"),
        ("inf", "must be a finite number"),
        ("-1", "must be a positive"),
        ("5m", "is not a number of seconds"),
    ] {
        let (code, _, err) = common::call(
            common::root(),
            &[
                "run",
                "no/such/spec.yaml",
                "--db",
                "/nonexistent/x.sqlite",
                &format!("--stall-timeout={given}"),
            ],
        );
        assert_eq!(code, 2, "{given}: {err}");
        assert!(
            err.contains("--stall-timeout") && err.contains(says),
            "{given}: {err}"
        );
    }
}

#[test]
fn sql_without_a_database_gives_a_hint() {
    let (code, _, err) = common::call(
        common::root(),
        &["sql", "SELECT 1", "--db", "/nonexistent/x.sqlite"],
    );
    assert_eq!(code, 1);
    assert!(
        err.contains("no database at /nonexistent/x.sqlite") && err.contains("xfer run"),
        "{err}"
    );
}

#[test]
fn train_evaluates_at_the_points_of_eval_at_and_refuses_them_out_of_order() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("run");
    let out = out.to_str().unwrap();
    let (code, _, err) = common::call(
        common::root(),
        &[
            "train",
            "right",
            "--iterations",
            "10",
            "--out",
            out,
            "--dqn",
            "eval_at=[0, 5, 3]",
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("iteration 3 comes after 5") && err.contains("increasing order"),
        "{err}"
    );
    // eval_at replaces the default schedule (every 1000 from 0) unless --eval-every is given too.
    let (code, _, err) = common::call(
        common::root(),
        &[
            "train",
            "right",
            "--iterations",
            "10",
            "--out",
            out,
            "--eval-every",
            "5",
            "--dqn",
            "eval_at=[0, 3]",
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("cannot be combined with eval_every"), "{err}");
    let (code, _, err) = common::call(
        common::root(),
        &[
            "train",
            "right",
            "--iterations",
            "10",
            "--out",
            out,
            "--checkpoint-every",
            "10",
            "--eval-episodes",
            "2",
            "--dqn",
            "eval_at=[0, 3, 10]",
            "--dqn",
            "replay_capacity=500",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let curve = std::fs::read_to_string(dir.path().join("run/curve.csv")).unwrap();
    let at: Vec<&str> = curve
        .lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap())
        .collect();
    assert_eq!(at, ["0", "3", "10"], "{curve}");
}
