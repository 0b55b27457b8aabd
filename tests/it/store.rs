//! Schema migrations on a real SQLite file: a database written by an older
//! xfer (migrations 0001–0002, or 0001–0006) keeps its results and its
//! attempts when the current schema is applied.
use crate::common;

use sqlx::migrate::Migrator;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use xfer::store::Store;

#[test]
fn an_older_database_keeps_its_curves_when_migrated() {
    let dir = tempfile::tempdir().unwrap();
    let old = dir.path().join("old-migrations");
    std::fs::create_dir(&old).unwrap();
    let root = common::root().join("migrations");
    for f in ["0001_initial.sql", "0002_transfer_metrics.sql"] {
        std::fs::copy(root.join(f), old.join(f)).unwrap();
    }
    let db = dir.path().join("x.sqlite");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let pool = SqlitePoolOptions::new()
            .connect_with(SqliteConnectOptions::new().filename(&db).create_if_missing(true))
            .await
            .unwrap();
        Migrator::new(old.as_path()).await.unwrap().run(&pool).await.unwrap();
        for (id, task, init) in [("s", "left", None), ("f", "right", Some("s"))] {
            sqlx::query("INSERT INTO jobs (id, kind, task, seed, iterations, init_job, params, status, updated_at) VALUES (?1, 'train', ?2, 0, 20, ?3, '', 'done', '0')")
                .bind(id)
                .bind(task)
                .bind(init)
                .execute(&pool)
                .await
                .unwrap();
            for (it, k) in [(0, 3), (10, 7), (20, 9)] {
                sqlx::query("INSERT INTO curve_points (job_id, iteration, episodes, successes, collisions, timeouts) VALUES (?1, ?2, 10, ?3, 0, 0)")
                    .bind(id)
                    .bind(it)
                    .bind(k)
                    .execute(&pool)
                    .await
                    .unwrap();
            }
        }
        pool.close().await;
    });
    let before = Store::open_reader(&db.clone().into())
        .unwrap()
        .query("SELECT * FROM transfer_metrics")
        .unwrap();
    drop(Store::open_writer(&db.clone().into()).unwrap());
    let store = Store::open_reader(&db.clone().into()).unwrap();
    let curves = store.query("SELECT job_id, eval_task, iteration, successes FROM curve_points ORDER BY job_id, iteration").unwrap();
    let rows: Vec<Vec<String>> = curves
        .rows
        .iter()
        .map(|r| r.iter().map(|c| c.clone().unwrap_or_default()).collect())
        .collect();
    assert_eq!(rows.len(), 6);
    assert_eq!(rows[0], ["f", "right", "0", "3"]);
    assert_eq!(rows[5], ["s", "left", "20", "9"]);
    let after = store.query("SELECT * FROM transfer_metrics").unwrap();
    assert_eq!(
        after.rows, before.rows,
        "the transfer metrics of old results must not change"
    );
    assert_eq!(after.rows.len(), 1);
    let recorded = store
        .query("SELECT COUNT(*) FROM curves WHERE recorded")
        .unwrap();
    assert_eq!(recorded.rows[0][0].as_deref(), Some("0"));
}

/// A database from before `stalled` attempts (migrations 0001–0006) keeps
/// every attempt, id and all, when its table is rebuilt by 0007, and then
/// accepts `stalled` but nothing unknown.
#[test]
fn attempts_survive_the_migration_that_allows_stalled() {
    let dir = tempfile::tempdir().unwrap();
    let old = dir.path().join("old-migrations");
    std::fs::create_dir(&old).unwrap();
    let root = common::root().join("migrations");
    let mut files: Vec<_> = std::fs::read_dir(&root)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|f| f.as_str() < "0007")
        .collect();
    files.sort();
    assert_eq!(files.len(), 6, "{files:?}");
    for f in &files {
        std::fs::copy(root.join(f), old.join(f)).unwrap();
    }
    let db = dir.path().join("x.sqlite");
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    rt.block_on(async {
        let pool = SqlitePoolOptions::new()
            .connect_with(SqliteConnectOptions::new().filename(&db).create_if_missing(true).foreign_keys(true))
            .await
            .unwrap();
        Migrator::new(old.as_path()).await.unwrap().run(&pool).await.unwrap();
        for q in [
            "INSERT INTO sweeps (id, spec_file, spec_sha256, started_at, status) VALUES (1, 's.yaml', 'ab', '0', 'done')",
            "INSERT INTO jobs (id, kind, task, seed, iterations, params, status, updated_at) VALUES ('j', 'train', 'left', 0, 20, '', 'done', '0')",
            "INSERT INTO attempts (id, job_id, sweep_id, started_at, finished_at, status, error, stderr) VALUES (7, 'j', 1, '1', '2', 'failed', 'worker was killed by a signal', 'boom')",
            "INSERT INTO attempts (id, job_id, sweep_id, started_at, finished_at, status) VALUES (9, 'j', 1, '3', '4', 'done')",
        ] {
            sqlx::query(q).execute(&pool).await.unwrap();
        }
        assert!(sqlx::query("INSERT INTO attempts (job_id, sweep_id, started_at, status) VALUES ('j', 1, '5', 'stalled')").execute(&pool).await.is_err());
        pool.close().await;
    });
    let before = Store::open_reader(&db.clone().into())
        .unwrap()
        .query("SELECT * FROM attempts ORDER BY id")
        .unwrap();
    drop(Store::open_writer(&db.clone().into()).unwrap());
    let store = Store::open_reader(&db.clone().into()).unwrap();
    let after = store.query("SELECT * FROM attempts ORDER BY id").unwrap();
    assert_eq!(
        (&after.columns, &after.rows),
        (&before.columns, &before.rows),
        "the attempts must come through unchanged"
    );
    assert_eq!(after.rows.len(), 2);
    let check = store.query("PRAGMA integrity_check").unwrap();
    assert_eq!(check.rows[0][0].as_deref(), Some("ok"));
    let fk = store.query("PRAGMA foreign_key_check").unwrap();
    assert!(fk.rows.is_empty(), "{:?}", fk.rows);
    rt.block_on(async {
        let pool = SqlitePoolOptions::new().connect_with(SqliteConnectOptions::new().filename(&db).foreign_keys(true)).await.unwrap();
        let id: i64 = sqlx::query_scalar(
            "INSERT INTO attempts (job_id, sweep_id, started_at, status, error) VALUES ('j', 1, '5', 'stalled', 'no progress') RETURNING id",
        )
        .fetch_one(&pool)
        .await
        .unwrap();
        assert_eq!(id, 10, "ids go on after the kept ones");
        assert!(sqlx::query("INSERT INTO attempts (job_id, sweep_id, started_at, status) VALUES ('j', 1, '6', 'hung')").execute(&pool).await.is_err());
        assert!(
            sqlx::query("INSERT INTO attempts (job_id, sweep_id, started_at, status) VALUES ('nosuch', 1, '6', 'done')").execute(&pool).await.is_err(),
            "the foreign keys are kept"
        );
        pool.close().await;
    });
}
