//! `vs3d paper --quick`: the report's files exist and are filled from real runs (issue #11).

use assert_cmd::Command;
use std::path::Path;

/// Every PNG the report links, relative to its directory.
fn linked_images(md: &str) -> Vec<String> {
    md.lines()
        .filter_map(|l| {
            let l = l.trim();
            let rest = l.strip_prefix("![")?;
            let mid = rest.find("](")?;
            Some(rest[mid + 2..].strip_suffix(')')?.to_string())
        })
        .collect()
}

fn png_size(path: &Path) -> (u32, u32) {
    let img = image::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    (img.width(), img.height())
}

#[test]
fn quick_report_is_complete_and_filled() {
    let d = tempfile::tempdir().unwrap();
    let out = d.path().join("paper");
    let t0 = std::time::Instant::now();
    let o = Command::cargo_bin("vs3d")
        .unwrap()
        .args(["paper", "--quick", "--out", out.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "vs3d paper failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let wall = t0.elapsed().as_secs_f64();
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();

    // No placeholder, no NaN, no unfinished value anywhere.
    for bad in ["NaN", "nan ", "inf ", "TODO", "placeholder", "XXX", "{}"] {
        assert!(!md.contains(bad), "report.md contains {bad:?}");
    }
    // The table: header and at least the rows the issue asks for, each with a verdict and a
    // number in the vs3d column.
    let rows: Vec<&str> = md
        .lines()
        .skip_while(|l| !l.starts_with("| # | quantity | paper | vs3d | verdict"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .collect();
    assert!(rows.len() >= 15, "only {} table rows", rows.len());
    for r in &rows {
        let cells: Vec<&str> = r.split('|').map(str::trim).collect();
        assert!(cells.len() >= 7, "{r}");
        assert!(
            cells[4].chars().any(|c| c.is_ascii_digit()),
            "no number in the vs3d column: {r}"
        );
        assert!(
            [
                "**agrees**",
                "**agrees qualitatively**",
                "**differs**",
                "**paper inconsistent**"
            ]
            .contains(&cells[5]),
            "verdict: {r}"
        );
    }
    for q in [
        "initial linear speed",
        "initial angular speed",
        "interval of very small camera velocity",
        "number of matched features",
        "which starts show an inflection",
        "features leaving the image",
        "Prop. 3",
        "Eq. (29)",
        "Eq. (33)",
    ] {
        assert!(rows.iter().any(|r| r.contains(q)), "no row for {q}");
    }
    // Sections, commands, run time.
    for s in [
        "## Fig. 1",
        "## Fig. 3",
        "## Fig. 4",
        "## Fig. 6",
        "## Figs. 7–9",
        "## Proposition 3",
        "## Beyond the paper",
        "## Every command",
        "## Run time",
    ] {
        assert!(md.contains(s), "missing section {s}");
    }
    assert!(md.contains("vs3d simulate --geometry --axis 0,0,1 --angle 178"));
    assert!(md.contains("vs3d basin --trials"));
    let stated: f64 = md
        .split("**Run time of this report: ")
        .nth(1)
        .and_then(|r| r.split(" s**").next())
        .and_then(|x| x.parse().ok())
        .expect("run time stated");
    assert!(stated > 0.0 && stated <= wall + 1.0, "{stated} vs {wall}");

    // Every linked image exists, is a real PNG and is inlined in the HTML.
    let imgs = linked_images(&md);
    assert!(imgs.len() >= 15, "{} images", imgs.len());
    for i in &imgs {
        let (w, h) = png_size(&out.join(i));
        assert!(w >= 600 && h >= 400, "{i}: {w}×{h}");
    }
    assert_eq!(
        html.matches("src=\"data:image/png;base64,").count(),
        imgs.len()
    );
    assert!(html.contains("<table>") && html.ends_with("</body></html>\n"));
    assert!(!html.contains("src=\"fig"), "an image was not inlined");
}
