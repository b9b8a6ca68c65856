//! The small Markdown subset the `paper` report writes, rendered to one self-contained HTML
//! page (images inlined as base64 `data:` URIs): `#`–`###` headings, paragraphs, `-` lists,
//! fenced code blocks, pipe tables (second row the `|---|` separator), an image alone on its
//! line `![caption](file.png)`, and inline `` `code` ``, `**bold**` and `[text](url)`.

/// Standard base64 (RFC 4648, with `=` padding).
pub fn base64(bytes: &[u8]) -> String {
    const A: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut out = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for c in bytes.chunks(3) {
        let b = [c[0], *c.get(1).unwrap_or(&0), *c.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        for (i, shift) in [18, 12, 6, 0].into_iter().enumerate() {
            if i <= c.len() {
                out.push(A[((n >> shift) & 63) as usize] as char);
            } else {
                out.push('=');
            }
        }
    }
    out
}

/// Escape `&`, `<`, `>`, `"`.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Inline markup of one escaped line: `code` first (its content is left alone), then
/// **bold** and [text](url).
fn inline(text: &str) -> String {
    let mut out = String::new();
    for (i, part) in text.split('`').enumerate() {
        if i % 2 == 1 {
            out.push_str("<code>");
            out.push_str(&escape(part));
            out.push_str("</code>");
        } else {
            let e = escape(part);
            let mut b = String::new();
            for (j, q) in e.split("**").enumerate() {
                if j % 2 == 1 {
                    b.push_str("<strong>");
                    b.push_str(q);
                    b.push_str("</strong>");
                } else {
                    b.push_str(q);
                }
            }
            out.push_str(&links(&b));
        }
    }
    out
}

/// `[text](url)` → `<a href="url">text</a>` (already escaped text).
fn links(s: &str) -> String {
    let mut out = String::new();
    let mut rest = s;
    while let Some(a) = rest.find('[') {
        let Some(b) = rest[a..].find("](").map(|x| a + x) else {
            break;
        };
        let Some(c) = rest[b..].find(')').map(|x| b + x) else {
            break;
        };
        out.push_str(&rest[..a]);
        out.push_str(&format!(
            "<a href=\"{}\">{}</a>",
            &rest[b + 2..c],
            &rest[a + 1..b]
        ));
        rest = &rest[c + 1..];
    }
    out.push_str(rest);
    out
}

fn cells(line: &str) -> Vec<&str> {
    let t = line.trim().trim_start_matches('|').trim_end_matches('|');
    t.split('|').map(str::trim).collect()
}

/// An image line `![caption](src)`: `(caption, src)`.
fn image(line: &str) -> Option<(&str, &str)> {
    let l = line.trim();
    let rest = l.strip_prefix("![")?;
    let mid = rest.find("](")?;
    let src = rest[mid + 2..].strip_suffix(')')?;
    Some((&rest[..mid], src))
}

const STYLE: &str = "body{font-family:DejaVu Sans,Helvetica,Arial,sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;line-height:1.45;color:#222}\
table{border-collapse:collapse;margin:1em 0;font-size:0.9em}td,th{border:1px solid #bbb;padding:4px 8px;vertical-align:top}th{background:#eee}\
tr:nth-child(even) td{background:#fafafa}pre{background:#f4f4f4;padding:8px;overflow-x:auto;font-size:0.85em}code{background:#f4f4f4;padding:0 2px}\
figure{margin:1em 0}img{max-width:100%;border:1px solid #ddd}figcaption{font-size:0.9em;color:#555}";

/// Render `md` (the subset above) to a complete HTML page titled `title`; `image_bytes(src)`
/// gives the bytes of a PNG named in the Markdown (`None` → the image is left as a link).
pub fn to_html(md: &str, title: &str, image_bytes: &dyn Fn(&str) -> Option<Vec<u8>>) -> String {
    let mut h = format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{}</title><style>{STYLE}</style></head><body>\n",
        escape(title)
    );
    let lines: Vec<&str> = md.lines().collect();
    let mut i = 0;
    let mut para: Vec<&str> = Vec::new();
    let flush = |para: &mut Vec<&str>, h: &mut String| {
        if !para.is_empty() {
            h.push_str("<p>");
            h.push_str(&inline(&para.join(" ")));
            h.push_str("</p>\n");
            para.clear();
        }
    };
    while i < lines.len() {
        let l = lines[i];
        let t = l.trim_start();
        if t.starts_with("```") {
            flush(&mut para, &mut h);
            h.push_str("<pre><code>");
            i += 1;
            while i < lines.len() && !lines[i].trim_start().starts_with("```") {
                h.push_str(&escape(lines[i]));
                h.push('\n');
                i += 1;
            }
            h.push_str("</code></pre>\n");
            i += 1;
            continue;
        }
        if let Some(level) = (1..=3)
            .rev()
            .find(|&n| t.starts_with(&format!("{} ", "#".repeat(n))))
        {
            flush(&mut para, &mut h);
            let text = &t[level + 1..];
            h.push_str(&format!("<h{level}>{}</h{level}>\n", inline(text)));
            i += 1;
            continue;
        }
        if t.starts_with('|') {
            flush(&mut para, &mut h);
            h.push_str("<table>\n");
            let mut first = true;
            while i < lines.len() && lines[i].trim_start().starts_with('|') {
                let row = lines[i];
                let cs = cells(row);
                let is_sep = cs
                    .iter()
                    .all(|c| !c.is_empty() && c.chars().all(|ch| ch == '-' || ch == ':'));
                if !is_sep {
                    let tag = if first { "th" } else { "td" };
                    h.push_str("<tr>");
                    for c in cs {
                        h.push_str(&format!("<{tag}>{}</{tag}>", inline(c)));
                    }
                    h.push_str("</tr>\n");
                    first = false;
                }
                i += 1;
            }
            h.push_str("</table>\n");
            continue;
        }
        if t.starts_with("- ") {
            flush(&mut para, &mut h);
            h.push_str("<ul>\n");
            while i < lines.len() && lines[i].trim_start().starts_with("- ") {
                let mut item = lines[i].trim_start()[2..].to_string();
                i += 1;
                // Continuation lines of the item (indented, not a new item).
                while i < lines.len()
                    && lines[i].starts_with("  ")
                    && !lines[i].trim_start().starts_with("- ")
                    && !lines[i].trim().is_empty()
                {
                    item.push(' ');
                    item.push_str(lines[i].trim());
                    i += 1;
                }
                h.push_str(&format!("<li>{}</li>\n", inline(&item)));
            }
            h.push_str("</ul>\n");
            continue;
        }
        if let Some((cap, src)) = image(l) {
            flush(&mut para, &mut h);
            match image_bytes(src) {
                Some(b) => h.push_str(&format!(
                    "<figure><img alt=\"{}\" src=\"data:image/png;base64,{}\"><figcaption>{}</figcaption></figure>\n",
                    escape(cap),
                    base64(&b),
                    inline(cap)
                )),
                None => h.push_str(&format!(
                    "<p><a href=\"{}\">{}</a></p>\n",
                    escape(src),
                    inline(cap)
                )),
            }
            i += 1;
            continue;
        }
        if t.is_empty() {
            flush(&mut para, &mut h);
        } else {
            para.push(t);
        }
        i += 1;
    }
    flush(&mut para, &mut h);
    h.push_str("</body></html>\n");
    h
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        let v = [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ];
        for (a, b) in v {
            assert_eq!(base64(a.as_bytes()), b);
        }
    }

    #[test]
    fn renders_the_subset() {
        let md = "# Title\n\nSome `a<b` and **bold** [x](http://e).\nmore\n\n| a | b |\n|---|---:|\n| 1 | 2 |\n\n- one\n  two\n- three\n\n```\nvs3d <x>\n```\n![Fig. 1](f.png)\n![missing](g.png)\n";
        let h = to_html(md, "T", &|s| (s == "f.png").then(|| vec![1, 2, 3]));
        assert!(h.contains("<h1>Title</h1>"));
        assert!(h.contains("<p>Some <code>a&lt;b</code> and <strong>bold</strong> <a href=\"http://e\">x</a>. more</p>"), "{h}");
        assert!(h.contains("<tr><th>a</th><th>b</th></tr>\n<tr><td>1</td><td>2</td></tr>"));
        assert!(h.contains("<li>one two</li>\n<li>three</li>"));
        assert!(h.contains("<pre><code>vs3d &lt;x&gt;\n</code></pre>"));
        assert!(h.contains("src=\"data:image/png;base64,AQID\""));
        assert!(h.contains("<a href=\"g.png\">missing</a>"));
        assert!(h.ends_with("</body></html>\n"));
    }
}
