//! The result views written for the setting axes a database holds. A spec's
//! `for_each` over a setting (`density: { sim.arrival_probability: [...] }`)
//! stores each job's value in `job_axes`; once any is there, the store
//! rewrites the views so that each axis is a column of its own (`SELECT
//! density, source, target, AVG(jumpstart) FROM transfer_metrics GROUP BY 1,
//! 2, 3`), and so that `transfer_metrics` pairs each fine-tuned run with the
//! scratch run of the same target, seed and simulation parameters (the
//! traffic), *whose axis values agree with its own* (an axis only one of them
//! has is free: a fine-tune sweep over its own learning rate compares with the
//! one scratch run), the one agreeing on the most axes, and only where exactly
//! one is that one (else nothing says which). Without axes the
//! migrations' views stand as they are. The definitions are those of the
//! migrations (`migrations/0003_recordings.sql`, `migrations_pg/0001_schema.sql`)
//! with the axis columns added and the pairing done per run.

/// The SQL dialect to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Dialect {
    Sqlite,
    Postgres,
}

/// Column names the views already have: an axis may not take one.
pub const TAKEN: &[&str] = &[
    "job_id",
    "source",
    "target",
    "seed",
    "iteration",
    "success_rate",
    "episodes",
    "successes",
    "collisions",
    "timeouts",
    "mean_time_to_cross",
    "recorded",
    "train_task",
    "eval_task",
    "model_job",
    "model_task",
    "model_iteration",
    "model_init_job",
    "success_low",
    "success_high",
    "jumpstart",
    "asymptotic_gain",
    "area_ratio",
    "transfer_to_threshold",
    "scratch_to_threshold",
    "seeds",
    "mean_success_rate",
];

/// Whether `name` can be an axis column: a plain lowercase identifier no view uses already.
pub fn column_name_ok(name: &str) -> bool {
    let mut chars = name.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_lowercase() || c == '_')
        && chars.all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        && !TAKEN.contains(&name)
}

/// `(SELECT value FROM job_axes …) AS "axis"` for each axis, of the job in `job`.
fn columns(axes: &[String], job: &str) -> String {
    axes.iter()
        .map(|a| {
            format!(
                ", (SELECT value FROM job_axes xa WHERE xa.job_id = {job} AND xa.axis = '{a}') AS \"{a}\""
            )
        })
        .collect()
}

/// The body of `transfer_metrics`' area CTEs: per fine-tuned run
/// (`span.ft_job`), the trapezoid area under the curve of one side of its
/// pair (`side`: the `ft` or `sc` CTE; `job`: the span column naming that
/// side's run) over the pair's common span.
fn area(side: &str, job: &str) -> String {
    format!(
        "
        SELECT span.ft_job, SUM(step) AS area FROM (
            SELECT c.job_id, c.iteration,
                   (c.iteration - LAG(c.iteration) OVER w) * (c.success_rate + LAG(c.success_rate) OVER w) / 2.0 AS step,
                   LAG(c.iteration) OVER w AS prev
            FROM {side} c WINDOW w AS (PARTITION BY c.job_id ORDER BY c.iteration)) x
        JOIN span ON span.{job} = x.job_id
        WHERE prev IS NOT NULL AND prev >= first_it AND x.iteration <= last_it
        GROUP BY span.ft_job"
    )
}

/// The statements that replace the result views for `axes` (each a valid column name).
pub fn statements(d: Dialect, axes: &[String]) -> Vec<String> {
    // The `sim:` block of a job's stored settings (`RunSpec::params_text`), of `fj` and `sj`.
    let (sim_of_f, sim_of_s) = match d {
        Dialect::Sqlite => (
            "substr(fj.params, 1, instr(fj.params, 'dqn:'))",
            "substr(sj.params, 1, instr(sj.params, 'dqn:'))",
        ),
        Dialect::Postgres => (
            "split_part(fj.params, 'dqn:', 1)",
            "split_part(sj.params, 'dqn:', 1)",
        ),
    };
    let (real, recorded, recorded_true, greatest, least, cascade) = match d {
        Dialect::Sqlite => (
            "REAL",
            "j.recording_sha256 IS NOT NULL",
            "recorded",
            "MAX",
            "MIN",
            "",
        ),
        Dialect::Postgres => (
            "DOUBLE PRECISION",
            "CASE WHEN j.recording_sha256 IS NOT NULL THEN 1 ELSE 0 END",
            "recorded = 1",
            "GREATEST",
            "LEAST",
            " CASCADE",
        ),
    };
    let plain: Vec<String> = axes.iter().map(|a| format!(", \"{a}\"")).collect();
    let plain = plain.concat();
    let mut out: Vec<String> = [
        "transfer_metrics",
        "sim_to_real_curves",
        "finetune_curve_means",
        "finetune_curves",
        "curves",
        "reverse_transfer_means",
        "direct_copy_means",
        "reverse_transfer",
        "direct_copy",
        "evaluation_results",
    ]
    .iter()
    .map(|v| format!("DROP VIEW IF EXISTS {v}{cascade}"))
    .collect();
    out.push(format!(
        "CREATE VIEW evaluation_results AS
SELECT e.job_id, j.task AS eval_task, j.seed, m.id AS model_job, m.task AS model_task,
       j.model_iteration, m.init_job AS model_init_job,
       e.episodes, e.successes, e.collisions, e.timeouts,
       CAST(e.successes AS {real}) / e.episodes AS success_rate,
       e.success_low, e.success_high, e.mean_time_to_cross{}
FROM evaluations e
JOIN jobs j ON j.id = e.job_id
JOIN jobs m ON m.id = j.model_job",
        columns(axes, "e.job_id")
    ));
    out.push(format!(
        "CREATE VIEW direct_copy AS
SELECT model_task AS source, eval_task AS target, seed, model_iteration AS iteration,
       episodes, success_rate, success_low, success_high, mean_time_to_cross{plain}
FROM evaluation_results WHERE model_init_job IS NULL"
    ));
    out.push(format!(
        "CREATE VIEW reverse_transfer AS
SELECT src.task AS source, er.model_task AS target, er.seed, er.model_iteration AS iteration,
       er.episodes, er.success_rate, er.success_low, er.success_high, er.mean_time_to_cross{}
FROM evaluation_results er
JOIN jobs src ON src.id = er.model_init_job
WHERE er.eval_task = src.task",
        axes.iter()
            .map(|a| format!(", er.\"{a}\""))
            .collect::<String>()
    ));
    out.push(
        "CREATE VIEW direct_copy_means AS
SELECT source, target, COUNT(*) AS seeds, AVG(success_rate) AS mean_success_rate
FROM direct_copy GROUP BY source, target"
            .into(),
    );
    out.push(
        "CREATE VIEW reverse_transfer_means AS
SELECT source, target, COUNT(*) AS seeds, AVG(success_rate) AS mean_success_rate
FROM reverse_transfer GROUP BY source, target"
            .into(),
    );
    out.push(format!(
        "CREATE VIEW curves AS
SELECT j.id AS job_id, COALESCE(src.task, 'scratch') AS source, j.task AS train_task, c.eval_task, j.seed,
       c.iteration, CAST(c.successes AS {real}) / c.episodes AS success_rate, c.episodes,
       c.successes, c.collisions, c.timeouts, c.mean_time_to_cross,
       {recorded} AS recorded{}
FROM curve_points c
JOIN jobs j ON j.id = c.job_id
LEFT JOIN jobs src ON src.id = j.init_job",
        columns(axes, "j.id")
    ));
    out.push(format!(
        "CREATE VIEW finetune_curves AS
SELECT job_id, source, train_task AS target, seed, iteration, success_rate, episodes{plain}
FROM curves WHERE eval_task = train_task"
    ));
    out.push(
        "CREATE VIEW finetune_curve_means AS
SELECT source, target, iteration, COUNT(*) AS seeds, AVG(success_rate) AS mean_success_rate
FROM finetune_curves GROUP BY source, target, iteration"
            .into(),
    );
    out.push(format!(
        "CREATE VIEW sim_to_real_curves AS
SELECT source, train_task, eval_task, seed, iteration, success_rate, episodes{plain}
FROM curves WHERE {recorded_true}"
    ));
    let (ft_area, sc_area) = (area("ft", "ft_job"), area("sc", "sc_job"));
    out.push(format!(
        "CREATE VIEW transfer_metrics AS
WITH ft AS (SELECT * FROM finetune_curves WHERE source <> 'scratch'),
     sc AS (SELECT * FROM finetune_curves WHERE source = 'scratch'),
     cand AS (
        SELECT f.job_id AS ft_job, s.job_id AS sc_job, f.source, f.target, f.seed,
               (SELECT COUNT(*) FROM job_axes a JOIN job_axes b ON b.axis = a.axis AND b.value = a.value
                WHERE a.job_id = s.job_id AND b.job_id = f.job_id) AS agree
        FROM (SELECT DISTINCT job_id, source, target, seed FROM ft) f
        JOIN (SELECT DISTINCT job_id, target, seed FROM sc) s ON s.target = f.target AND s.seed = f.seed
        JOIN jobs fj ON fj.id = f.job_id
        JOIN jobs sj ON sj.id = s.job_id
        WHERE {sim_of_f} = {sim_of_s}
          AND NOT EXISTS (SELECT 1 FROM job_axes a JOIN job_axes b ON b.axis = a.axis
                          WHERE a.job_id = s.job_id AND b.job_id = f.job_id AND b.value <> a.value)),
     best AS (SELECT ft_job, MAX(agree) AS agree FROM cand GROUP BY ft_job),
     pair AS (
        SELECT c.ft_job, MIN(c.sc_job) AS sc_job, c.source, c.target, c.seed
        FROM cand c JOIN best b ON b.ft_job = c.ft_job AND b.agree = c.agree
        GROUP BY c.ft_job, c.source, c.target, c.seed
        HAVING COUNT(*) = 1),
     span AS (
        SELECT p.ft_job, p.sc_job, p.source, p.target, p.seed,
               {greatest}(MIN(ft.iteration), (SELECT MIN(iteration) FROM sc WHERE sc.job_id = p.sc_job)) AS first_it,
               {least}(MAX(ft.iteration), (SELECT MAX(iteration) FROM sc WHERE sc.job_id = p.sc_job)) AS last_it
        FROM pair p JOIN ft ON ft.job_id = p.ft_job
        GROUP BY p.ft_job, p.sc_job, p.source, p.target, p.seed),
     ft_area AS ({ft_area}),
     sc_area AS ({sc_area})
SELECT span.source, span.target, span.seed{},
       (SELECT success_rate FROM ft WHERE ft.job_id = span.ft_job ORDER BY iteration LIMIT 1)
     - (SELECT success_rate FROM sc WHERE sc.job_id = span.sc_job ORDER BY iteration LIMIT 1) AS jumpstart,
       (SELECT success_rate FROM ft WHERE ft.job_id = span.ft_job ORDER BY iteration DESC LIMIT 1)
     - (SELECT success_rate FROM sc WHERE sc.job_id = span.sc_job ORDER BY iteration DESC LIMIT 1) AS asymptotic_gain,
       CASE WHEN sc_area.area > 0 THEN (ft_area.area - sc_area.area) / sc_area.area END AS area_ratio,
       (SELECT MIN(iteration) FROM ft WHERE ft.job_id = span.ft_job AND success_rate >= 0.9) AS transfer_to_threshold,
       (SELECT MIN(iteration) FROM sc WHERE sc.job_id = span.sc_job AND success_rate >= 0.9) AS scratch_to_threshold
FROM span
LEFT JOIN ft_area ON ft_area.ft_job = span.ft_job
LEFT JOIN sc_area ON sc_area.ft_job = span.ft_job",
        columns(axes, "span.ft_job")
    ));
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn axis_names_are_plain_new_columns() {
        assert!(column_name_ok("density") && column_name_ok("lr_2"));
        for bad in ["", "Density", "2x", "seed", "source", "a-b", "a b", "x\"y"] {
            assert!(!column_name_ok(bad), "{bad:?}");
        }
    }

    #[test]
    fn each_axis_is_a_column_of_every_result_view() {
        let s = statements(Dialect::Sqlite, &["density".into()]).join(";\n");
        for view in [
            "curves",
            "finetune_curves",
            "transfer_metrics",
            "direct_copy",
            "evaluation_results",
        ] {
            let body = s
                .split(&format!("CREATE VIEW {view} AS"))
                .nth(1)
                .unwrap_or_else(|| panic!("no {view}"));
            let body = body.split("CREATE VIEW").next().unwrap();
            assert!(body.contains("\"density\""), "{view}: {body}");
        }
        let pg = statements(Dialect::Postgres, &[]).join(";\n");
        assert!(pg.contains("GREATEST(") && pg.contains("CASCADE") && !pg.contains(" REAL"));
    }
}
