-- Transfer metrics (Taylor & Stone 2009) per ordered pair and seed, from the
-- learning curves: a fine-tuned run (pretrained on `source`) against the
-- scratch run on the same `target` and seed. Same definitions as
-- src/report/metrics.rs (threshold 0.9; asymptote = the last curve point).
CREATE VIEW transfer_metrics AS
WITH ft AS (SELECT * FROM finetune_curves WHERE source <> 'scratch'),
     sc AS (SELECT * FROM finetune_curves WHERE source = 'scratch'),
     span AS (
        SELECT ft.source, ft.target, ft.seed,
               MAX(MIN(ft.iteration), (SELECT MIN(iteration) FROM sc WHERE sc.target = ft.target AND sc.seed = ft.seed)) AS first_it,
               MIN(MAX(ft.iteration), (SELECT MAX(iteration) FROM sc WHERE sc.target = ft.target AND sc.seed = ft.seed)) AS last_it
        FROM ft GROUP BY ft.source, ft.target, ft.seed),
     ft_area AS (
        SELECT source, target, seed, SUM(step) AS area FROM (
            SELECT f.source, f.target, f.seed,
                   (f.iteration - LAG(f.iteration) OVER w) * (f.success_rate + LAG(f.success_rate) OVER w) / 2.0 AS step,
                   f.iteration, LAG(f.iteration) OVER w AS prev
            FROM ft f WINDOW w AS (PARTITION BY f.source, f.target, f.seed ORDER BY f.iteration))
        JOIN span USING (source, target, seed)
        WHERE prev IS NOT NULL AND prev >= first_it AND iteration <= last_it
        GROUP BY source, target, seed),
     sc_area AS (
        SELECT span.source, span.target, span.seed, SUM(step) AS area FROM (
            SELECT s.target, s.seed,
                   (s.iteration - LAG(s.iteration) OVER w) * (s.success_rate + LAG(s.success_rate) OVER w) / 2.0 AS step,
                   s.iteration, LAG(s.iteration) OVER w AS prev
            FROM sc s WINDOW w AS (PARTITION BY s.target, s.seed ORDER BY s.iteration)) x
        JOIN span ON span.target = x.target AND span.seed = x.seed
        WHERE prev IS NOT NULL AND prev >= first_it AND iteration <= last_it
        GROUP BY span.source, span.target, span.seed)
SELECT span.source, span.target, span.seed,
       (SELECT success_rate FROM ft WHERE ft.source = span.source AND ft.target = span.target AND ft.seed = span.seed ORDER BY iteration LIMIT 1)
     - (SELECT success_rate FROM sc WHERE sc.target = span.target AND sc.seed = span.seed ORDER BY iteration LIMIT 1) AS jumpstart,
       (SELECT success_rate FROM ft WHERE ft.source = span.source AND ft.target = span.target AND ft.seed = span.seed ORDER BY iteration DESC LIMIT 1)
     - (SELECT success_rate FROM sc WHERE sc.target = span.target AND sc.seed = span.seed ORDER BY iteration DESC LIMIT 1) AS asymptotic_gain,
       CASE WHEN sc_area.area > 0 THEN (ft_area.area - sc_area.area) / sc_area.area END AS area_ratio,
       (SELECT MIN(iteration) FROM ft WHERE ft.source = span.source AND ft.target = span.target AND ft.seed = span.seed AND success_rate >= 0.9) AS transfer_to_threshold,
       (SELECT MIN(iteration) FROM sc WHERE sc.target = span.target AND sc.seed = span.seed AND success_rate >= 0.9) AS scratch_to_threshold
FROM span
LEFT JOIN ft_area USING (source, target, seed)
LEFT JOIN sc_area USING (source, target, seed);
