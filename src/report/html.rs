//! One self-contained HTML page: headings, paragraphs, tables and inline SVG figures, with
//! its style inline and no external resource (it opens in any browser, offline).

use std::fmt::Write as _;

/// A table of an [`HtmlPage`].
#[derive(Clone, Debug, Default, PartialEq)]
pub struct HtmlTable {
    /// Caption (its `id` is derived from it).
    pub caption: String,
    /// Column headings.
    pub header: Vec<String>,
    /// Rows of cells (text; escaped when written).
    pub rows: Vec<Vec<String>>,
}

#[derive(Clone, Debug, PartialEq)]
enum Block {
    Heading(String),
    Paragraph(String),
    Table(HtmlTable),
    Svg(String, String),
}

/// A self-contained HTML page, built block by block.
///
/// ```
/// use infotwin::report::{HtmlPage, HtmlTable};
/// let page = HtmlPage::new("Run <1>")
///     .paragraph("a & b")
///     .table(HtmlTable { caption: "Alarms".into(), header: vec!["t".into()], rows: vec![vec!["1.5".into()]] })
///     .svg("figure", "<svg xmlns=\"http://www.w3.org/2000/svg\"></svg>")
///     .render();
/// assert!(page.contains("<title>Run &lt;1&gt;</title>") && page.contains("a &amp; b"));
/// assert!(page.contains("<td>1.5</td>") && page.contains("<figure id=\"figure\"><svg"));
/// assert!(!page.contains("<link") && !page.contains("<script")); // nothing loaded from elsewhere
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct HtmlPage {
    title: String,
    blocks: Vec<Block>,
}

/// `text` with `&`, `<`, `>` and `"` escaped.
pub fn escape_html(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    for c in text.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            c => out.push(c),
        }
    }
    out
}

fn slug(text: &str) -> String {
    let s: String = text
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '-'
            }
        })
        .collect();
    s.trim_matches('-').to_string()
}

const STYLE: &str =
    "body{font-family:sans-serif;max-width:1100px;margin:1em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:0.5em 0 1.5em}\
th,td{border:1px solid #bbb;padding:0.2em 0.6em;text-align:left;font-size:0.9em}\
th{background:#eee}caption{font-weight:bold;text-align:left;padding:0.3em 0}\
figure{margin:1em 0}svg{max-width:100%;height:auto}";

impl HtmlPage {
    /// An empty page with this title (also its first heading).
    pub fn new(title: impl Into<String>) -> Self {
        HtmlPage {
            title: title.into(),
            blocks: Vec::new(),
        }
    }

    /// Adds a section heading.
    pub fn heading(mut self, text: impl Into<String>) -> Self {
        self.blocks.push(Block::Heading(text.into()));
        self
    }

    /// Adds a paragraph of text.
    pub fn paragraph(mut self, text: impl Into<String>) -> Self {
        self.blocks.push(Block::Paragraph(text.into()));
        self
    }

    /// Adds a table.
    pub fn table(mut self, table: HtmlTable) -> Self {
        self.blocks.push(Block::Table(table));
        self
    }

    /// Adds an SVG document inline, in a `<figure id="{id}">` (its XML declaration and
    /// doctype, if any, are dropped: they are not allowed inside HTML).
    pub fn svg(mut self, id: impl Into<String>, svg: impl Into<String>) -> Self {
        self.blocks.push(Block::Svg(id.into(), svg.into()));
        self
    }

    /// The page.
    pub fn render(&self) -> String {
        let mut o = String::new();
        let t = escape_html(&self.title);
        let _ = write!(
            o,
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
             <title>{t}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{t}</h1>\n"
        );
        for b in &self.blocks {
            match b {
                Block::Heading(h) => {
                    let _ = writeln!(o, "<h2>{}</h2>", escape_html(h));
                }
                Block::Paragraph(p) => {
                    let _ = writeln!(o, "<p>{}</p>", escape_html(p));
                }
                Block::Table(tb) => {
                    let _ = writeln!(
                        o,
                        "<table id=\"{}\">\n<caption>{}</caption>",
                        slug(&tb.caption),
                        escape_html(&tb.caption)
                    );
                    o.push_str("<thead><tr>");
                    for h in &tb.header {
                        let _ = write!(o, "<th>{}</th>", escape_html(h));
                    }
                    o.push_str("</tr></thead>\n<tbody>\n");
                    for r in &tb.rows {
                        o.push_str("<tr>");
                        for c in r {
                            let _ = write!(o, "<td>{}</td>", escape_html(c));
                        }
                        o.push_str("</tr>\n");
                    }
                    o.push_str("</tbody>\n</table>\n");
                }
                Block::Svg(id, svg) => {
                    let body = svg
                        .find("<svg")
                        .map_or(svg.as_str(), |i| &svg[i..])
                        .trim_end();
                    let _ = writeln!(o, "<figure id=\"{}\">{body}</figure>", escape_html(id));
                }
            }
        }
        o.push_str("</body>\n</html>\n");
        o
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_text_and_drops_the_xml_declaration() {
        let p = HtmlPage::new("t")
            .heading("<h>")
            .svg("f", "<?xml version=\"1.0\"?>\n<svg></svg>\n")
            .render();
        assert!(p.contains("<h2>&lt;h&gt;</h2>"));
        assert!(p.contains("<figure id=\"f\"><svg></svg></figure>"));
        assert!(!p.contains("<?xml"));
        assert_eq!(slug("Events: first alarms"), "events--first-alarms");
    }
}
