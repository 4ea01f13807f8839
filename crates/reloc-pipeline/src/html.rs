//! `report.html`: the report as one self-contained page, made from the same Markdown as
//! `report.md` (so the two cannot drift): headings, paragraphs, lists, tables (sortable by a
//! click on a column head; numbers sort as numbers) and figures embedded as data URIs. No
//! network, no external file. Only the Markdown the report uses is understood.

use std::path::Path;

use base64::Engine;

/// The page for `markdown`, whose image links are relative to `dir`. An image that cannot be
/// read is shown as its alt text with the reason.
pub fn report_html(markdown: &str, title: &str, dir: &Path) -> String {
    let mut body = String::new();
    let lines: Vec<&str> = markdown.lines().collect();
    let mut i = 0;
    let mut para: Vec<String> = Vec::new();
    let flush = |para: &mut Vec<String>, body: &mut String| {
        if !para.is_empty() {
            body.push_str(&format!("<p>{}</p>\n", para.join(" ")));
            para.clear();
        }
    };
    while i < lines.len() {
        let line = lines[i].trim_end();
        if line.trim().is_empty() {
            flush(&mut para, &mut body);
            i += 1;
            continue;
        }
        if let Some((level, text)) = heading(line) {
            flush(&mut para, &mut body);
            body.push_str(&format!("<h{level}>{}</h{level}>\n", inline(text, dir)));
            i += 1;
            continue;
        }
        if line.starts_with('|') {
            flush(&mut para, &mut body);
            let start = i;
            while i < lines.len() && lines[i].trim_start().starts_with('|') {
                i += 1;
            }
            body.push_str(&table(&lines[start..i], dir));
            continue;
        }
        if let Some(item) = line.strip_prefix("- ") {
            flush(&mut para, &mut body);
            body.push_str("<ul>\n");
            body.push_str(&format!("<li>{}</li>\n", inline(item, dir)));
            i += 1;
            while i < lines.len() {
                match lines[i].trim_end().strip_prefix("- ") {
                    Some(item) => body.push_str(&format!("<li>{}</li>\n", inline(item, dir))),
                    None => break,
                }
                i += 1;
            }
            body.push_str("</ul>\n");
            continue;
        }
        para.push(inline(line, dir));
        i += 1;
    }
    flush(&mut para, &mut body);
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

fn heading(line: &str) -> Option<(usize, &str)> {
    let level = line.chars().take_while(|c| *c == '#').count();
    (1..=6)
        .contains(&level)
        .then(|| line[level..].strip_prefix(' '))
        .flatten()
        .map(|t| (level, t))
}

fn cells(row: &str) -> Vec<&str> {
    let row = row.trim();
    let row = row.strip_prefix('|').unwrap_or(row);
    let row = row.strip_suffix('|').unwrap_or(row);
    row.split('|').map(str::trim).collect()
}

fn table(rows: &[&str], dir: &Path) -> String {
    let mut out = String::from("<table>\n<thead><tr>");
    let head = rows.first().map(|r| cells(r)).unwrap_or_default();
    for c in &head {
        out.push_str(&format!("<th>{}</th>", inline(c, dir)));
    }
    out.push_str("</tr></thead>\n<tbody>\n");
    let is_rule = |r: &str| {
        cells(r)
            .iter()
            .all(|c| c.chars().all(|x| matches!(x, '-' | ':')))
    };
    for r in rows.iter().skip(1).filter(|r| !is_rule(r)) {
        out.push_str("<tr>");
        for c in cells(r) {
            out.push_str(&format!("<td>{}</td>", inline(c, dir)));
        }
        out.push_str("</tr>\n");
    }
    out.push_str("</tbody>\n</table>\n");
    out
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Inline Markdown: images `![alt](file)` (embedded), `**bold**`, `*emphasis*`, `` `code` ``.
fn inline(text: &str, dir: &Path) -> String {
    let mut out = String::new();
    let mut rest = text;
    while let Some(start) = rest.find("![") {
        out.push_str(&spans(&rest[..start]));
        let after = &rest[start + 2..];
        let parsed = after.find("](").and_then(|a| {
            let close = after[a + 2..].find(')')?;
            Some((&after[..a], &after[a + 2..a + 2 + close], a + 2 + close + 1))
        });
        match parsed {
            Some((alt, file, used)) => {
                out.push_str(&image(alt, file, dir));
                rest = &after[used..];
            }
            None => {
                out.push_str("![");
                rest = after;
            }
        }
    }
    out.push_str(&spans(rest));
    out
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

/// `**bold**`, `*emphasis*` and `` `code` `` of escaped text.
fn spans(text: &str) -> String {
    let mut out = String::new();
    let mut bold = false;
    let mut em = false;
    let mut code = false;
    let chars: Vec<char> = text.chars().collect();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        if c == '`' {
            out.push_str(if code { "</code>" } else { "<code>" });
            code = !code;
        } else if code {
            out.push_str(&escape(&c.to_string()));
        } else if c == '*' && chars.get(i + 1) == Some(&'*') {
            out.push_str(if bold { "</strong>" } else { "<strong>" });
            bold = !bold;
            i += 1;
        } else if c == '*' {
            out.push_str(if em { "</em>" } else { "<em>" });
            em = !em;
        } else {
            out.push_str(&escape(&c.to_string()));
        }
        i += 1;
    }
    for (open, close) in [(code, "</code>"), (bold, "</strong>"), (em, "</em>")] {
        if open {
            out.push_str(close);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn markdown_subset_by_hand() {
        let dir = tempfile::tempdir().unwrap();
        image::RgbImage::from_pixel(2, 2, image::Rgb([1, 2, 3]))
            .save(dir.path().join("a.png"))
            .unwrap();
        let md = "# Title <x>\n\nSome **bold** and `a<b` text\ncontinued.\n\n| method | median m |\n|---|---|\n| a & b | 1.50 |\n| c | 10.0 |\n\n- one\n- two\n\n![fig](a.png) ![gone](missing.png)\n";
        let html = report_html(md, "T", dir.path());
        assert!(html.contains("<h1>Title &lt;x&gt;</h1>"), "{html}");
        assert!(
            html.contains(
                "<p>Some <strong>bold</strong> and <code>a&lt;b</code> text continued.</p>"
            ),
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
        assert!(
            !html.contains("http://") && !html.contains("https://"),
            "no network"
        );
    }
}
