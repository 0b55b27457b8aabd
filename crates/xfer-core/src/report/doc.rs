//! The report as a sequence of blocks, so that one walk writes both pages:
//! Markdown text (in both), figures (inline SVG in the HTML, an image link in
//! the Markdown), the verdicts' list (coloured in the HTML), and long tables
//! folded under a one-line summary in the HTML (`<details>`; the Markdown
//! keeps them whole).
use std::fmt::Write;

use super::figures::Tone;

/// A figure: its file name, its caption and the SVG.
pub type Figure = (String, String, String);

pub enum Block {
    Md(String),
    Figure(Figure),
    /// Figures side by side (small multiples with shared axes).
    Row(Vec<Figure>),
    /// One sentence per finding, each in its verdict's colour.
    Verdicts(Vec<(Tone, String)>),
    /// A long table: its summary line, then the Markdown shown when opened.
    Fold {
        summary: String,
        md: String,
    },
}

/// Blocks, with the Markdown being written into `text` until the next
/// figure or fold.
#[derive(Default)]
pub struct Doc {
    pub blocks: Vec<Block>,
    text: String,
}

impl Doc {
    fn flush(&mut self) {
        if !self.text.is_empty() {
            self.blocks.push(Block::Md(std::mem::take(&mut self.text)));
        }
    }

    pub fn push_str(&mut self, s: &str) {
        self.text.push_str(s);
    }

    pub fn block(&mut self, b: Block) {
        // A row of one figure is that figure, at its own size.
        let b = match b {
            Block::Row(fs) if fs.is_empty() => return,
            Block::Row(mut fs) if fs.len() == 1 => Block::Figure(fs.remove(0)),
            b => b,
        };
        self.flush();
        self.blocks.push(b);
    }

    pub fn figure(&mut self, f: Figure) {
        self.block(Block::Figure(f));
    }

    pub fn fold(&mut self, summary: impl Into<String>, md: String) {
        if !md.is_empty() {
            self.block(Block::Fold {
                summary: summary.into(),
                md,
            });
        }
    }

    /// Another document's blocks, after this one's.
    pub fn append(&mut self, other: Doc) {
        self.extend(other.finish());
    }

    /// Blocks after this document's.
    pub fn extend(&mut self, blocks: Vec<Block>) {
        self.flush();
        self.blocks.extend(blocks);
    }

    pub fn finish(mut self) -> Vec<Block> {
        self.flush();
        self.blocks
    }
}

impl Write for Doc {
    fn write_str(&mut self, s: &str) -> std::fmt::Result {
        self.text.push_str(s);
        Ok(())
    }
}

/// Blocks as a section of a larger page: every heading one level down and
/// every figure's file name given `-{suffix}`, so that several reports
/// (one per combination of axis values) share one page and one folder.
pub fn nested(blocks: Vec<Block>, suffix: &str) -> Vec<Block> {
    let demote = |md: String| -> String {
        md.split_inclusive('\n')
            .map(|line| {
                if line.starts_with('#') {
                    format!("#{line}")
                } else {
                    line.to_owned()
                }
            })
            .collect()
    };
    let rename = |(name, title, svg): Figure| (format!("{name}-{suffix}"), title, svg);
    blocks
        .into_iter()
        .map(|b| match b {
            Block::Md(s) => Block::Md(demote(s)),
            Block::Figure(f) => Block::Figure(rename(f)),
            Block::Row(fs) => Block::Row(fs.into_iter().map(rename).collect()),
            Block::Fold { summary, md } => Block::Fold {
                summary,
                md: demote(md),
            },
            b => b,
        })
        .collect()
}

/// Every figure of the blocks, in order.
pub fn figures(blocks: &[Block]) -> Vec<&Figure> {
    blocks
        .iter()
        .flat_map(|b| match b {
            Block::Figure(f) => vec![f],
            Block::Row(fs) => fs.iter().collect(),
            _ => Vec::new(),
        })
        .collect()
}

/// The Markdown page: text and tables whole, figures as image links.
pub fn markdown(blocks: &[Block]) -> String {
    let mut md = String::new();
    let image = |md: &mut String, (name, title, _): &Figure| {
        let alt = if title.is_empty() { name } else { title };
        let _ = writeln!(md, "\n![{alt}]({name}.svg)");
    };
    for b in blocks {
        match b {
            Block::Md(s) => md.push_str(s),
            Block::Figure(f) => image(&mut md, f),
            Block::Row(fs) => fs.iter().for_each(|f| image(&mut md, f)),
            Block::Verdicts(v) => {
                md.push('\n');
                for (_, s) in v {
                    let _ = writeln!(md, "- {s}");
                }
            }
            Block::Fold { md: text, .. } => md.push_str(text),
        }
    }
    md
}

/// A figure inline; the caption only where the SVG has no title of its own.
fn figure_html(html: &mut String, (name, title, svg): &Figure) {
    let caption = if title.is_empty() {
        String::new()
    } else {
        format!("<figcaption><b>{}</b></figcaption>", escape(title))
    };
    let _ = writeln!(html, "<figure id=\"{name}\">{caption}\n{svg}</figure>");
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1340px;margin:0.6em auto;padding:0 1em;line-height:1.35}\
h1{margin:0.2em 0;font-size:1.6em}h2{margin:1.2em 0 0.4em}\
table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:3px 8px;vertical-align:top}\
figure{margin:0.6em 0}figure svg{max-width:100%;height:auto}\
.row{display:grid;grid-template-columns:repeat(3,1fr);gap:0.5em}.row figure{margin:0}\
ul.verdicts{list-style:none;padding:0;margin:0.2em 0}ul.verdicts li{margin:0.15em 0}\
.tone{display:inline-block;min-width:7.5em;padding:0 0.4em;margin-right:0.5em;border-radius:3px;color:#fff;font-size:0.9em;text-align:center}\
details{margin:0.5em 0}summary{cursor:pointer}";

/// The self-contained page.
pub fn html(blocks: &[Block]) -> String {
    let mut html = format!(
        "<!doctype html>\n<html><head><meta charset=\"utf-8\"><title>xfer report</title><style>{STYLE}</style></head><body>\n"
    );
    for b in blocks {
        match b {
            Block::Md(s) => html.push_str(&markdown_to_html(s)),
            Block::Figure(f) => figure_html(&mut html, f),
            Block::Row(fs) => {
                html.push_str("<div class=\"row\">\n");
                fs.iter().for_each(|f| figure_html(&mut html, f));
                html.push_str("</div>\n");
            }
            Block::Verdicts(v) => {
                html.push_str("<ul class=\"verdicts\" id=\"verdicts\">\n");
                for (tone, s) in v {
                    let _ = writeln!(
                        html,
                        "<li><span class=\"tone\" style=\"background:{}\">{}</span>{}</li>",
                        tone.css(),
                        tone.name(),
                        inline_html(s)
                    );
                }
                html.push_str("</ul>\n");
            }
            Block::Fold { summary, md } => {
                let _ = writeln!(
                    html,
                    "<details><summary>{}</summary>\n{}</details>",
                    inline_html(summary),
                    markdown_to_html(md)
                );
            }
        }
    }
    html.push_str("</body></html>\n");
    html
}

/// One line of Markdown as inline HTML (no paragraph around it).
fn inline_html(s: &str) -> String {
    let h = markdown_to_html(s);
    let h = h.trim();
    h.strip_prefix("<p>")
        .and_then(|h| h.strip_suffix("</p>"))
        .unwrap_or(h)
        .to_owned()
}

/// The summary's Markdown as HTML (CommonMark with tables). Raw HTML in it
/// (from a name in the database, say) is shown as text, never passed on.
pub fn markdown_to_html(md: &str) -> String {
    use pulldown_cmark::{Event, Options, Parser};
    let events = Parser::new_ext(md, Options::ENABLE_TABLES).map(|e| match e {
        Event::Html(raw) | Event::InlineHtml(raw) => Event::Text(raw),
        e => e,
    });
    let mut html = String::new();
    pulldown_cmark::html::push_html(&mut html, events);
    html
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_becomes_html_and_raw_html_stays_text() {
        let html = markdown_to_html(
            "## Direct copy\n\n| a | b |\n|---|---|\n| **1** | <script>x</script> |\n\n- one\n",
        );
        assert!(
            html.contains("<h2>Direct copy</h2>")
                && html.contains("<table>")
                && html.contains("<strong>1</strong>")
                && html.contains("<li>one</li>"),
            "{html}"
        );
        assert!(
            html.contains("&lt;script&gt;") && !html.contains("<script>"),
            "{html}"
        );
    }

    #[test]
    fn a_fold_is_details_in_the_page_and_whole_in_the_markdown() {
        let mut d = Doc::default();
        d.push_str("## Fine-tuning\n");
        d.figure(("f".into(), "F".into(), "<svg></svg>".into()));
        d.fold("**Jumpstart** per pair", "\n| a |\n|---|\n| 1 |\n".into());
        let blocks = d.finish();
        let (md, page) = (markdown(&blocks), html(&blocks));
        assert!(
            md.contains("![F](f.svg)") && md.contains("| 1 |") && !md.contains("details"),
            "{md}"
        );
        assert!(
            page.contains("<details><summary><strong>Jumpstart</strong> per pair</summary>")
                && page.contains("<figure id=\"f\">")
                && page.find("<h2>").unwrap() < page.find("<figure").unwrap(),
            "{page}"
        );
    }
}
