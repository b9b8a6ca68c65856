//! The report's table and Markdown helpers: rows with verdicts, number formatting that never
//! prints NaN, the command lines (the whole report is assembled in `ctx.rs`).

use vs3d::analysis::paper::Verdict;

/// One line of the paper-vs-vs3d table.
#[derive(Debug, Clone)]
pub struct Row {
    pub quantity: String,
    pub paper: String,
    pub ours: String,
    pub verdict: Verdict,
    /// The numeric rule the verdict was decided by.
    pub rule: String,
    pub evidence: String,
}

pub fn row(quantity: &str, paper: &str, ours: String, verdict: Verdict, evidence: String) -> Row {
    Row {
        quantity: quantity.into(),
        paper: paper.into(),
        ours,
        verdict,
        rule: String::new(),
        evidence,
    }
}

impl Row {
    /// The rule the verdict follows from (printed in its own column).
    pub fn rule(mut self, rule: impl Into<String>) -> Row {
        self.rule = rule.into();
        self
    }
}

/// `1 feature`, `2 features`, `0 features`.
pub fn count(n: usize, one: &str, many: &str) -> String {
    if n == 1 {
        format!("1 {one}")
    } else {
        format!("{n} {many}")
    }
}

/// "converges (‖e‖ ≤ 1 % of ‖e(0)‖) at 51.4 s" or "does not converge within 60 s".
pub fn converges(t: Option<f64>, horizon_s: f64) -> String {
    match t {
        Some(v) if v.is_finite() => format!("converges (‖e‖ ≤ 1 % of ‖e(0)‖) at {v:.1} s"),
        _ => format!("does not converge within {} s", num(horizon_s, 0)),
    }
}

/// "‖e‖ ≤ 1 % at 25.6 s" or "‖e‖ > 1 % for the whole 60 s".
pub fn one_percent_at(t: Option<f64>, horizon_s: f64) -> String {
    match t {
        Some(v) if v.is_finite() => format!("‖e‖ ≤ 1 % at {v:.1} s"),
        _ => format!("‖e‖ > 1 % for the whole {} s", num(horizon_s, 0)),
    }
}

/// A number with `d` decimals, or "—" (never "NaN").
pub fn num(x: f64, d: usize) -> String {
    if x.is_finite() {
        format!("{x:.d$}")
    } else {
        "—".into()
    }
}

pub fn opt(x: Option<f64>, d: usize, unit: &str) -> String {
    match x {
        Some(v) if v.is_finite() => format!("{v:.d$}{unit}"),
        _ => "never".into(),
    }
}

/// Times as `[a, b, …] s`, or "none".
pub fn times(ts: &[f64]) -> String {
    if ts.is_empty() {
        "none".into()
    } else {
        format!(
            "{} s",
            ts.iter()
                .map(|t| format!("{t:.2}"))
                .collect::<Vec<_>>()
                .join(", ")
        )
    }
}

/// A command line as one would type it (arguments with spaces or shell characters quoted).
pub fn shell_line(argv: &[String]) -> String {
    argv.iter()
        .enumerate()
        .map(|(i, a)| {
            if i == 0
                || a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_=.,/:+".contains(c))
            {
                a.clone()
            } else {
                format!("'{}'", a.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

pub fn cell(s: &str) -> String {
    s.replace('|', "∣").replace('\n', " ")
}

/// The table as Markdown.
pub fn table(rows: &[Row]) -> String {
    let mut t = String::from(
        "| # | quantity | paper | vs3d | verdict | rule | evidence |\n|---|---|---|---|---|---|---|\n",
    );
    for (i, r) in rows.iter().enumerate() {
        t.push_str(&format!(
            "| {} | {} | {} | {} | **{}** | {} | {} |\n",
            i + 1,
            cell(&r.quantity),
            cell(&r.paper),
            cell(&r.ours),
            r.verdict.label(),
            cell(if r.rule.is_empty() { "—" } else { &r.rule }),
            cell(&r.evidence)
        ));
    }
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_never_print_nan() {
        assert_eq!(num(f64::NAN, 2), "—");
        assert_eq!(num(1.23456, 2), "1.23");
        assert_eq!(opt(None, 1, " s"), "never");
        assert_eq!(opt(Some(2.0), 1, " s"), "2.0 s");
        assert_eq!(times(&[]), "none");
        assert_eq!(times(&[1.0, 2.345]), "1.00, 2.35 s");
    }

    #[test]
    fn shell_lines_quote_what_needs_it() {
        let a: Vec<String> = ["vs3d simulate", "--translation=0,0,-0.12", "--out", "a b"]
            .iter()
            .map(|s| s.to_string())
            .collect();
        assert_eq!(
            shell_line(&a),
            "vs3d simulate --translation=0,0,-0.12 --out 'a b'"
        );
    }

    #[test]
    fn table_escapes_pipes() {
        let t = table(&[row("a|b", "1", "2".into(), Verdict::Agrees, "e".into()).rule("x < 1")]);
        assert!(
            t.contains("| 1 | a∣b | 1 | 2 | **agrees** | x < 1 | e |"),
            "{t}"
        );
        let t = table(&[row("q", "1", "2".into(), Verdict::NotComputed, "e".into())]);
        assert!(
            t.contains("| 1 | q | 1 | 2 | **not computed in quick mode** | — | e |"),
            "{t}"
        );
    }

    #[test]
    fn phrases_read_as_english() {
        assert_eq!(count(1, "feature", "features"), "1 feature");
        assert_eq!(count(0, "feature", "features"), "0 features");
        assert_eq!(count(13, "feature", "features"), "13 features");
        assert_eq!(
            converges(Some(51.43), 60.0),
            "converges (‖e‖ ≤ 1 % of ‖e(0)‖) at 51.4 s"
        );
        assert_eq!(converges(None, 60.0), "does not converge within 60 s");
        assert_eq!(
            converges(Some(f64::NAN), 60.0),
            "does not converge within 60 s"
        );
        assert_eq!(one_percent_at(Some(25.6), 60.0), "‖e‖ ≤ 1 % at 25.6 s");
        assert_eq!(one_percent_at(None, 60.0), "‖e‖ > 1 % for the whole 60 s");
        // No builder produces the old broken forms.
        for s in [
            converges(None, 60.0),
            one_percent_at(None, 60.0),
            count(1, "feature", "features"),
        ] {
            assert!(
                !s.contains("at not") && !s.contains("(s)") && !s.contains("never"),
                "{s}"
            );
        }
    }
}
