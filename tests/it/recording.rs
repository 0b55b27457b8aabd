//! Recorded intersections end to end: `xfer record` on real SUMO, the
//! shipped synthetic recordings replayed, bad files refused with file:line,
//! and the sim-to-real experiment on real workers, libtorch and SQLite.
use crate::common;
use std::path::{Path, PathBuf};

fn shipped(name: &str) -> String {
    common::root()
        .join("recordings/synthetic-left")
        .join(name)
        .display()
        .to_string()
}

/// A copy of the shipped train recording with its CSV body replaced.
fn with_tracks(dir: &Path, csv: &str) -> PathBuf {
    let yaml = std::fs::read_to_string(shipped("train.yaml")).unwrap();
    std::fs::write(dir.join("train.yaml"), yaml).unwrap();
    std::fs::write(dir.join("train.csv"), csv).unwrap();
    dir.join("train.yaml")
}

const HEADER: &str = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width\n";

#[test]
fn record_writes_a_labelled_synthetic_recording_deterministically() {
    let dir = tempfile::tempdir().unwrap();
    let (code, out, err) = common::call(
        dir.path(),
        &[
            "record",
            "--out",
            "a/rec.yaml",
            "--seconds",
            "30",
            "--seed",
            "4",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("SYNTHETIC") && out.contains("tracks"), "{out}");
    let yaml = std::fs::read_to_string(dir.path().join("a/rec.yaml")).unwrap();
    assert!(
        yaml.starts_with("# SYNTHETIC RECORDING")
            && yaml.contains("synthetic: true")
            && yaml.contains("labels: [["),
        "{yaml}"
    );
    let csv = std::fs::read_to_string(dir.path().join("a/rec.csv")).unwrap();
    assert!(csv.starts_with(HEADER.trim_end()), "{}", &csv[..100]);
    // The same seed gives the same files; nothing temporary is left behind.
    let (code, _, err) = common::call(
        dir.path(),
        &[
            "record",
            "--out",
            "b/rec.yaml",
            "--seconds",
            "30",
            "--seed",
            "4",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.path().join("b/rec.csv")).unwrap(),
        csv
    );
    assert_eq!(std::fs::read_dir(dir.path().join("a")).unwrap().count(), 2);
    // Noise and dropouts are applied: the rows differ from a clean recording.
    let (code, out, _) = common::call(
        dir.path(),
        &[
            "record",
            "--out",
            "c/rec.yaml",
            "--seconds",
            "30",
            "--seed",
            "4",
            "--position-noise",
            "0",
            "--speed-noise",
            "0",
            "--heading-noise",
            "0",
            "--dropout",
            "0",
        ],
    );
    assert_eq!(code, 0);
    assert!(out.contains("(0 dropped"), "{out}");
    assert_ne!(
        std::fs::read_to_string(dir.path().join("c/rec.csv")).unwrap(),
        csv
    );
    // Without labels, replay decides by geometry: blind go collides far more than TTC.
    let (code, _, err) = common::call(
        dir.path(),
        &[
            "record",
            "--out",
            "g/rec.yaml",
            "--seconds",
            "60",
            "--seed",
            "5",
            "--no-labels",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(!std::fs::read_to_string(dir.path().join("g/rec.yaml"))
        .unwrap()
        .contains("labels:"));
    let rate = |policy: &str, what: &str| -> f64 {
        let (code, out, err) = common::call(
            dir.path(),
            &["sim", "g/rec.yaml", "--policy", policy, "--episodes", "300"],
        );
        assert_eq!(code, 0, "{err}");
        out.lines()
            .find(|l| l.contains(what))
            .unwrap()
            .split('%')
            .next()
            .unwrap()
            .split_whitespace()
            .last()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!(rate("go", "collision") > rate("ttc", "collision") + 20.0);
    // Bad options are refused.
    let (code, _, err) = common::call(
        dir.path(),
        &["record", "--out", "d/rec.yaml", "--dropout", "1.5"],
    );
    assert_eq!(code, 2);
    assert!(err.contains("dropout") && err.contains("[0, 1)"), "{err}");
}

#[test]
fn the_shipped_recordings_replay_like_a_task() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["train.yaml", "test.yaml"] {
        let yaml = std::fs::read_to_string(shipped(name)).unwrap();
        assert!(
            yaml.contains("SYNTHETIC") && yaml.contains("synthetic: true"),
            "{name} must say it is synthetic"
        );
    }
    let (code, ttc, err) = common::call(
        dir.path(),
        &[
            "sim",
            &shipped("train.yaml"),
            "--policy",
            "ttc",
            "--episodes",
            "300",
        ],
    );
    assert_eq!(code, 0, "{err}");
    let (_, go, _) = common::call(
        dir.path(),
        &[
            "sim",
            &shipped("train.yaml"),
            "--policy",
            "go",
            "--episodes",
            "300",
        ],
    );
    let rate = |s: &str| -> f64 {
        s.lines()
            .find(|l| l.contains("success"))
            .unwrap()
            .split('%')
            .next()
            .unwrap()
            .split_whitespace()
            .last()
            .unwrap()
            .parse()
            .unwrap()
    };
    assert!(
        rate(&ttc) > rate(&go) + 20.0,
        "TTC should beat blind go on the recording:\n{ttc}\n{go}"
    );
    let (_, again, _) = common::call(
        dir.path(),
        &[
            "sim",
            &shipped("train.yaml"),
            "--policy",
            "ttc",
            "--episodes",
            "300",
        ],
    );
    assert_eq!(again, ttc, "same seed, same episodes");
    let (code, _, err) = common::call(
        dir.path(),
        &[
            "sim",
            &shipped("test.yaml"),
            "--episodes",
            "0",
            "--render",
            "scene.svg",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert!(std::fs::read_to_string(dir.path().join("scene.svg"))
        .unwrap()
        .contains("<svg"));
}

/// The points, px, of every polyline of `class` in an SVG.
fn points_of(svg: &str, class: &str) -> Vec<Vec<(f64, f64)>> {
    svg.lines()
        .filter(|l| l.contains(&format!(r#"class="{class}""#)))
        .map(|l| {
            let points = l
                .split(r#"points=""#)
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap();
            points
                .split(' ')
                .map(|xy| {
                    let (x, y) = xy.split_once(',').unwrap();
                    (x.parse().unwrap(), y.parse().unwrap())
                })
                .collect()
        })
        .collect()
}

#[test]
fn render_draws_a_recording_with_its_zone_and_tracks_and_refuses_tracks_for_a_sumo_task() {
    let dir = tempfile::tempdir().unwrap();
    let render = |extra: &[&str], out: &str| -> String {
        let mut args = vec!["sim", "train.yaml", "--episodes", "0", "--render", out];
        args.extend_from_slice(extra);
        let (code, _, err) = common::call(dir.path(), &args);
        assert_eq!(code, 0, "{err}");
        std::fs::read_to_string(dir.path().join(out)).unwrap()
    };
    for ext in ["yaml", "csv"] {
        std::fs::copy(
            shipped(&format!("train.{ext}")),
            dir.path().join(format!("train.{ext}")),
        )
        .unwrap();
    }
    let plain = render(&[], "plain.svg");
    let episode = render(&["--render-tracks"], "episode.svg");
    let all = render(&["--render-tracks", "all"], "all.svg");
    assert!(!plain.contains(r#"class="track""#));
    for svg in [&plain, &episode, &all] {
        assert_eq!(
            svg.matches(r#"class="conflict-zone""#).count(),
            1,
            "the zone is outlined"
        );
        assert!(
            svg.contains("conflict zone outlined"),
            "and the legend says so"
        );
    }
    // The whole recording's 23 tracks, fewer over one episode's 20 s.
    assert!(
        all.contains("23 recorded tracks, over the whole recording"),
        "{}",
        &all[..600]
    );
    let (on_all, on_episode) = (points_of(&all, "track"), points_of(&episode, "track"));
    assert!(
        on_all.len() >= 23 && !on_episode.is_empty() && on_episode.len() < on_all.len(),
        "{} {}",
        on_all.len(),
        on_episode.len()
    );
    assert!(episode.contains("over episode 0 ("));
    // Every track point lies inside the picture and below its header band.
    let number = |svg: &str, key: &str| -> f64 {
        svg.split(key)
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    };
    let view: Vec<f64> = all
        .split(r#"viewBox=""#)
        .nth(1)
        .unwrap()
        .split('"')
        .next()
        .unwrap()
        .split(' ')
        .map(|v| v.parse().unwrap())
        .collect();
    let (w, h) = (view[2], view[3]);
    assert_eq!(
        (
            view[0],
            view[1],
            number(&all, r#"width=""#),
            number(&all, r#"height=""#)
        ),
        (0.0, 0.0, w, h)
    );
    let header = number(&all, r#"<clipPath id="scene"><rect x="0" y=""#);
    assert!(header > 20.0 && header < h / 2.0, "header {header} of {h}");
    for (x, y) in on_all.iter().flatten() {
        assert!(
            (0.0..=w).contains(x) && (header..=h).contains(y),
            "({x}, {y}) outside {w}×{h} below {header}"
        );
    }
    // Tracks are a recording's: a SUMO task refuses them, before starting SUMO, and writes nothing.
    let (code, _, err) = common::call(
        dir.path(),
        &[
            "sim",
            "left",
            "--episodes",
            "0",
            "--render",
            "left.svg",
            "--render-tracks",
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("--render-tracks")
            && err.contains("`left` is a SUMO task")
            && err.contains("hint:"),
        "{err}"
    );
    assert!(!dir.path().join("left.svg").exists());
    let (code, _, err) = common::call(
        dir.path(),
        &["sim", "train.yaml", "--episodes", "0", "--render-tracks"],
    );
    assert_eq!(code, 2, "--render-tracks needs --render: {err}");
}

#[test]
fn bad_tracks_are_refused_with_file_and_line() {
    let row = |t: u64, ms: u64, x: &str| format!("{t},1,{ms},car,{x},1.6,-17,0,3.14,5,1.8\n");
    let cases: Vec<(String, &str, &str)> = vec![
        (String::new(), "empty", "train.csv:1:"),
        (
            "track_id,frame_id,timestamp_ms,x,y\n1,1,100,0,0\n".into(),
            "missing columns `agent_type`, `vx`, `vy`, `psi_rad`, `length`, `width`",
            "train.csv:1:",
        ),
        (
            format!("{HEADER}{}{}", row(1, 100, "10"), row(1, 50, "9")),
            "time goes backwards",
            "train.csv:3:",
        ),
        (
            format!("{HEADER}{}{}", row(1, 100, "10"), row(2, 100, "NaN")),
            "`x` = `NaN` is not a finite number",
            "train.csv:3:",
        ),
        (
            format!("{HEADER}{}", row(1, 100, "5000")),
            "outside the map bounds",
            "train.csv:2:",
        ),
        (HEADER.to_owned(), "no rows", "train.csv:1:"),
    ];
    for (csv, message, at) in cases {
        let dir = tempfile::tempdir().unwrap();
        let yaml = with_tracks(dir.path(), &csv);
        let (code, _, err) = common::call(
            dir.path(),
            &["sim", &yaml.display().to_string(), "--episodes", "1"],
        );
        assert_eq!(code, 2, "{err}");
        assert!(
            err.contains(message) && err.contains(at),
            "expected `{message}` at {at}:\n{err}"
        );
        assert!(err.contains("hint:"), "{err}");
    }
    // A broken intersection file points at its own line.
    let dir = tempfile::tempdir().unwrap();
    let yaml = with_tracks(dir.path(), &format!("{HEADER}{}", row(1, 100, "10")));
    let text = std::fs::read_to_string(&yaml)
        .unwrap()
        .replace("turn_speed:", "turn_speed: -1\nunused:");
    std::fs::write(&yaml, text).unwrap();
    let (code, _, err) = common::call(dir.path(), &["sim", &yaml.display().to_string()]);
    assert_eq!(code, 2);
    assert!(
        err.contains("train.yaml:") && err.contains("unused"),
        "{err}"
    );
}

/// The sim-to-real spec with tiny budgets, on the shipped recordings.
fn tiny_real_spec(dir: &Path) {
    let text = std::fs::read_to_string(common::root().join("experiments/real.yaml"))
        .unwrap()
        .replace(
            "../recordings/",
            &format!("{}/recordings/", common::root().display()),
        )
        .replace(
            "eval_every: 250, eval_episodes: 100",
            "eval_every: 20, eval_episodes: 20, replay_capacity: 2000",
        )
        .replace("checkpoint_every: 1000", "checkpoint_every: 20")
        .replace("iterations: 10000", "iterations: 40")
        .replace("iterations: 5000", "iterations: 60");
    std::fs::write(dir.join("spec.yaml"), text).unwrap();
}

#[test]
fn the_sim_to_real_experiment_stores_four_curves_and_reports_them() {
    let dir = tempfile::tempdir().unwrap();
    tiny_real_spec(dir.path());
    let (code, _, err) = common::call(dir.path(), &["run", "spec.yaml", "--db", "real.sqlite"]);
    assert_eq!(code, 0, "{err}");
    let (code, out, err) = common::call(
        dir.path(),
        &[
            "sql",
            "SELECT source, eval_task, COUNT(*) AS points FROM sim_to_real_curves GROUP BY source, eval_task ORDER BY source, eval_task",
            "--db",
            "real.sqlite",
            "--csv",
        ],
    );
    assert_eq!(code, 0, "{err}");
    assert_eq!(out, "source,eval_task,points\nleft,real_test,4\nleft,real_train,4\nscratch,real_test,4\nscratch,real_train,4\n");
    let (_, out, _) = common::call(
        dir.path(),
        &[
            "sql",
            "SELECT name, synthetic, tracks FROM recordings ORDER BY name",
            "--db",
            "real.sqlite",
            "--csv",
        ],
    );
    assert!(
        out.starts_with("name,synthetic,tracks\nreal_test,1,") && out.contains("\nreal_train,1,"),
        "{out}"
    );
    // Running again does nothing.
    let (code, out, err) = common::call(dir.path(), &["run", "spec.yaml", "--db", "real.sqlite"]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("0 job(s) ran"), "{out}");
    let (code, out, err) = common::call(
        dir.path(),
        &["report", "--db", "real.sqlite", "--out", "report"],
    );
    assert_eq!(code, 0, "{err}");
    // A partial database: the report says what it lacks.
    assert!(
        out.contains("not in this database: direct-copy evaluations"),
        "{out}"
    );
    let md = std::fs::read_to_string(dir.path().join("report/report.md")).unwrap();
    assert!(
        md.contains("## Not in this database") && md.contains("reverse-transfer evaluations"),
        "{md}"
    );
    assert!(
        md.contains("Sim-to-real")
            && md.contains("real_train")
            && md.contains("real_test")
            && md.contains("synthetic"),
        "{md}"
    );
    // Only recordings were fine-tuned on: no simulated Fig. 3, and the real-data section instead.
    assert!(
        md.contains("fine-tuning learning curves between simulated tasks")
            && md.contains("### Sim-to-real (Fig. 5)"),
        "{md}"
    );
    assert!(
        md.contains("| Sim-to-real |")
            && md.contains("One seed only")
            && md.contains("not testable with one seed"),
        "{md}"
    );
    common::report_renders_in_headless_chromium(
        &dir.path().join("report"),
        &["sim_to_real_real_train"],
    );
    assert!(
        dir.path()
            .join("report/sim_to_real_real_train.svg")
            .exists()
            && dir
                .path()
                .join("report/sim_to_real_real_train.png")
                .exists()
    );
}

#[test]
fn a_spec_with_a_bad_recording_runs_nothing_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("rec");
    std::fs::create_dir(&rec).unwrap();
    let yaml = with_tracks(
        &rec,
        &format!(
            "{HEADER}1,1,100,car,10,1.6,-17,0,3.14,5,1.8\n1,2,100,car,9,1.6,-17,0,3.14,5,1.8\n"
        ),
    );
    let spec = format!(
        "recordings:\n  mine: {}\nstages:\n  s:\n    train: {{ task: mine, iterations: 10 }}\n  t:\n    train: {{ task: minee, iterations: 10 }}\n",
        yaml.display()
    );
    std::fs::write(dir.path().join("spec.yaml"), spec).unwrap();
    let (code, _, err) = common::call(dir.path(), &["run", "spec.yaml", "--db", "x.sqlite"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("spec.yaml:2:9")
            && err.contains("train.csv:3:")
            && err.contains("time goes backwards"),
        "{err}"
    );
    assert!(
        !dir.path().join("x.sqlite").exists(),
        "nothing may be written for an invalid spec"
    );
    assert!(!dir.path().join("checkpoints").exists());
}

#[test]
fn training_on_a_recording_resumes_exactly_with_curves_on_train_and_test() {
    use xfer::rl::config::DqnConfig;
    use xfer::rl::train::{self, TrainRequest};
    use xfer::sim::{SimParams, Task};
    let open = |name: &str, file: &str| {
        Task::recording(
            name,
            &common::root().join("recordings/synthetic-left").join(file),
        )
        .unwrap()
        .0
    };
    let (on_train, on_test) = (
        open("real_train", "train.yaml"),
        open("real_test", "test.yaml"),
    );
    let req = |out: &Path, iterations| TrainRequest {
        task: on_train.clone(),
        curve_on: vec![on_train.clone(), on_test.clone()],
        sim: SimParams::default(),
        config: DqnConfig {
            eval_every: 10,
            eval_episodes: 10,
            replay_capacity: 500,
            ..DqnConfig::default()
        },
        seed: 3,
        iterations,
        out: out.to_owned(),
        init: None,
        checkpoint_every: 10,
        extra_checkpoints: Default::default(),
        stop: None,
    };
    let run = |r: &TrainRequest| {
        let mut env = xfer::sim::open(&r.task, r.sim.clone()).unwrap();
        train::train(r, env.as_mut(), |_| {}).unwrap()
    };
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let straight = run(&req(a.path(), 40));
    run(&req(b.path(), 20));
    let resumed = run(&req(b.path(), 40));
    assert!(
        straight.same_state(&resumed),
        "a resumed run must equal a straight one"
    );
    let curve = std::fs::read_to_string(a.path().join("curve.csv")).unwrap();
    assert_eq!(
        curve,
        std::fs::read_to_string(b.path().join("curve.csv")).unwrap()
    );
    // Points at 0, 10, …, 40, each on both recordings, in curve_on order.
    let tasks: Vec<&str> = curve
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap())
        .collect();
    assert_eq!(tasks, ["real_train", "real_test"].repeat(5), "{curve}");
}

#[test]
fn curves_cannot_be_evaluated_on_another_sumo_task_and_recordings_cannot_take_task_names() {
    let dir = tempfile::tempdir().unwrap();
    let spec =
        format!("recordings:\n  left: {}\nstages:\n  s:\n    train: {{ task: right, iterations: 10, curve_on: [right, forward] }}\n", shipped("train.yaml"));
    std::fs::write(dir.path().join("spec.yaml"), spec).unwrap();
    let (code, _, err) = common::call(dir.path(), &["plan", "spec.yaml"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("spec.yaml:2:3: `left` cannot name a recording"),
        "{err}"
    );
    assert!(
        err.contains("spec.yaml:5:61")
            && err.contains("cannot be evaluated on the SUMO task `forward`"),
        "{err}"
    );
}

#[test]
fn xfer_train_on_a_recording_evaluates_its_curve_on_train_and_test() {
    let dir = tempfile::tempdir().unwrap();
    let (train, test) = (shipped("train.yaml"), shipped("test.yaml"));
    let args = [
        "train",
        &train,
        "--iterations",
        "20",
        "--out",
        "run",
        "--eval-every",
        "10",
        "--eval-episodes",
        "5",
        "--curve-on",
        &train,
        "--curve-on",
        &test,
        "--dqn",
        "replay_capacity=500",
    ];
    let (code, out, err) = common::call(dir.path(), &args);
    assert_eq!(code, 0, "{err}");
    assert!(
        out.contains("(iteration 20, on train)") && out.contains("(iteration 20, on test)"),
        "{out}"
    );
    let curve = std::fs::read_to_string(dir.path().join("run/curve.csv")).unwrap();
    assert_eq!(curve.lines().count(), 1 + 3 * 2, "{curve}");
    // Asking a run's curve for another SUMO task is refused before training.
    let (code, _, err) = common::call(
        dir.path(),
        &[
            "train",
            "left",
            "--iterations",
            "5",
            "--out",
            "run2",
            "--curve-on",
            "right",
        ],
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("cannot be evaluated on the SUMO task `right`"),
        "{err}"
    );
}

#[test]
fn editing_or_renaming_a_recording_changes_the_runs_that_use_it_and_only_those() {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("recordings/synthetic-left");
    std::fs::create_dir_all(&rec).unwrap();
    for f in ["train.yaml", "train.csv", "test.yaml", "test.csv"] {
        std::fs::copy(
            common::root().join("recordings/synthetic-left").join(f),
            rec.join(f),
        )
        .unwrap();
    }
    std::fs::create_dir(dir.path().join("experiments")).unwrap();
    std::fs::copy(
        common::root().join("experiments/real.yaml"),
        dir.path().join("experiments/real.yaml"),
    )
    .unwrap();
    let ids = || -> Vec<String> {
        let (code, out, err) = common::call(
            dir.path(),
            &["plan", "experiments/real.yaml", "--db", "none.sqlite"],
        );
        assert_eq!(code, 0, "{err}");
        out.lines()
            .filter(|l| l.contains("(new)"))
            .map(|l| l.split_whitespace().rev().nth(1).unwrap().to_owned())
            .collect()
    };
    let before = ids();
    assert_eq!(before.len(), 3);
    // Renaming the test recording changes the two runs whose curves use it, not the pretrain.
    let spec = dir.path().join("experiments/real.yaml");
    let text = std::fs::read_to_string(&spec).unwrap();
    std::fs::write(&spec, text.replace("real_test", "held_out")).unwrap();
    let renamed = ids();
    assert_eq!(
        renamed.iter().filter(|id| before.contains(id)).count(),
        1,
        "{before:?} → {renamed:?}"
    );
    std::fs::write(&spec, text).unwrap();
    assert_eq!(ids(), before);
    // Editing one value of the train tracks changes the two runs trained on it, not the pretrain.
    let csv = std::fs::read_to_string(rec.join("train.csv")).unwrap();
    let mut lines: Vec<String> = csv.lines().map(str::to_owned).collect();
    lines[5] = lines[5].replacen(",car,", ",truck,", 1);
    std::fs::write(rec.join("train.csv"), lines.join("\n") + "\n").unwrap();
    let after = ids();
    let kept: Vec<&String> = after.iter().filter(|id| before.contains(id)).collect();
    assert_eq!(
        kept.len(),
        1,
        "only the pretrain on SUMO keeps its id: {before:?} → {after:?}"
    );
}
