//! `report.html`: the report as one self-contained page, made from the same Markdown as
//! `report.md` (so the two cannot drift) by pulldown-cmark (CommonMark with tables): tables
//! sortable by a click on a column head (numbers sort as numbers) and figures embedded as data
//! URIs. No network, no external file.

use std::path::Path;

use base64::Engine;
use pulldown_cmark::{CowStr, Event, Options, Parser, Tag, TagEnd};

/// The page for `markdown`, whose image links are relative to `dir`. An image that cannot be
/// read is shown as its alt text with the reason.
pub fn report_html(markdown: &str, title: &str, dir: &Path) -> String {
    let mut events = Vec::new();
    // An image's alt text is the text events up to its end: collected, then the image is one
    // HTML event with the file embedded.
    let mut open_image: Option<(String, String)> = None;
    for event in Parser::new_ext(markdown, Options::ENABLE_TABLES) {
        match (&mut open_image, event) {
            (None, Event::Start(Tag::Image { dest_url, .. })) => {
                open_image = Some((dest_url.to_string(), String::new()));
            }
            (Some((_, alt)), Event::Text(t) | Event::Code(t)) => alt.push_str(&t),
            (Some(_), Event::End(TagEnd::Image)) => {
                if let Some((file, alt)) = open_image.take() {
                    events.push(Event::InlineHtml(CowStr::from(image(&alt, &file, dir))));
                }
            }
            (Some(_), _) => {}
            // Raw HTML in the Markdown is shown as text, never run.
            (None, Event::Html(h) | Event::InlineHtml(h)) => events.push(Event::Text(h)),
            (None, e) => events.push(e),
        }
    }
    let mut body = String::new();
    pulldown_cmark::html::push_html(&mut body, events.into_iter());
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n{body}<script>{SCRIPT}</script>\n</body>\n</html>\n",
        escape(title)
    )
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1250px;margin:2em auto;padding:0 1em;line-height:1.45;color:#222}\
table{border-collapse:collapse;margin:1em 0;font-size:14px}th,td{border:1px solid #bbb;padding:3px 8px;text-align:left}\
th{background:#eee;cursor:pointer;user-select:none}th.sorted-asc::after{content:' \\25B2'}th.sorted-desc::after{content:' \\25BC'}\
tr:nth-child(even) td{background:#f7f7f7}img{max-width:100%;border:1px solid #ddd;margin:.5em 0}code{background:#f2f2f2;padding:0 3px}";

/// Click a column head to sort its table (numbers as numbers, `12.5%` as 12.5); every table
/// gets the class `sortable` when the script has run.
const SCRIPT: &str = r#"
for (const table of document.querySelectorAll('table')) {
  table.classList.add('sortable');
  const heads = table.querySelectorAll('th');
  heads.forEach((th, col) => th.addEventListener('click', () => {
    const body = table.tBodies[0];
    const rows = Array.from(body.rows);
    const asc = !th.classList.contains('sorted-asc');
    heads.forEach(h => h.classList.remove('sorted-asc', 'sorted-desc'));
    th.classList.add(asc ? 'sorted-asc' : 'sorted-desc');
    const key = r => {
      const t = r.cells[col] ? r.cells[col].textContent.trim() : '';
      const n = parseFloat(t.replace(/[%°+]/g, ''));
      return isNaN(n) ? t : n;
    };
    rows.sort((a, b) => {
      const x = key(a), y = key(b);
      const c = (typeof x === 'number' && typeof y === 'number') ? x - y : String(x).localeCompare(String(y));
      return asc ? c : -c;
    });
    rows.forEach(r => body.appendChild(r));
  }));
}
"#;

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn image(alt: &str, file: &str, dir: &Path) -> String {
    let path = dir.join(file);
    match std::fs::read(&path) {
        Ok(bytes) => {
            let mime = match path.extension().and_then(|e| e.to_str()) {
                Some("jpg" | "jpeg") => "image/jpeg",
                Some("svg") => "image/svg+xml",
                _ => "image/png",
            };
            format!(
                "<img alt=\"{}\" src=\"data:{mime};base64,{}\">",
                escape(alt),
                base64::engine::general_purpose::STANDARD.encode(bytes)
            )
        }
        Err(e) => format!("<em>[{}: {} ({e})]</em>", escape(alt), escape(file)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_reports_markdown_by_hand() {
        let dir = tempfile::tempdir().unwrap();
        image::RgbImage::from_pixel(2, 2, image::Rgb([1, 2, 3]))
            .save(dir.path().join("a.png"))
            .unwrap();
        let md = "# Title <x>\n\nSome **bold** and `a<b` text\ncontinued, <script>alert(1)</script>.\n\n| method | median m |\n|---|---|\n| a & b | 1.50 |\n| c | 10.0 |\n\n- one\n- two\n\n![fig](a.png) ![gone](missing.png)\n";
        let html = report_html(md, "T", dir.path());
        assert!(html.contains("<h1>Title &lt;x&gt;</h1>"), "{html}");
        assert!(
            html.contains("<p>Some <strong>bold</strong> and <code>a&lt;b</code> text\ncontinued, &lt;script&gt;"),
            "{html}"
        );
        assert!(
            html.contains("<thead><tr><th>method</th><th>median m</th></tr></thead>"),
            "{html}"
        );
        assert!(
            html.contains("<tr><td>a &amp; b</td><td>1.50</td></tr>"),
            "{html}"
        );
        assert_eq!(html.matches("<tr>").count(), 3, "the rule row is not a row");
        assert!(
            html.contains("<ul>\n<li>one</li>\n<li>two</li>\n</ul>"),
            "{html}"
        );
        assert!(
            html.contains("<img alt=\"fig\" src=\"data:image/png;base64,iVBORw0KGgo"),
            "{html}"
        );
        assert!(html.contains("[gone: missing.png"), "{html}");
        assert!(!html.contains("<script>alert"), "raw HTML is text: {html}");
        assert!(
            !html.contains("http://") && !html.contains("https://"),
            "no network"
        );
    }
}
