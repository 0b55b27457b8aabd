//! The PostgreSQL store against a real private server
//! (scripts/postgres_server.sh): the same sweeps store the same rows as in
//! SQLite, `xfer report` and `xfer status` work on it, `xfer sql` is
//! read-only there, and the run lock holds.
use crate::common;
use std::path::Path;
use std::process::Command;

/// A private server for one test, stopped when dropped.
struct Server {
    dir: tempfile::TempDir,
    url: String,
}

impl Server {
    fn start() -> Server {
        let dir = tempfile::tempdir().unwrap();
        let out = Command::new(common::root().join("scripts/postgres_server.sh"))
            .arg("start")
            .arg(dir.path().join("pg"))
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "postgres_server.sh start: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let stdout = String::from_utf8(out.stdout).unwrap();
        let url = stdout
            .trim()
            .strip_prefix("export DATABASE_URL=")
            .unwrap_or_else(|| panic!("unexpected output: {stdout}"))
            .to_owned();
        Server { dir, url }
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        let _ = Command::new(common::root().join("scripts/postgres_server.sh"))
            .arg("stop")
            .arg(self.dir.path().join("pg"))
            .status();
    }
}

/// The smoke spec in `dir`, its recordings resolved from the repository.
fn smoke(dir: &Path) {
    let text = std::fs::read_to_string(common::root().join("experiments/smoke.yaml"))
        .unwrap()
        .replace(
            "../recordings/",
            &format!("{}/recordings/", common::root().display()),
        );
    std::fs::write(dir.join("smoke.yaml"), text).unwrap();
}

/// The smoke spec and a tiny sim-to-real spec (recordings from the repository).
fn workspace() -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    smoke(dir.path());
    let real = std::fs::read_to_string(common::root().join("experiments/real.yaml"))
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
        .replace("iterations: 5000", "iterations: 60")
        // The smoke spec has a sim-to-real arm of its own on seeds 0 and 1: another seed keeps
        // the two specs' runs in different roles (the views pool the runs of one role and seed).
        .replace("seeds: [0]", "seeds: [5]");
    std::fs::write(dir.path().join("real.yaml"), real).unwrap();
    dir
}

/// Every stored result that does not depend on where or when it ran, in a
/// canonical order: the tables without times and paths, and every view.
fn contents(dir: &Path, db: &str, views: &[String]) -> Vec<(String, String)> {
    let tables = [
        "SELECT id, kind, task, seed, iterations, init_job, init_iteration, model_job, model_iteration, episodes, eval_seed, params, status, progress, checkpoint_sha256, recording_sha256 FROM jobs ORDER BY id",
        "SELECT * FROM stage_jobs ORDER BY spec_file, stage, bindings, seed",
        "SELECT sha256, name, synthetic, source, tracks, rows, duration_s FROM recordings ORDER BY sha256",
        "SELECT * FROM curve_points ORDER BY job_id, eval_task, iteration",
        "SELECT * FROM evaluations ORDER BY job_id",
        "SELECT job_id, iteration, sha256, numerics FROM checkpoints ORDER BY job_id, iteration",
        "SELECT job_id, status, error FROM attempts ORDER BY job_id, id",
        "SELECT spec_file, spec_sha256, status FROM sweeps ORDER BY id",
    ];
    let mut out: Vec<(String, String)> = tables
        .iter()
        .map(|q| (q.to_string(), common::sql(dir, db, q)))
        .collect();
    for v in views {
        // Views have no order of their own: sort the rows.
        let csv = common::sql(dir, db, &format!("SELECT * FROM {v}"));
        let mut lines: Vec<&str> = csv.lines().collect();
        let header = if lines.is_empty() {
            ""
        } else {
            lines.remove(0)
        };
        lines.sort_unstable();
        out.push((v.clone(), format!("{header}\n{}", lines.join("\n"))));
    }
    out
}

/// Equal CSV, but for reals within 1e-12 (relative): SQLite sums reals with
/// compensation, PostgreSQL without, so AVG and SUM of three or more can
/// differ in the last bits.
fn same_csv(x: &str, y: &str) -> bool {
    let (xs, ys): (Vec<&str>, Vec<&str>) = (x.lines().collect(), y.lines().collect());
    xs.len() == ys.len()
        && xs.iter().zip(&ys).all(|(a, b)| {
            let (ca, cb): (Vec<&str>, Vec<&str>) = (a.split(',').collect(), b.split(',').collect());
            ca.len() == cb.len()
                && ca.iter().zip(&cb).all(|(p, q)| {
                    p == q
                        || match (p.parse::<f64>(), q.parse::<f64>()) {
                            (Ok(u), Ok(v)) => {
                                (u - v).abs() <= 1e-12 * u.abs().max(v.abs()).max(1.0)
                            }
                            _ => false,
                        }
                })
        })
}

#[test]
fn sweeps_into_postgres_store_the_rows_sqlite_stores_and_report_the_same() {
    let pg = Server::start();
    let (lite, post) = (workspace(), workspace());
    for spec in ["smoke.yaml", "real.yaml"] {
        let (code, _, err) = common::call(lite.path(), &["run", spec, "--db", "x.sqlite"]);
        assert_eq!(code, 0, "sqlite {spec}: {err}");
        let (code, out, err) = common::call(post.path(), &["run", spec, "--db", &pg.url]);
        assert_eq!(code, 0, "postgres {spec}: {err}");
        assert!(out.contains(&pg.url), "the run names its database: {out}");
    }
    // The same views on both sides.
    let lite_views = common::sql(
        lite.path(),
        "x.sqlite",
        "SELECT name FROM sqlite_master WHERE type = 'view' ORDER BY name",
    );
    let pg_views = common::sql(post.path(), &pg.url, "SELECT table_name AS name FROM information_schema.views WHERE table_schema = 'public' ORDER BY name");
    assert_eq!(lite_views, pg_views);
    let views: Vec<String> = lite_views.lines().skip(1).map(str::to_owned).collect();
    assert!(views.len() >= 10, "{views:?}");
    let (a, b) = (
        contents(lite.path(), "x.sqlite", &views),
        contents(post.path(), &pg.url, &views),
    );
    for ((what, x), (_, y)) in a.iter().zip(&b) {
        assert!(
            same_csv(x, y),
            "{what} differs between SQLite and PostgreSQL:\n{x}\n---\n{y}"
        );
    }
    // Something was compared: curves, evaluations, sim-to-real, transfer metrics.
    for (what, rows) in &a {
        if what.contains("curve_points")
            || what == "transfer_metrics"
            || what == "sim_to_real_curves"
            || what.contains("FROM evaluations")
        {
            assert!(rows.lines().count() > 2, "{what} is empty");
        }
    }

    // Running again does nothing; status and plan read the server.
    let (code, out, err) = common::call(post.path(), &["run", "smoke.yaml", "--db", &pg.url]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("0 job(s) ran"), "{out}");
    let (code, status_pg, err) =
        common::call(post.path(), &["status", "smoke.yaml", "--db", &pg.url]);
    assert_eq!(code, 0, "{err}");
    let (_, status_lite, _) =
        common::call(lite.path(), &["status", "smoke.yaml", "--db", "x.sqlite"]);
    assert_eq!(status_pg, status_lite);
    assert!(
        status_pg.starts_with("stage")
            && status_pg.contains("scratch")
            && status_pg.find("scratch") < status_pg.find("reverse"),
        "{status_pg}"
    );
    let (code, out, err) = common::call(post.path(), &["plan", "smoke.yaml", "--db", &pg.url]);
    assert_eq!(code, 0, "{err}");
    assert!(out.contains("to run: 0"), "{out}");

    // The report: the same Markdown but for the line naming the database.
    for (dir, db) in [(lite.path(), "x.sqlite"), (post.path(), pg.url.as_str())] {
        let (code, _, err) = common::call(dir, &["report", "--db", db, "--out", "rep"]);
        assert_eq!(code, 0, "report from {db}: {err}");
    }
    let md = |dir: &Path| {
        let text = std::fs::read_to_string(dir.join("rep/report.md")).unwrap();
        text.lines()
            .filter(|l| !l.starts_with("Database:"))
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert_eq!(md(lite.path()), md(post.path()));
    assert!(md(post.path()).contains("Sim-to-real"));

    // A matrix over a setting: the same job_axes rows, and the views rewritten with its column alike.
    for dir in [lite.path(), post.path()] {
        std::fs::write(dir.join("axes.yaml"), AXES).unwrap();
    }
    let (code, _, err) = common::call(lite.path(), &["run", "axes.yaml", "--db", "x.sqlite"]);
    assert_eq!(code, 0, "sqlite axes: {err}");
    let (code, _, err) = common::call(post.path(), &["run", "axes.yaml", "--db", &pg.url]);
    assert_eq!(code, 0, "postgres axes: {err}");
    let q = "SELECT j.task, j.seed, a.axis, a.value FROM job_axes a JOIN jobs j ON j.id = a.job_id ORDER BY 1, 2, 3, 4";
    let (x, y) = (
        common::sql(lite.path(), "x.sqlite", q),
        common::sql(post.path(), &pg.url, q),
    );
    assert!(x.lines().count() == 9 && x == y, "{x}\n---\n{y}");
    let q = "SELECT density, source, target, seed, jumpstart, area_ratio FROM transfer_metrics WHERE density IS NOT NULL ORDER BY 1, 2, 3, 4";
    let (x, y) = (
        common::sql(lite.path(), "x.sqlite", q),
        common::sql(post.path(), &pg.url, q),
    );
    assert!(x.lines().count() == 5 && same_csv(&x, &y), "{x}\n---\n{y}");
    // Every curve point with its axis column (the smoke spec's runs have none: NULL).
    let q = "SELECT source, train_task, eval_task, seed, iteration, density, success_rate FROM curves ORDER BY 1, 2, 3, 4, 5, COALESCE(density, '')";
    let (x, y) = (
        common::sql(lite.path(), "x.sqlite", q),
        common::sql(post.path(), &pg.url, q),
    );
    assert!(x.contains(",0.3,") && same_csv(&x, &y), "{x}\n---\n{y}");
}

/// Two densities, two tasks, one seed: scratch runs, their checkpoints as
/// pretrained nets, and the fine-tunes between the tasks at each density.
const AXES: &str = "tasks: [right, left]
seeds: [0]
checkpoints: checkpoints/axes
defaults:
  dqn: { eval_at: [0, 5, 10], eval_episodes: 4, replay_capacity: 500 }
  train: { checkpoint_every: 5 }
stages:
  scratch:
    for_each: { density: { sim.arrival_probability: [0.1, 0.3] }, task: tasks }
    train: { task: task, iterations: 10 }
  finetune:
    for_each: { density: { sim.arrival_probability: [0.1, 0.3] }, source: tasks, target: tasks }
    where: source != target
    train: { task: target, iterations: 10, init: \"scratch[density, source]@5\" }
";

#[test]
fn xfer_sql_on_postgres_refuses_writes_and_one_run_holds_the_lock() {
    let pg = Server::start();
    let dir = tempfile::tempdir().unwrap();
    let db = xfer::store::Location::Postgres(pg.url.clone());
    let writer = xfer::store::Store::open_writer(&db).unwrap();
    // A second writer (another `xfer run`) is refused, naming the holder.
    match xfer::store::Store::open_writer(&db) {
        Err(e @ xfer::store::StoreError::Busy { .. }) => {
            assert!(e.to_string().contains("xfer run (pid"), "{e}")
        }
        Err(e) => panic!("expected Busy, got {e}"),
        Ok(_) => panic!("two writers held the run lock"),
    }
    smoke(dir.path());
    let (code, _, err) = common::call(dir.path(), &["run", "smoke.yaml", "--db", &pg.url]);
    assert_eq!(code, 4, "a locked store exits 4: {err}");
    assert!(
        err.contains("another `xfer run` is using postgres://xfer@localhost/xfer?host="),
        "{err}"
    );
    // A writer whose connection is lost (a killed backend, a server restart)
    // loses the lock with it. Its next write connects again and takes the lock
    // again when it is free; when another writer took it meanwhile, it fails
    // (exit 4) rather than running beside that writer.
    let mut writer = writer;
    let admin = xfer::store::Store::open_reader(&db).unwrap();
    let kill = "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE application_name LIKE 'xfer run%'";
    admin.query(kill).unwrap();
    writer
        .begin_sweep("x.yaml", "0")
        .expect("connected again, with the lock");
    assert!(
        matches!(
            xfer::store::Store::open_writer(&db),
            Err(xfer::store::StoreError::Busy { .. })
        ),
        "the lock was taken again"
    );
    admin.query(kill).unwrap();
    let mut next = xfer::store::Store::open_writer(&db).expect("the lock is free again");
    let e = writer
        .begin_sweep("x.yaml", "0")
        .expect_err("a write went through beside the next writer");
    assert!(matches!(e, xfer::store::StoreError::Busy { .. }), "{e}");
    next.begin_sweep("x.yaml", "0").unwrap();
    drop((writer, next));

    let before = common::sql(dir.path(), &pg.url, "SELECT COUNT(*) AS n FROM jobs");
    for write in [
        "INSERT INTO sweeps (spec_file, spec_sha256, started_at, status) VALUES ('x', 'y', 'z', 'done')",
        "UPDATE jobs SET status = 'done'",
        "DELETE FROM jobs",
        "DROP TABLE curve_points",
        "DROP VIEW curves",
        "CREATE TABLE t (x BIGINT)",
        "CREATE TEMP TABLE t (x BIGINT)",
        "ALTER TABLE jobs ADD COLUMN x BIGINT",
        "TRUNCATE attempts",
        "WITH d AS (DELETE FROM jobs RETURNING id) SELECT COUNT(*) FROM d",
        "EXPLAIN ANALYZE DELETE FROM jobs",
        "SELECT nextval(pg_get_serial_sequence('sweeps', 'id'))",
        "GRANT ALL ON jobs TO PUBLIC",
        // Statements that act on the server, refused by kind.
        "COPY (SELECT id FROM jobs) TO '/tmp/xfer-copied.txt'",
        "COPY (SELECT 1) TO PROGRAM 'touch /tmp/xfer-ran'",
        "LOCK TABLE jobs IN ACCESS EXCLUSIVE MODE",
        "CHECKPOINT",
        "ANALYZE jobs",
        "NOTIFY x",
        "DO $$ BEGIN PERFORM 1; END $$",
        "SET search_path = nowhere",
        "PREPARE p AS SELECT 1",
        "  /* a comment */ -- and another\n DELETE FROM jobs",
        // Reading statements that call what only a privileged role may (the
        // test server's role is a superuser; xfer sql reads as pg_read_all_data).
        "SELECT pg_create_physical_replication_slot('xfer_slot')",
        "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE pid <> pg_backend_pid()",
        "SELECT pg_read_file('/etc/hostname')",
        "SELECT lo_import('/etc/hostname')",
        "SELECT pg_reload_conf()",
        "(SELECT pg_switch_wal())",
    ] {
        let (code, _, err) = common::call(dir.path(), &["sql", write, "--db", &pg.url]);
        assert_eq!(code, 2, "{write}: {err}");
        assert!(err.contains("read-only") || err.contains("invalid SQL"), "{write}: {err}");
    }
    // Two statements are refused as one (the extended protocol takes one).
    let (code, _, err) = common::call(
        dir.path(),
        &["sql", "SELECT 1; COMMIT; DELETE FROM jobs", "--db", &pg.url],
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("one statement"), "{err}");
    assert_eq!(
        common::sql(dir.path(), &pg.url, "SELECT COUNT(*) AS n FROM jobs"),
        before
    );
    assert_eq!(
        common::sql(
            dir.path(),
            &pg.url,
            "SELECT COUNT(*) AS n FROM information_schema.tables WHERE table_name = 't'"
        ),
        "n\n0\n"
    );
    assert_eq!(
        common::sql(
            dir.path(),
            &pg.url,
            "SELECT COUNT(*) AS n FROM pg_replication_slots"
        ),
        "n\n0\n"
    );
    assert!(!Path::new("/tmp/xfer-copied.txt").exists() && !Path::new("/tmp/xfer-ran").exists());
    // Reading through comments, parentheses, WITH and EXPLAIN works.
    assert_eq!(
        common::sql(
            dir.path(),
            &pg.url,
            "/* how many */ (SELECT COUNT(*) AS n FROM jobs) -- all of them"
        ),
        before
    );
    assert!(
        common::sql(dir.path(), &pg.url, "EXPLAIN SELECT * FROM curves")
            .starts_with("QUERY PLAN\n")
    );

    // Reading works, and PostgreSQL's own types print as SQLite's would.
    assert_eq!(
        common::sql(dir.path(), &pg.url, "SELECT 1 AS i, 0.5::float8 AS f, AVG(x) AS a, SUM(x) AS s, 1 < 2 AS b, 'ok'::varchar AS t, CAST(0.1 AS REAL) AS r, SUM(x::bigint * 4503599627370497) AS big FROM (VALUES (1), (2)) v(x)"),
        "i,f,a,s,b,t,r,big\n1,0.5,1.5,3,1,ok,0.1,13510798882111491\n"
    );
    let (code, _, err) = common::call(dir.path(), &["sql", "SELECT now() AS t", "--db", &pg.url]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("CAST(t AS TEXT)"),
        "an unprintable type says how to print it: {err}"
    );
    let (code, _, err) = common::call(dir.path(), &["sql", "SELEC 1", "--db", &pg.url]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("refused: SELEC 1"), "{err}");
    let (code, _, err) = common::call(dir.path(), &["sql", "SELECT FROM WHERE", "--db", &pg.url]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("invalid SQL: syntax error"), "{err}");
}

#[test]
fn a_missing_or_unreachable_postgres_store_says_so_without_the_password() {
    let dir = tempfile::tempdir().unwrap();
    let pg = Server::start();
    // The server is up but no run has made the schema yet.
    let (code, _, err) = common::call(dir.path(), &["sql", "SELECT 1", "--db", &pg.url]);
    assert_ne!(code, 0);
    assert!(
        err.contains("no database at postgres://xfer@localhost/xfer?host="),
        "{err}"
    );
    let socket_dir = pg.dir.path().join("pg");
    drop(pg);
    for url in [
        format!(
            "postgres://xfer:secret@localhost/xfer?host={}",
            socket_dir.display()
        ),
        format!(
            "postgres://xfer@localhost/xfer?host={}&password=secret",
            socket_dir.display()
        ),
    ] {
        let (code, _, err) = common::call(dir.path(), &["sql", "SELECT 1", "--db", &url]);
        assert_ne!(code, 0);
        assert!(
            err.contains("cannot open the database postgres://xfer@localhost/xfer")
                && !err.contains("secret"),
            "{err}"
        );
    }
    let (code, _, err) = common::call(dir.path(), &["sql", "SELECT 1", "--db", "mysql://x@y/z"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("unsupported database URL scheme"), "{err}");
    // --help names DATABASE_URL but never shows its value.
    let out = common::xfer(dir.path())
        .args(["sql", "--help"])
        .env("DATABASE_URL", "postgres://me:hunter2@h/x")
        .output()
        .unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    assert!(
        help.contains("DATABASE_URL") && !help.contains("hunter2"),
        "{help}"
    );
}

#[test]
fn a_server_restart_during_a_sweep_is_waited_out_and_the_results_are_an_uninterrupted_run_s() {
    use std::process::Stdio;
    use std::time::Duration;
    let pg = Server::start();
    let (lite, post) = (workspace(), workspace());
    // One seed: a restart is the same fault whichever seed's jobs it lands in.
    let (code, _, err) = common::call(
        lite.path(),
        &["run", "smoke.yaml", "--db", "x.sqlite", "--seeds", "0"],
    );
    assert_eq!(code, 0, "{err}");
    let mut sweep = common::xfer(post.path())
        .args(["run", "smoke.yaml", "--db", &pg.url, "--seeds", "0"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let said = common::Said::collect(&mut sweep);
    let wait_for = |needle: &str| said.wait_for(needle, Duration::from_secs(300));
    let script = common::root().join("scripts/postgres_server.sh");
    let server = pg.dir.path().join("pg");
    wait_for("started");
    assert!(Command::new(&script)
        .arg("stop")
        .arg(&server)
        .status()
        .unwrap()
        .success());
    // The sweep's next write finds the server gone; it says so and keeps trying.
    wait_for("lost the connection to");
    assert!(
        sweep.try_wait().unwrap().is_none(),
        "the sweep must wait, not exit:\n{}",
        said.text()
    );
    let out = Command::new(&script)
        .arg("start")
        .arg(&server)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "restart: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let status = sweep.wait().unwrap();
    let text = said.finish();
    assert!(
        status.success() && text.contains("took the run lock again"),
        "{text}"
    );
    // Every result equals the uninterrupted SQLite run's.
    let views: Vec<String> = common::sql(
        lite.path(),
        "x.sqlite",
        "SELECT name FROM sqlite_master WHERE type = 'view' ORDER BY name",
    )
    .lines()
    .skip(1)
    .map(str::to_owned)
    .collect();
    let (a, b) = (
        contents(lite.path(), "x.sqlite", &views),
        contents(post.path(), &pg.url, &views),
    );
    for ((what, x), (_, y)) in a.iter().zip(&b) {
        if what.contains("FROM attempts") || what.contains("FROM sweeps") {
            continue; // when and how often it was run, not what it found
        }
        assert!(
            same_csv(x, y),
            "{what} differs after the restart:\n{x}\n---\n{y}"
        );
    }
}
