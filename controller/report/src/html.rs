//! Self-contained HTML pages: escaping, tables, a page with inline CSS (no JavaScript, no
//! network), [`references`], which lists every image and link a page refers to, and
//! [`check_references`], which checks that each exists next to the page (the tests of every
//! page writer call it).

use std::fmt::Write as _;
use std::path::Path;

use crate::Error;

/// `s` with `& < > " '` escaped for HTML text and attribute values.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// A table cell: text, or text with a pass/fail class.
#[derive(Debug, Clone, PartialEq)]
pub enum Td {
    /// Plain text (escaped).
    Text(String),
    /// A number, right-aligned.
    Num(String),
    /// A verdict: `true` green "pass", `false` red "FAIL", with the given text.
    Verdict(bool, String),
    /// A link: `href` (relative to the page) and its text.
    Link(String, String),
}

impl Td {
    /// A number with `digits` decimals, `—` when absent.
    pub fn num(v: Option<f64>, digits: usize) -> Self {
        Self::Num(v.map_or_else(|| "—".to_owned(), |v| format!("{v:.digits$}")))
    }
}

/// An HTML page under construction.
#[derive(Debug, Clone, Default)]
pub struct Page {
    title: String,
    body: String,
}

const CSS: &str = "body{font-family:'DejaVu Sans',Verdana,sans-serif;margin:1.5em auto;max-width:1250px;\
color:#111;line-height:1.35}h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.2em;margin-top:1.6em;\
border-bottom:1px solid #bbb}table{border-collapse:collapse;margin:.5em 0}th,td{border:1px solid #ccc;\
padding:.2em .55em}th{background:#f0f0f0;text-align:left}td.num{text-align:right;font-variant-numeric:\
tabular-nums}td.pass{background:#dff3df;color:#145214;font-weight:bold}td.fail{background:#f8d7d7;\
color:#8a1010;font-weight:bold}.banner{padding:.5em .8em;font-size:1.15em;font-weight:bold;\
display:inline-block}.ok{background:#dff3df;color:#145214}.bad{background:#f8d7d7;color:#8a1010}\
figure{display:inline-block;margin:.4em;vertical-align:top}figcaption{font-size:.9em;color:#444}\
img{max-width:100%;border:1px solid #ddd}p.note{color:#444;font-size:.92em}code{background:#f4f4f4}";

impl Page {
    /// A page titled `title` (also its first heading).
    pub fn new(title: &str) -> Self {
        let mut p = Self {
            title: title.to_owned(),
            body: String::new(),
        };
        let _ = writeln!(p.body, "<h1>{}</h1>", escape(title));
        p
    }

    /// A section heading.
    pub fn h2(&mut self, text: &str) -> &mut Self {
        let _ = writeln!(self.body, "<h2>{}</h2>", escape(text));
        self
    }

    /// A paragraph of text (escaped).
    pub fn p(&mut self, text: &str) -> &mut Self {
        let _ = writeln!(self.body, "<p>{}</p>", escape(text));
        self
    }

    /// A smaller explanatory paragraph (escaped).
    pub fn note(&mut self, text: &str) -> &mut Self {
        let _ = writeln!(self.body, "<p class=\"note\">{}</p>", escape(text));
        self
    }

    /// A pass/fail banner.
    pub fn banner(&mut self, ok: bool, text: &str) -> &mut Self {
        let _ = writeln!(
            self.body,
            "<p class=\"banner {}\">{}</p>",
            if ok { "ok" } else { "bad" },
            escape(text)
        );
        self
    }

    /// A link to `href` (relative to the page), with `text`.
    pub fn link(&mut self, href: &str, text: &str) -> &mut Self {
        let _ = writeln!(
            self.body,
            "<p><a href=\"{}\">{}</a></p>",
            escape(href),
            escape(text)
        );
        self
    }

    /// A list of links `(href, text)` on one line.
    pub fn links(&mut self, links: &[(String, String)]) -> &mut Self {
        let items: Vec<String> = links
            .iter()
            .map(|(h, t)| format!("<a href=\"{}\">{}</a>", escape(h), escape(t)))
            .collect();
        let _ = writeln!(self.body, "<p>{}</p>", items.join(" · "));
        self
    }

    /// A table with a header row.
    pub fn table(&mut self, header: &[&str], rows: &[Vec<Td>]) -> &mut Self {
        let _ = write!(self.body, "<table><tr>");
        for h in header {
            let _ = write!(self.body, "<th>{}</th>", escape(h));
        }
        let _ = writeln!(self.body, "</tr>");
        for row in rows {
            let _ = write!(self.body, "<tr>");
            for c in row {
                let _ = match c {
                    Td::Text(t) => write!(self.body, "<td>{}</td>", escape(t)),
                    Td::Num(t) => write!(self.body, "<td class=\"num\">{}</td>", escape(t)),
                    Td::Verdict(ok, t) => write!(
                        self.body,
                        "<td class=\"{}\">{}</td>",
                        if *ok { "pass" } else { "fail" },
                        escape(t)
                    ),
                    Td::Link(h, t) => write!(
                        self.body,
                        "<td><a href=\"{}\">{}</a></td>",
                        escape(h),
                        escape(t)
                    ),
                };
            }
            let _ = writeln!(self.body, "</tr>");
        }
        let _ = writeln!(self.body, "</table>");
        self
    }

    /// An image `src` (relative to the page) with a caption.
    pub fn figure(&mut self, src: &str, caption: &str, width_px: Option<u32>) -> &mut Self {
        let w = width_px
            .map(|w| format!(" width=\"{w}\""))
            .unwrap_or_default();
        let _ = writeln!(
            self.body,
            "<figure><a href=\"{s}\"><img src=\"{s}\" alt=\"{c}\"{w}></a><figcaption>{c}</figcaption></figure>",
            s = escape(src),
            c = escape(caption)
        );
        self
    }

    /// Preformatted text (escaped).
    pub fn pre(&mut self, text: &str) -> &mut Self {
        let _ = writeln!(self.body, "<pre>{}</pre>", escape(text));
        self
    }

    /// The whole document.
    pub fn finish(&self) -> String {
        format!(
            "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
             <title>{}</title>\n<style>{CSS}</style>\n</head>\n<body>\n{}</body>\n</html>\n",
            escape(&self.title),
            self.body
        )
    }
}

/// Every `src` and `href` value in `html` (unescaped), in order. A small attribute scanner,
/// enough for the pages this crate writes and for checking that what they refer to exists.
pub fn references(html: &str) -> Vec<String> {
    let mut out = Vec::new();
    let lower = html.to_ascii_lowercase();
    for attr in ["src=", "href="] {
        let mut from = 0;
        while let Some(k) = lower[from..].find(attr) {
            let at = from + k;
            from = at + attr.len();
            // An attribute, not text: preceded by whitespace inside a tag.
            let before = lower[..at].chars().last();
            if !before.is_some_and(char::is_whitespace) {
                continue;
            }
            let rest = &html[from..];
            let (quote, body) = match rest.chars().next() {
                Some(q @ ('"' | '\'')) => (q, &rest[1..]),
                _ => continue,
            };
            if let Some(end) = body.find(quote) {
                out.push(unescape(&body[..end]));
            }
        }
    }
    out
}

/// Reads the page at `path` and checks that every image and link it refers to (fragments,
/// `mailto:` and absolute URLs aside; the pages this crate writes have none of the latter) is
/// a file relative to it; returns the references, or names the first that is missing.
pub fn check_references(path: &Path) -> Result<Vec<String>, Error> {
    let html = std::fs::read_to_string(path).map_err(|source| Error::Io {
        path: path.to_owned(),
        source,
    })?;
    let dir = path.parent().unwrap_or_else(|| Path::new("."));
    let refs = references(&html);
    for r in &refs {
        if r.starts_with('#') || r.starts_with("mailto:") || r.contains("://") {
            continue;
        }
        let file = r.split('#').next().unwrap_or(r);
        if !dir.join(file).is_file() {
            return Err(Error::invalid(
                &path.display().to_string(),
                format!("refers to {r}, which does not exist"),
            ));
        }
    }
    Ok(refs)
}

fn unescape(s: &str) -> String {
    s.replace("&quot;", "\"")
        .replace("&#39;", "'")
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&amp;", "&")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_page_escapes_text_and_lists_its_references() {
        let mut p = Page::new("run <1> & \"two\"");
        p.figure("femur_anterior.png", "a < b", Some(300))
            .link("controller/report.html", "loop")
            .table(
                &["plane", "goal"],
                &[vec![
                    Td::Text("<x>".into()),
                    Td::Verdict(false, "FAIL".into()),
                    Td::Link("femur/campaign.html".into(), "femur".into()),
                ]],
            )
            .p("src=\"not-a-reference.png\" in text");
        let html = p.finish();
        assert!(html.contains("run &lt;1&gt; &amp; &quot;two&quot;"));
        assert!(html.contains("<td class=\"fail\">FAIL</td>"));
        assert!(!html.contains("<script"));
        assert_eq!(
            references(&html),
            vec![
                "femur_anterior.png",
                "femur_anterior.png",
                "controller/report.html",
                "femur/campaign.html"
            ]
        );
        let dir = std::env::temp_dir().join(format!("tka-report-refs-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("controller")).unwrap();
        let page = dir.join("page.html");
        std::fs::write(&page, &html).unwrap();
        std::fs::write(dir.join("femur_anterior.png"), b"").unwrap();
        let err = check_references(&page).unwrap_err().to_string();
        assert!(err.contains("controller/report.html"), "{err}");
        std::fs::write(dir.join("controller/report.html"), b"").unwrap();
        assert!(check_references(&page).is_err());
        std::fs::create_dir_all(dir.join("femur")).unwrap();
        std::fs::write(dir.join("femur/campaign.html"), b"").unwrap();
        assert_eq!(check_references(&page).unwrap().len(), 4);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
