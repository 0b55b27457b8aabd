//! The report's figures as SVG (and PNG through resvg), drawn with
//! `plotters` and its SVG backend: a heatmap, learning curves with bands and
//! reference lines, grouped bars and the findings' forest plot, each with
//! axis labels, units, legends and task names. Text stays text (the backend
//! measures nothing), so the browser and resvg set it in their own fonts.
use plotters::coord::ranged1d::{
    KeyPointHint, KeyPointWeight, NoDefaultFormatting, Ranged, ValueFormatter,
};
use plotters::coord::types::RangedCoordf64;
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

const W: u32 = 640;
const H: u32 = 420;
/// The legend's width, right of a chart.
const LEGEND: u32 = 215;
/// Named families first: resvg (the PNGs) sets no text in a bare generic
/// family it cannot map to an installed font.
const FONT: &str = "DejaVu Sans, Liberation Sans, Arial, sans-serif";
const COLOURS: [RGBColor; 7] = [
    RGBColor(0x1f, 0x77, 0xb4),
    RGBColor(0xff, 0x7f, 0x0e),
    RGBColor(0x2c, 0xa0, 0x2c),
    RGBColor(0xd6, 0x27, 0x28),
    RGBColor(0x94, 0x67, 0xbd),
    RGBColor(0x8c, 0x56, 0x4b),
    RGBColor(0x11, 0x11, 0x11),
];
/// The colour of series number `i` (a task keeps its colour across panels).
pub fn colour(i: usize) -> RGBColor {
    COLOURS[i % COLOURS.len()]
}

type Area<'a> = DrawingArea<SVGBackend<'a>, Shift>;

/// A linear axis from `from` to `to` (either way round) with its ticks
/// where they are given (task names at cell centres, log-spaced iterations),
/// not where the library would put them; the labels are the chart's formatter's.
struct Ticks {
    range: RangedCoordf64,
    at: Vec<f64>,
}

fn ticks(from: f64, to: f64, at: impl IntoIterator<Item = f64>) -> Ticks {
    Ticks {
        range: (from..to).into(),
        at: at.into_iter().collect(),
    }
}

impl Ranged for Ticks {
    type FormatOption = NoDefaultFormatting;
    type ValueType = f64;
    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        self.range.map(v, limit)
    }
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        // The given ticks are the bold lines and the labels; no light lines between.
        match hint.weight() {
            KeyPointWeight::Bold => self.at.clone(),
            KeyPointWeight::Any if hint.max_num_points() > self.at.len() * 2 => Vec::new(),
            KeyPointWeight::Any => self.at.clone(),
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.range.range()
    }
}

impl ValueFormatter<f64> for Ticks {
    fn format(v: &f64) -> String {
        format!("{v}")
    }
}
type Drawn = Result<(), Box<dyn std::error::Error>>;

/// An SVG of `w` × `h` on white, drawn by `draw`. A drawing error (none is
/// expected writing to a string) leaves what was drawn until then.
fn svg(w: u32, h: u32, draw: impl FnOnce(&Area) -> Drawn) -> String {
    let mut s = String::new();
    {
        let root = SVGBackend::with_string(&mut s, (w, h)).into_drawing_area();
        let _ = root.fill(&WHITE);
        let _ = draw(&root);
        let _ = root.present();
    }
    let mut s = tidy(&s);
    s.push('\n');
    s
}

/// Each `<text>`'s content on its tag's line (the backend writes it between
/// newlines, which a renderer drops anyway), so the SVG reads `>right</text>`.
fn tidy(svg: &str) -> String {
    let mut out = String::with_capacity(svg.len());
    let mut rest = svg;
    while let Some(at) = rest.find("<text") {
        let Some(end) = rest[at..].find('>') else {
            break;
        };
        let open = at + end + 1;
        out.push_str(&rest[..open]);
        rest = rest[open..].strip_prefix('\n').unwrap_or(&rest[open..]);
        if let Some(close) = rest.find("</text>") {
            out.push_str(rest[..close].strip_suffix('\n').unwrap_or(&rest[..close]));
            rest = &rest[close..];
        }
    }
    out.push_str(rest);
    out
}

/// Text of `size` px. The backend sets text at 1/1.24 of the size asked
/// (its em estimate), so the size asked is scaled up by as much.
fn font(size: u32) -> TextStyle<'static> {
    (FONT, size as f64 * 1.24).into_font().color(&BLACK)
}

/// A legend in its own area: a swatch (filled, or a dashed line) and a name per entry.
fn legend(area: &Area, entries: &[(String, RGBColor, bool)]) -> Drawn {
    for (i, (name, c, dashed)) in entries.iter().enumerate() {
        let y = 50 + 20 * i as i32;
        if *dashed {
            area.draw(&PathElement::new(vec![(12, y), (16, y)], c.stroke_width(2)))?;
            area.draw(&PathElement::new(vec![(20, y), (26, y)], c.stroke_width(2)))?;
        } else {
            area.draw(&Rectangle::new([(12, y - 5), (26, y + 5)], c.filled()))?;
        }
        area.draw(&Text::new(
            name.clone(),
            (32, y),
            font(11).pos(Pos::new(HPos::Left, VPos::Center)),
        ))?;
    }
    Ok(())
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
    let (nr, nc) = (rows.len().max(1) as f64, cols.len().max(1) as f64);
    svg(W, H, |root| {
        let mut chart = ChartBuilder::on(root)
            .caption(title, font(15))
            .margin(12)
            .margin_left(20)
            .margin_right(120)
            .x_label_area_size(50)
            .y_label_area_size(80)
            .build_cartesian_2d(
                ticks(0.0, nc, (0..cols.len()).map(|j| j as f64 + 0.5)),
                ticks(nr, 0.0, (0..rows.len()).map(|i| i as f64 + 0.5)),
            )?;
        let name =
            |names: &[String], v: f64| names.get(v.floor() as usize).cloned().unwrap_or_default();
        chart
            .configure_mesh()
            .disable_mesh()
            .x_desc(col_label)
            .y_desc(row_label)
            .x_label_formatter(&|v| name(cols, *v))
            .y_label_formatter(&|v| name(rows, *v))
            .label_style(font(12))
            .axis_desc_style(font(12))
            .draw()?;
        for (i, row) in values.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                let (x, y) = (j as f64, i as f64);
                let (fill, text) = match v {
                    Some(v) => {
                        let g = (255.0 * v.clamp(0.0, 1.0)) as u8;
                        (
                            RGBColor(255 - g / 2, 120 + g / 2, 120 + g / 3),
                            format!("{:.1}%", 100.0 * v),
                        )
                    }
                    None => (RGBColor(0xcc, 0xcc, 0xcc), "–".to_owned()),
                };
                chart.draw_series([
                    Rectangle::new([(x, y), (x + 1.0, y + 1.0)], fill.filled()),
                    Rectangle::new([(x, y), (x + 1.0, y + 1.0)], WHITE.stroke_width(1)),
                ])?;
                chart.draw_series(std::iter::once(Text::new(
                    text,
                    (x + 0.5, y + 0.5),
                    font(12).pos(Pos::new(HPos::Center, VPos::Center)),
                )))?;
            }
        }
        Ok(())
    })
}

/// A point of a curve figure: (iteration, mean success, optional 95%
/// interval over seeds, drawn as a band).
pub type BandPoint = (u64, f64, Option<(f64, f64)>);

/// One line of a curve figure.
pub struct Series {
    pub name: String,
    pub points: Vec<BandPoint>,
}

/// A horizontal reference line on a curve figure (a baseline's success rate).
pub struct Reference {
    pub name: String,
    pub value: f64,
}

/// The x axis of curve figures drawn side by side: shared, so that small
/// multiples compare at a glance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct XAxis {
    pub max: u64,
    pub log: bool,
}

impl XAxis {
    /// The axis that fits every one of `series`.
    pub fn fitting<'a>(series: impl IntoIterator<Item = &'a Series> + Clone) -> XAxis {
        let max = series
            .clone()
            .into_iter()
            .flat_map(|q| q.points.iter().map(|p| p.0))
            .max()
            .unwrap_or(1)
            .max(1);
        let first = series
            .into_iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .filter(|x| *x > 0)
            .min();
        XAxis {
            max,
            log: first.is_some_and(|f| (f as f64) <= max as f64 / 100.0),
        }
    }
}

/// Whether iterations are drawn on a log axis: when the points are dense
/// early (the first one after 0 within the first 1% of the run), as a log-spaced
/// `eval_at` gives; a linear axis would squeeze the learning into its first pixels.
#[cfg(test)]
fn log_axis(series: &[Series]) -> bool {
    XAxis::fitting(series).log
}

/// Success-rate curves against iterations, one line per series (coloured by
/// `colours`, an index into the palette each), with a shaded band where a
/// series has intervals, and dashed reference lines; iterations on a
/// log(1 + x) axis when the evaluation points are log-spaced. `axis`: the x
/// axis shared with other panels, else one fitting these series.
pub fn curves(
    title: &str,
    series: &[Series],
    colours: &[usize],
    references: &[Reference],
    axis: Option<XAxis>,
) -> String {
    let axis = axis.unwrap_or_else(|| XAxis::fitting(series));
    let max = axis.max as f64;
    let fx = move |x: f64| if axis.log { (1.0 + x).log10() } else { x };
    let at: Vec<f64> = if axis.log {
        let mut t = vec![0.0];
        let mut v = 10.0;
        while v <= max {
            t.push(v);
            v *= 10.0;
        }
        t
    } else {
        (0..=5).map(|i| max * i as f64 / 5.0).collect()
    };
    let colour_of = |i: usize| colour(colours.get(i).copied().unwrap_or(i));
    svg(W, H, |root| {
        let (plot, side) = root.split_horizontally(W - LEGEND);
        let mut chart = ChartBuilder::on(&plot)
            .caption(title, font(14))
            .margin(10)
            .x_label_area_size(42)
            .y_label_area_size(58)
            .build_cartesian_2d(
                ticks(0.0, fx(max), at.iter().map(|t| fx(*t))),
                ticks(0.0, 1.0, (0..=5).map(|i| i as f64 / 5.0)),
            )?;
        chart
            .configure_mesh()
            .x_desc(if axis.log {
                "training iterations (log scale)"
            } else {
                "training iterations"
            })
            .y_desc("greedy success rate")
            .x_label_formatter(&|v| {
                let x = if axis.log { 10f64.powf(*v) - 1.0 } else { *v };
                format!("{}", x.round())
            })
            .y_label_formatter(&|v| format!("{:.0}%", 100.0 * v))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(0xdd, 0xdd, 0xdd))
            .label_style(font(12))
            .axis_desc_style(font(12))
            .draw()?;
        let mut entries = Vec::new();
        for (i, q) in series.iter().enumerate() {
            let c = colour_of(i);
            let band: Vec<(f64, (f64, f64))> = q
                .points
                .iter()
                .filter_map(|p| Some((fx(p.0 as f64), p.2?)))
                .collect();
            if band.len() >= 2 {
                let upper = band.iter().map(|(x, (_, hi))| (*x, hi.clamp(0.0, 1.0)));
                let lower = band
                    .iter()
                    .rev()
                    .map(|(x, (lo, _))| (*x, lo.clamp(0.0, 1.0)));
                chart.draw_series(std::iter::once(Polygon::new(
                    upper.chain(lower).collect::<Vec<_>>(),
                    c.mix(0.15).filled(),
                )))?;
            }
            chart.draw_series(LineSeries::new(
                q.points
                    .iter()
                    .map(|(x, y, _)| (fx(*x as f64), y.clamp(0.0, 1.0))),
                c.stroke_width(2),
            ))?;
            entries.push((q.name.clone(), c, false));
        }
        for (k, r) in references.iter().enumerate() {
            let c = colour_of(series.len() + k);
            let y = r.value.clamp(0.0, 1.0);
            chart.draw_series(DashedLineSeries::new(
                [(0.0, y), (fx(max), y)],
                7,
                5,
                c.stroke_width(2),
            ))?;
            entries.push((r.name.clone(), c, true));
        }
        legend(&side, &entries)
    })
}

/// A bar: its value and the ends of its interval.
pub type Bar = (f64, f64, f64);

/// Grouped bars of rates per category, one bar per series, with optional
/// error bars (low, high).
pub fn bars(title: &str, categories: &[String], series: &[(String, Vec<Option<Bar>>)]) -> String {
    let n = categories.len().max(1) as f64;
    svg(W, H, |root| {
        let (plot, side) = root.split_horizontally(W - LEGEND);
        let mut chart = ChartBuilder::on(&plot)
            .caption(title, font(14))
            .margin(10)
            .x_label_area_size(42)
            .y_label_area_size(58)
            .build_cartesian_2d(
                ticks(0.0, n, (0..categories.len()).map(|c| c as f64 + 0.5)),
                ticks(0.0, 1.0, (0..=5).map(|i| i as f64 / 5.0)),
            )?;
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_desc("task")
            .y_desc("greedy success rate (95% interval)")
            .x_label_formatter(&|v| {
                categories
                    .get(v.floor() as usize)
                    .cloned()
                    .unwrap_or_default()
            })
            .y_label_formatter(&|v| format!("{:.0}%", 100.0 * v))
            .light_line_style(TRANSPARENT)
            .bold_line_style(RGBColor(0xdd, 0xdd, 0xdd))
            .label_style(font(12))
            .axis_desc_style(font(12))
            .draw()?;
        let width = 0.8 / series.len().max(1) as f64;
        for (k, (_, vals)) in series.iter().enumerate() {
            for (c, v) in vals.iter().enumerate() {
                let Some((v, lo, hi)) = *v else { continue };
                let x = c as f64 + 0.1 + width * k as f64;
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(x, 0.0), (x + width * 0.9, v.clamp(0.0, 1.0))],
                    colour(k).filled(),
                )))?;
                let cx = x + width * 0.45;
                chart.draw_series(std::iter::once(PathElement::new(
                    vec![(cx, lo.clamp(0.0, 1.0)), (cx, hi.clamp(0.0, 1.0))],
                    BLACK.stroke_width(1),
                )))?;
            }
        }
        let entries: Vec<(String, RGBColor, bool)> = series
            .iter()
            .enumerate()
            .map(|(k, (name, _))| (name.clone(), colour(k), false))
            .collect();
        legend(&side, &entries)
    })
}

/// How a finding's verdict is coloured.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Tone {
    Supported,
    NotSupported,
    Contradicted,
    NotTestable,
}

impl Tone {
    pub fn colour(self) -> RGBColor {
        match self {
            Tone::Supported => RGBColor(0x1a, 0x98, 0x50),
            Tone::NotSupported => RGBColor(0xe0, 0x82, 0x14),
            Tone::Contradicted => RGBColor(0xd7, 0x30, 0x27),
            Tone::NotTestable => RGBColor(0x88, 0x88, 0x88),
        }
    }

    /// The colour as CSS text.
    pub fn css(self) -> String {
        let RGBColor(r, g, b) = self.colour();
        format!("#{r:02x}{g:02x}{b:02x}")
    }

    pub fn name(self) -> &'static str {
        match self {
            Tone::Supported => "supported",
            Tone::NotSupported => "not supported",
            Tone::Contradicted => "contradicted",
            Tone::NotTestable => "not testable",
        }
    }
}

/// Which axis a forest row's difference is on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Unit {
    /// Differences of rates, in points (−100 to +100).
    Points,
    Iterations,
}

/// One row of the forest plot: a finding's paired difference (positive: the
/// paper's way) with its 95% interval, if it has one.
pub struct ForestRow {
    pub label: String,
    pub unit: Unit,
    pub mean: f64,
    pub interval: Option<(f64, f64)>,
    pub tone: Tone,
}

/// Row height and the room above and below the rows, px.
const ROW: u32 = 30;
const FOREST_TOP: u32 = 58;
const FOREST_BOTTOM: u32 = 62;
/// The forest plot's width, px.
pub const FOREST_W: u32 = 1000;

/// The height of a forest plot of `rows` rows.
pub fn forest_height(rows: usize) -> u32 {
    FOREST_TOP + FOREST_BOTTOM + ROW * rows.max(1) as u32
}

/// The findings as one forest plot: per row, the point and its 95% interval
/// on its own scale (a panel in points, one in iterations), the zero line,
/// the paper's side shaded, each row in its verdict's colour and labelled.
pub fn forest(title: &str, rows: &[ForestRow]) -> String {
    let n = rows.len().max(1) as f64;
    let h = forest_height(rows.len());
    let has = |u: Unit| rows.iter().any(|r| r.unit == u);
    // The ends of a panel: the intervals and points, zero, and a little room.
    let span = |u: Unit| -> (f64, f64) {
        let (lo, hi) = rows
            .iter()
            .filter(|r| r.unit == u)
            .flat_map(|r| {
                let (a, b) = r.interval.unwrap_or((r.mean, r.mean));
                [a, b, r.mean]
            })
            .fold((0.0f64, 0.0f64), |(lo, hi), v| (lo.min(v), hi.max(v)));
        // At least this much either side of zero, so that both sides show.
        let least = if u == Unit::Points { 10.0 } else { 50.0 };
        let pad = ((hi - lo) * 0.08).max(least / 2.0);
        let (lo, hi) = ((lo - pad).min(-least), (hi + pad).max(least));
        match u {
            Unit::Points => (lo.max(-100.0), hi.min(100.0)),
            Unit::Iterations => (lo, hi),
        }
    };
    let labels: Vec<String> = rows.iter().map(|r| r.label.clone()).collect();
    svg(FOREST_W, h, |root| {
        let root = root.titled(title, font(16))?;
        let label_w = 360u32;
        let panels: Vec<Unit> = [Unit::Points, Unit::Iterations]
            .into_iter()
            .filter(|u| has(*u))
            .collect();
        let areas: Vec<Area> = if panels.len() == 2 {
            let (a, b) = root.split_horizontally(label_w + (FOREST_W - label_w) * 11 / 20);
            vec![a, b]
        } else {
            vec![root.clone()]
        };
        for (k, (u, area)) in panels.iter().zip(&areas).enumerate() {
            let (lo, hi) = span(*u);
            let mut chart = ChartBuilder::on(area)
                .margin_top(8)
                .margin_right(16)
                .x_label_area_size(46)
                .y_label_area_size(if k == 0 { label_w } else { 4 })
                .build_cartesian_2d(
                    lo..hi,
                    ticks(n, 0.0, (0..rows.len()).map(|i| i as f64 + 0.5)),
                )?;
            // The paper's side, behind everything else.
            if hi > 0.0 {
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(0.0f64.max(lo), 0.0), (hi, n)],
                    RGBColor(0xee, 0xf4, 0xfa).filled(),
                )))?;
            }
            chart
                .configure_mesh()
                .disable_y_mesh()
                .light_line_style(TRANSPARENT)
                .bold_line_style(RGBColor(0xe4, 0xe4, 0xe4))
                .x_labels(7)
                .x_desc(match u {
                    Unit::Points => "points of success rate",
                    Unit::Iterations => "training iterations",
                })
                .x_label_formatter(&|v| format!("{v:+.0}"))
                .y_label_formatter(&|v| {
                    if k == 0 {
                        labels.get(v.floor() as usize).cloned().unwrap_or_default()
                    } else {
                        String::new()
                    }
                })
                .label_style(font(13))
                .axis_desc_style(font(12))
                .draw()?;
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(0.0, 0.0), (0.0, n)],
                BLACK.stroke_width(1),
            )))?;
            for (i, r) in rows.iter().enumerate().filter(|(_, r)| r.unit == *u) {
                let y = i as f64 + 0.5;
                let c = r.tone.colour();
                if let Some((a, b)) = r.interval {
                    let (a, b) = (a.clamp(lo, hi), b.clamp(lo, hi));
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(a, y), (b, y)],
                        c.stroke_width(3),
                    )))?;
                    for end in [a, b] {
                        chart.draw_series(std::iter::once(PathElement::new(
                            vec![(end, y - 0.18), (end, y + 0.18)],
                            c.stroke_width(2),
                        )))?;
                    }
                }
                chart.draw_series(std::iter::once(Circle::new(
                    (r.mean.clamp(lo, hi), y),
                    6,
                    c.filled(),
                )))?;
            }
        }
        Ok(())
    })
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

    /// The x of the `<text>` element that reads `label`.
    fn x_of(svg: &str, label: &str) -> f64 {
        let at = svg
            .find(&format!(">{label}</text>"))
            .unwrap_or_else(|| panic!("no label {label} in {svg}"));
        let tag = &svg[svg[..at].rfind("<text").unwrap()..at];
        tag.split(" x=\"")
            .nth(1)
            .unwrap()
            .split('"')
            .next()
            .unwrap()
            .parse()
            .unwrap()
    }

    #[test]
    fn log_spaced_points_get_a_log_axis_and_bands_are_drawn() {
        let dense = series(&[
            0, 100, 200, 300, 500, 700, 1000, 1500, 2000, 3000, 5000, 10000, 25000,
        ]);
        let even: Vec<u64> = (0..=25).map(|k| k * 1000).collect();
        assert!(log_axis(&dense) && !log_axis(&series(&even)));
        let svg = curves("t", &dense, &[], &[], None);
        assert!(
            svg.contains("(log scale)") && svg.contains("<polygon"),
            "{svg}"
        );
        // The 0–1000 stretch takes most of a log axis, under 5% of a linear one.
        let plot_w = (W - LEGEND) as f64 - 58.0 - 20.0;
        assert!(x_of(&svg, "1000") - x_of(&svg, "0") > 0.5 * plot_w, "{svg}");
        assert!(!curves("t", &series(&even), &[], &[], None).contains("(log scale)"));
    }

    #[test]
    fn shared_axes_and_reference_lines_are_drawn() {
        let short = series(&[0, 10, 20]);
        let axis = XAxis {
            max: 60,
            log: false,
        };
        let svg = curves(
            "t",
            &short,
            &[0],
            &[Reference {
                name: "blind go on test: 79.0%".into(),
                value: 0.79,
            }],
            Some(axis),
        );
        // The x axis runs to the shared 60, not this panel's 20.
        assert!(svg.contains(">60"), "{svg}");
        assert!(svg.contains("blind go on test: 79.0%"), "{svg}");
    }

    #[test]
    fn the_forest_plot_draws_each_row_in_its_verdicts_colour() {
        let rows = vec![
            ForestRow {
                label: "Fine-tuning: jumpstart (5 seeds)".into(),
                unit: Unit::Points,
                mean: 41.0,
                interval: Some((7.5, 74.5)),
                tone: Tone::Supported,
            },
            ForestRow {
                label: "Sim-to-real (3 seeds)".into(),
                unit: Unit::Iterations,
                mean: -120.0,
                interval: Some((-300.0, 60.0)),
                tone: Tone::NotSupported,
            },
        ];
        let svg = forest("Findings", &rows);
        assert!(
            svg.contains("Fine-tuning: jumpstart (5 seeds)")
                && svg.contains("training iterations")
                && svg.contains("points of success rate"),
            "{svg}"
        );
        for tone in [Tone::Supported, Tone::NotSupported] {
            assert!(
                svg.contains(&tone.css().to_uppercase()) || svg.contains(&tone.css()),
                "{}: {svg}",
                tone.css()
            );
        }
        assert!(
            svg.contains(&format!("height=\"{}\"", forest_height(2))),
            "{svg}"
        );
    }
}
