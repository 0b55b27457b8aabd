//! Spec validation: every problem at once, with file:line:col and a hint.
use std::path::Path;

use xfer::spec;

fn errors(file: &str) -> String {
    spec::load(Path::new(file)).unwrap_err().to_string()
}

#[test]
fn the_shipped_experiments_are_valid() {
    for f in ["experiments/full.yaml", "experiments/smoke.yaml"] {
        let s = spec::load(Path::new(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert_eq!(s.stages.len(), 5);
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
