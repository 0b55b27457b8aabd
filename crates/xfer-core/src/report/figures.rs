//! The report's figures as SVG (and PNG through resvg): a heatmap, line
//! charts and grouped bars, with axis labels, units, legends and task names.
use std::fmt::Write;

const W: f64 = 640.0;
const H: f64 = 420.0;
const LEFT: f64 = 80.0;
const RIGHT: f64 = 170.0;
const TOP: f64 = 50.0;
const BOTTOM: f64 = 60.0;
const COLOURS: [&str; 7] = [
    "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#111111",
];

fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

fn open(title: &str) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="DejaVu Sans, sans-serif" font-size="12">"#
    );
    let _ = writeln!(s, r##"<rect width="100%" height="100%" fill="#ffffff"/>"##);
    let _ = writeln!(
        s,
        r#"<text x="{}" y="26" font-size="15" text-anchor="middle">{}</text>"#,
        W / 2.0,
        esc(title)
    );
    s
}

/// The plot frame and the 0–100% success-rate grid on the y axis.
fn rate_frame(s: &mut String) {
    let (x0, y0, x1, y1) = (LEFT, H - BOTTOM, W - RIGHT, TOP);
    let _ = writeln!(
        s,
        r##"<rect x="{x0}" y="{y1}" width="{}" height="{}" fill="none" stroke="#333"/>"##,
        x1 - x0,
        y0 - y1
    );
    for i in 0..=5 {
        let v = i as f64 / 5.0;
        let y = y0 - v * (y0 - y1);
        let _ = writeln!(
            s,
            r##"<line x1="{x0}" y1="{y}" x2="{x1}" y2="{y}" stroke="#ddd"/><text x="{}" y="{}" text-anchor="end">{:.0}%</text>"##,
            x0 - 6.0,
            y + 4.0,
            v * 100.0
        );
    }
}

fn axes(s: &mut String, x_label: &str, y_label: &str, x_max: f64, x_ticks: usize) {
    let (x0, y0, x1, y1) = (LEFT, H - BOTTOM, W - RIGHT, TOP);
    rate_frame(s);
    for i in 0..=x_ticks {
        let v = x_max * i as f64 / x_ticks.max(1) as f64;
        let x = x0 + (x1 - x0) * i as f64 / x_ticks.max(1) as f64;
        let _ = writeln!(
            s,
            r#"<text x="{x}" y="{}" text-anchor="middle">{}</text>"#,
            y0 + 18.0,
            v.round()
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
        (x0 + x1) / 2.0,
        H - 18.0,
        esc(x_label)
    );
    let _ = writeln!(
        s,
        r#"<text x="20" y="{}" text-anchor="middle" transform="rotate(-90 20 {})">{}</text>"#,
        (y0 + y1) / 2.0,
        (y0 + y1) / 2.0,
        esc(y_label)
    );
}

fn legend(s: &mut String, names: &[String]) {
    for (i, n) in names.iter().enumerate() {
        let y = TOP + 10.0 + 20.0 * i as f64;
        let x = W - RIGHT + 15.0;
        let _ = writeln!(
            s,
            r#"<rect x="{x}" y="{}" width="14" height="10" fill="{}"/><text x="{}" y="{}">{}</text>"#,
            y - 9.0,
            COLOURS[i % COLOURS.len()],
            x + 20.0,
            y,
            esc(n)
        );
    }
}

/// A square heatmap of rates in [0, 1], rows = sources, columns = targets,
/// the percentage written in every cell (`None`: missing, drawn grey).
pub fn heatmap(
    title: &str,
    rows: &[String],
    cols: &[String],
    values: &[Vec<Option<f64>>],
    row_label: &str,
    col_label: &str,
) -> String {
    let mut s = open(title);
    let (x0, y0) = (LEFT + 40.0, TOP + 10.0);
    let cell = ((W - x0 - 40.0) / cols.len().max(1) as f64)
        .min((H - y0 - BOTTOM - 10.0) / rows.len().max(1) as f64);
    for (i, r) in rows.iter().enumerate() {
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="end">{}</text>"#,
            x0 - 6.0,
            y0 + cell * (i as f64 + 0.55),
            esc(r)
        );
        for (j, _) in cols.iter().enumerate() {
            let (x, y) = (x0 + cell * j as f64, y0 + cell * i as f64);
            let (fill, text) = match values[i][j] {
                Some(v) => {
                    let g = (255.0 * v.clamp(0.0, 1.0)) as u8;
                    (
                        format!("rgb({},{},{})", 255 - g / 2, 120 + g / 2, 120 + g / 3),
                        format!("{:.1}%", 100.0 * v),
                    )
                }
                None => ("#cccccc".to_owned(), "–".to_owned()),
            };
            let _ = writeln!(
                s,
                r##"<rect x="{x}" y="{y}" width="{cell}" height="{cell}" fill="{fill}" stroke="#fff"/><text x="{}" y="{}" text-anchor="middle">{text}</text>"##,
                x + cell / 2.0,
                y + cell / 2.0 + 4.0
            );
        }
    }
    for (j, c) in cols.iter().enumerate() {
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
            x0 + cell * (j as f64 + 0.5),
            y0 + cell * rows.len() as f64 + 16.0,
            esc(c)
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
        x0 + cell * cols.len() as f64 / 2.0,
        y0 + cell * rows.len() as f64 + 36.0,
        esc(col_label)
    );
    let _ = writeln!(
        s,
        r#"<text x="24" y="{}" text-anchor="middle" transform="rotate(-90 24 {})">{}</text>"#,
        y0 + cell * rows.len() as f64 / 2.0,
        y0 + cell * rows.len() as f64 / 2.0,
        esc(row_label)
    );
    s.push_str("</svg>\n");
    s
}

/// A point of a curve figure: (iteration, mean success, optional 95%
/// interval over seeds, drawn as a band).
pub type BandPoint = (u64, f64, Option<(f64, f64)>);

/// One line of a curve figure.
pub struct Series {
    pub name: String,
    pub points: Vec<BandPoint>,
}

/// Whether iterations are drawn on a log axis: when the points are dense
/// early (the first one after 0 within the first 1% of the run), as a log-spaced
/// `eval_at` gives; a linear axis would squeeze the learning into its first pixels.
fn log_axis(series: &[Series], x_max: f64) -> bool {
    let first = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .filter(|x| *x > 0)
        .min();
    first.is_some_and(|f| (f as f64) <= x_max / 100.0)
}

/// Success-rate curves against iterations, one line per series, with a
/// shaded band where a series has intervals; iterations on a log(1 + x) axis
/// when the evaluation points are log-spaced.
pub fn curves(title: &str, series: &[Series]) -> String {
    let mut s = open(title);
    let x_max = series
        .iter()
        .flat_map(|q| q.points.iter().map(|p| p.0))
        .max()
        .unwrap_or(1)
        .max(1) as f64;
    let log = log_axis(series, x_max);
    let (x0, y0, x1, y1) = (LEFT, H - BOTTOM, W - RIGHT, TOP);
    let fx = |x: f64| {
        if log {
            (1.0 + x).log10() / (1.0 + x_max).log10()
        } else {
            x / x_max
        }
    };
    let px = |x: u64| x0 + (x1 - x0) * fx(x as f64);
    let py = |y: f64| y0 - (y0 - y1) * y.clamp(0.0, 1.0);
    if log {
        rate_frame(&mut s);
        let mut ticks = vec![0.0];
        let mut t = 10.0;
        while t <= x_max {
            ticks.push(t);
            t *= 10.0;
        }
        for v in ticks {
            let _ = writeln!(
                s,
                r#"<text x="{:.1}" y="{}" text-anchor="middle">{v}</text>"#,
                x0 + (x1 - x0) * fx(v),
                y0 + 18.0
            );
        }
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">training iterations (log scale)</text>"#,
            (x0 + x1) / 2.0,
            H - 18.0
        );
        let _ = writeln!(
            s,
            r#"<text x="20" y="{}" text-anchor="middle" transform="rotate(-90 20 {})">greedy success rate</text>"#,
            (y0 + y1) / 2.0,
            (y0 + y1) / 2.0
        );
    } else {
        axes(
            &mut s,
            "training iterations",
            "greedy success rate",
            x_max,
            5,
        );
    }
    for (i, q) in series.iter().enumerate() {
        let colour = COLOURS[i % COLOURS.len()];
        let band: Vec<(u64, (f64, f64))> =
            q.points.iter().filter_map(|p| Some((p.0, p.2?))).collect();
        if band.len() >= 2 {
            let upper = band
                .iter()
                .map(|(x, (_, hi))| format!("{:.1},{:.1}", px(*x), py(*hi)));
            let lower = band
                .iter()
                .rev()
                .map(|(x, (lo, _))| format!("{:.1},{:.1}", px(*x), py(*lo)));
            let _ = writeln!(
                s,
                r#"<polygon points="{}" fill="{colour}" fill-opacity="0.15" stroke="none"/>"#,
                upper.chain(lower).collect::<Vec<_>>().join(" ")
            );
        }
        let path: Vec<String> = q
            .points
            .iter()
            .map(|(x, y, _)| format!("{:.1},{:.1}", px(*x), py(*y)))
            .collect();
        let _ = writeln!(
            s,
            r#"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="2"/>"#,
            path.join(" ")
        );
    }
    legend(
        &mut s,
        &series.iter().map(|q| q.name.clone()).collect::<Vec<_>>(),
    );
    s.push_str("</svg>\n");
    s
}

/// A bar: its value and the ends of its interval.
pub type Bar = (f64, f64, f64);

/// Grouped bars of rates per category, one bar per series, with optional
/// error bars (low, high).
pub fn bars(title: &str, categories: &[String], series: &[(String, Vec<Option<Bar>>)]) -> String {
    let mut s = open(title);
    let (x0, y0, x1, y1) = (LEFT, H - BOTTOM, W - RIGHT, TOP);
    rate_frame(&mut s);
    let group = (x1 - x0) / categories.len().max(1) as f64;
    let bar = group * 0.8 / series.len().max(1) as f64;
    for (c, name) in categories.iter().enumerate() {
        let _ = writeln!(
            s,
            r#"<text x="{}" y="{}" text-anchor="middle">{}</text>"#,
            x0 + group * (c as f64 + 0.5),
            y0 + 18.0,
            esc(name)
        );
        for (k, (_, vals)) in series.iter().enumerate() {
            let Some((v, lo, hi)) = vals[c] else { continue };
            let x = x0 + group * c as f64 + group * 0.1 + bar * k as f64;
            let y = y0 - (y0 - y1) * v;
            let _ = writeln!(
                s,
                r#"<rect x="{x:.1}" y="{y:.1}" width="{:.1}" height="{:.1}" fill="{}"/>"#,
                bar * 0.9,
                y0 - y,
                COLOURS[k % COLOURS.len()]
            );
            let cx = x + bar * 0.45;
            let (ylo, yhi) = (y0 - (y0 - y1) * lo, y0 - (y0 - y1) * hi);
            let _ = writeln!(
                s,
                r##"<line x1="{cx:.1}" y1="{ylo:.1}" x2="{cx:.1}" y2="{yhi:.1}" stroke="#000"/>"##
            );
        }
    }
    let _ = writeln!(
        s,
        r#"<text x="{}" y="{}" text-anchor="middle">task</text>"#,
        (x0 + x1) / 2.0,
        H - 18.0
    );
    let _ = writeln!(
        s,
        r#"<text x="20" y="{}" text-anchor="middle" transform="rotate(-90 20 {})">greedy success rate (95% interval)</text>"#,
        (y0 + y1) / 2.0,
        (y0 + y1) / 2.0
    );
    legend(
        &mut s,
        &series.iter().map(|(n, _)| n.clone()).collect::<Vec<_>>(),
    );
    s.push_str("</svg>\n");
    s
}

/// Renders SVG text to PNG bytes (system fonts for the text).
pub fn png(svg: &str) -> Result<Vec<u8>, String> {
    let mut opt = resvg::usvg::Options::default();
    opt.fontdb_mut().load_system_fonts();
    let tree = resvg::usvg::Tree::from_str(svg, &opt).map_err(|e| e.to_string())?;
    let size = tree.size().to_int_size();
    let mut pixmap =
        resvg::tiny_skia::Pixmap::new(size.width(), size.height()).ok_or("empty figure")?;
    resvg::render(
        &tree,
        resvg::tiny_skia::Transform::default(),
        &mut pixmap.as_mut(),
    );
    pixmap.encode_png().map_err(|e| e.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn series(points: &[u64]) -> Vec<Series> {
        vec![Series {
            name: "scratch".into(),
            points: points.iter().map(|&i| (i, 0.5, Some((0.4, 0.6)))).collect(),
        }]
    }

    #[test]
    fn log_spaced_points_get_a_log_axis_and_bands_are_drawn() {
        let dense = series(&[
            0, 100, 200, 300, 500, 700, 1000, 1500, 2000, 3000, 5000, 10000, 25000,
        ]);
        let even: Vec<u64> = (0..=25).map(|k| k * 1000).collect();
        assert!(log_axis(&dense, 25000.0) && !log_axis(&series(&even), 25000.0));
        let svg = curves("t", &dense);
        assert!(
            svg.contains("(log scale)") && svg.contains(">1000<") && svg.contains("<polygon"),
            "{svg}"
        );
        // The 0–1000 stretch takes most of a log axis, under 5% of a linear one.
        let x_of = |svg: &str, label: &str| -> f64 {
            let at = svg.find(&format!(">{label}</text>")).unwrap();
            let tag = &svg[svg[..at].rfind("<text").unwrap()..at];
            tag.split("x=\"")
                .nth(1)
                .unwrap()
                .split('"')
                .next()
                .unwrap()
                .parse()
                .unwrap()
        };
        assert!(x_of(&svg, "1000") - x_of(&svg, "0") > 0.5 * (W - RIGHT - LEFT));
        assert!(!curves("t", &series(&even)).contains("(log scale)"));
    }
}
