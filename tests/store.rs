//! Schema migrations on a real SQLite file: a database written by an older
//! xfer (migrations 0001–0002) keeps its results when the current schema
//! is applied.
use std::path::Path;

use sqlx::migrate::Migrator;
use sqlx::sqlite::{SqliteConnectOptions, SqlitePoolOptions};
use xfer::store::Store;

#[test]
fn an_older_database_keeps_its_curves_when_migrated() {
    let dir = tempfile::tempdir().unwrap();
    let old = dir.path().join("old-migrations");
    std::fs::create_dir(&old).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("migrations");
    for f in ["0001_initial.sql", "0002_transfer_metrics.sql"] {
        std::fs::copy(root.join(f), old.join(f)).unwrap();
    }
    let db = dir.path().join("x.sqlite");
    let rt = tokio::runtime::Builder::new_current_thread().enable_all().build().unwrap();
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
    let before = Store::open_reader(&db.clone().into()).unwrap().query("SELECT * FROM transfer_metrics").unwrap();
    drop(Store::open_writer(&db.clone().into()).unwrap());
    let store = Store::open_reader(&db.clone().into()).unwrap();
    let curves = store.query("SELECT job_id, eval_task, iteration, successes FROM curve_points ORDER BY job_id, iteration").unwrap();
    let rows: Vec<Vec<String>> = curves.rows.iter().map(|r| r.iter().map(|c| c.clone().unwrap_or_default()).collect()).collect();
    assert_eq!(rows.len(), 6);
    assert_eq!(rows[0], ["f", "right", "0", "3"]);
    assert_eq!(rows[5], ["s", "left", "20", "9"]);
    let after = store.query("SELECT * FROM transfer_metrics").unwrap();
    assert_eq!(after.rows, before.rows, "the transfer metrics of old results must not change");
    assert_eq!(after.rows.len(), 1);
    let recorded = store.query("SELECT COUNT(*) FROM curves WHERE recorded").unwrap();
    assert_eq!(recorded.rows[0][0].as_deref(), Some("0"));
}
