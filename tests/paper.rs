//! `vs3d paper --quick`: the report's files exist and are filled from real runs (issue #11),
//! its verdicts follow their printed rules and every command it prints runs as printed
//! (issue #21). The report is generated once and shared by the tests.

use assert_cmd::Command;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

/// The quick report: its directory (kept for the whole test binary), report.md and the wall
/// time of `vs3d paper --quick`.
struct Quick {
    _dir: tempfile::TempDir,
    out: PathBuf,
    md: String,
    wall: f64,
}

fn quick() -> &'static Quick {
    static Q: OnceLock<Quick> = OnceLock::new();
    Q.get_or_init(|| {
        let d = tempfile::tempdir().unwrap();
        let out = d.path().join("paper");
        let t0 = std::time::Instant::now();
        let o = Command::cargo_bin("vs3d")
            .unwrap()
            .args(["paper", "--quick", "--out", out.to_str().unwrap()])
            .timeout(Duration::from_secs(300))
            .output()
            .unwrap();
        assert!(
            o.status.success(),
            "vs3d paper failed: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        let wall = t0.elapsed().as_secs_f64();
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        Quick {
            _dir: d,
            out,
            md,
            wall,
        }
    })
}

/// The table rows as cells: `[#, quantity, paper, vs3d, verdict, rule, evidence]`.
fn table(md: &str) -> Vec<Vec<String>> {
    md.lines()
        .skip_while(|l| !l.starts_with("| # | quantity | paper | vs3d | verdict | rule | evidence"))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(|r| {
            let c: Vec<String> = r.split('|').map(|x| x.trim().to_string()).collect();
            c[1..c.len() - 1].to_vec()
        })
        .collect()
}

/// Split a printed command line into words (the report quotes with '…' only, as
/// `text::shell_line` does).
fn words(line: &str) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    let mut in_q = false;
    let mut any = false;
    let mut chars = line.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\'' => {
                in_q = !in_q;
                any = true;
            }
            '\\' if !in_q && chars.peek() == Some(&'\'') => {
                cur.push('\'');
                chars.next();
            }
            c if c.is_whitespace() && !in_q => {
                if any || !cur.is_empty() {
                    out.push(std::mem::take(&mut cur));
                    any = false;
                }
            }
            c => cur.push(c),
        }
    }
    if any || !cur.is_empty() {
        out.push(cur);
    }
    out
}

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
    let q = quick();
    let (out, md, wall) = (&q.out, &q.md, q.wall);
    // The quick report stays under 90 s on the 2-core machine.
    assert!(wall < 90.0, "vs3d paper --quick took {wall:.1} s");
    let html = std::fs::read_to_string(out.join("report.html")).unwrap();

    // No placeholder, no NaN, no unfinished value anywhere.
    for bad in ["NaN", "nan ", "inf ", "TODO", "placeholder", "XXX", "{}"] {
        assert!(!md.contains(bad), "report.md contains {bad:?}");
    }
    // The table: header and at least the rows the issue asks for, each with a verdict and a
    // number in the vs3d column.
    let rows = table(md);
    assert!(rows.len() >= 42, "only {} table rows", rows.len());
    for r in &rows {
        assert_eq!(r.len(), 7, "{r:?}");
        assert!(
            r[3].chars().any(|c| c.is_ascii_digit()),
            "no number in the vs3d column: {r:?}"
        );
        assert!(
            [
                "**agrees**",
                "**agrees qualitatively**",
                "**differs**",
                "**paper inconsistent**",
                "**not computed in quick mode**"
            ]
            .contains(&r[4].as_str()),
            "verdict: {r:?}"
        );
        // Every verdict states the rule it follows from.
        assert!(r[5].len() > 20 && r[5] != "—", "no rule: {r:?}");
    }
    let rows: Vec<String> = rows.iter().map(|r| r.join(" | ")).collect();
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
        "## Beyond the paper — the interaction matrix and the gain",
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
    let imgs = linked_images(md);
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

/// The verdicts the runs decide, pinned (quick mode, seed 1): the rows the issue re-judged, the
/// new claim rows and the paper's slips. A change in a run or a rule that flips one fails here.
#[test]
fn quick_report_verdicts_are_pinned() {
    let q = quick();
    let rows = table(&q.md);
    let verdict = |quantity: &str| -> String {
        let r = rows
            .iter()
            .find(|r| r[1].starts_with(quantity))
            .unwrap_or_else(|| panic!("no row {quantity:?}"));
        r[4].trim_matches('*').to_string()
    };
    for (quantity, want) in [
        ("Fig. 3: initial linear speed", "differs"),
        ("Fig. 3: initial angular speed", "differs"),
        ("Fig. 3: interval of very small camera velocity", "differs"),
        ("Fig. 3: simulation from the experiment's e(0)", "agrees"),
        (
            "Fig. 3: the experiment (vision run) does not reach 0",
            "not computed in quick mode",
        ),
        ("Fig. 3/4: which starts show an inflection", "differs"),
        ("Fig. 4: 122° start", "agrees"),
        ("Fig. 4: θ0 = 180°", "agrees"),
        ("Fig. 6: the sufficient condition at 122°", "differs"),
        ("Fig. 7 (simulation)", "agrees"),
        ("Fig. 9: velocity spike", "differs"),
        ("Prop. 3", "agrees"),
        ("Eq. (28)", "agrees"),
        ("Eq. (29)", "paper inconsistent"),
        ("Eq. (27)", "paper inconsistent"),
        ("Eq. (30)", "paper inconsistent"),
        ("Eq. (33)", "paper inconsistent"),
        ("Eq. (13b)", "paper inconsistent"),
        ("Eq. (32) off an eigen-axis", "paper inconsistent"),
        ("Lemma 1, eq. (17)", "agrees"),
        ("Prop. 1:", "agrees"),
        ("Prop. 2, eq. (26)", "agrees"),
        ("Prop. 2, eq. (22)", "agrees"),
        ("Section III-A, (36)", "agrees"),
        ("Section III-A, (37)–(38)", "agrees"),
        ("Section III-A: the sufficient condition holds", "agrees"),
        (
            "Section III-A, (39)–(42): the image of the sphere",
            "agrees",
        ),
        (
            "Section III-A: the projected sphere contains the projected features",
            "agrees",
        ),
        (
            "Section III-A in the vision loop: the condition holds",
            "agrees",
        ),
        ("Section III-B: the γ′ search", "agrees"),
        ("Section III-B: straight image paths in phase 1", "agrees"),
        ("Section II-B: ker(L_e) = ker(L_eᵀ)", "paper inconsistent"),
        ("Fig. 2 caption vs the text", "paper inconsistent"),
        ("Beyond the paper: a smooth FoV guard", "agrees"),
        ("Beyond the paper: jerk of the twist", "agrees"),
        ("Beyond the paper: ‖ω(0)‖ at 178° about r̂_c", "agrees"),
        (
            "Beyond the paper: time to ‖e‖ ≤ 1 % per interaction",
            "agrees",
        ),
        (
            "Beyond the paper: the basin Monte-Carlo per interaction",
            "agrees",
        ),
        // The adaptive gain reads the slow start near π as convergence (row text).
        ("Beyond the paper: adaptive gain", "differs"),
        (
            "Beyond the paper: sampled-data stability of the adaptive gain",
            "agrees",
        ),
    ] {
        assert_eq!(verdict(quantity), want, "row {quantity:?}");
    }
    let row = |quantity: &str| -> String {
        rows.iter()
            .find(|r| r[1].starts_with(quantity))
            .map(|r| r.join(" | "))
            .unwrap()
    };
    // Exact numbers the verdicts read.
    let r = row("Fig. 3: initial linear speed");
    assert!(
        r.contains("2.66 cm/s geometric") && r.contains("max ‖v‖ is 4.13 cm/s"),
        "{r}"
    );
    let r = row("Fig. 3: initial angular speed");
    assert!(
        r.contains("1.64 °/s with r = z") && r.contains("0.400 °/s with r = r̂_c"),
        "{r}"
    );
    let r = row("Fig. 3/4: which starts show an inflection");
    assert!(
        r.contains("160°: 3.97, 10.27 s") && r.contains("122°: none"),
        "{r}"
    );
    let r = row("Section II-B");
    assert!(
        r.contains("dim ker L_e = 0") && r.contains("dim ker L_eᵀ = 105"),
        "{r}"
    );
    let r = row("Fig. 9: velocity spike");
    assert!(r.contains("‖Δω‖ 14.97 °/s at t = 7.43 s"), "{r}");
    let r = row("Beyond the paper: a smooth FoV guard");
    assert!(r.contains("features in view: 6 of 6"), "{r}");
    assert!(r.contains("‖Δω‖ 14.97 →"), "{r}");
    // Ranges where the value is a measurement of a run.
    let r = row("Prop. 1:");
    assert!(num_after(&r, "ŝ_c:") < 1e-9, "{r}");
    let r = row("Section III-A, (36)");
    assert!(num_after(&r, "perturbed 180° runs:") < 1e-9, "{r}");
    let r = row("Prop. 2, eq. (26)");
    let t_bar = num_after(&r, "t̄ =");
    assert!((5.0..45.0).contains(&t_bar), "{r}");
    // Section III: the new checks (#21), their numbers.
    let r = row("Section III-A, (39)–(42)");
    for key in ["points: centre", "(of a), a_e", ", b_e", "radial within"] {
        assert!(num_after(&r, key) < 1e-9, "{key}: {r}");
    }
    assert!(r.contains("0 of the fits failed"), "{r}");
    let r = row("Section III-A: the projected sphere contains");
    assert!(
        r.contains("0 outside the sphere's exact image, 0 outside (42), 0 features outside the sphere in 3D"),
        "{r}"
    );
    assert_eq!(r.matches(" 0 of ").count(), 3, "{r}");
    let r = row("Section III-A in the vision loop");
    assert!(
        r.contains("features that left the image 0")
            && num_after(&r, "initial ellipse margin") > 0.0,
        "{r}"
    );
    let r = row("Section III-B: the γ′ search");
    assert!(
        r.contains("γ′ = 0.949 (the run's 0.949)")
            && r.contains("only one in 0")
            && r.contains("waypoints not inside V: 0"),
        "{r}"
    );
    let r = row("Section III-B: straight image paths");
    assert!(num_after(&r, "paths):") < 1e-9, "{r}");
    // The English of the generated text.
    for bad in [
        "feature(s)",
        "at not within",
        "at never",
        "converges at not",
    ] {
        assert!(!q.md.contains(bad), "report.md contains {bad:?}");
    }
}

/// Every `vs3d …` command the quick report prints runs as printed, from the repository root
/// (the printed paths of bundled files are relative to it), each within 180 s. Only the output
/// paths are substituted: `REPORT/runs/` becomes a fresh directory's `runs/` in every
/// argument, so the commands that read an earlier run's outputs (the Fig. 3 simulation from
/// the vision run's `target_points.json`/`initial_points.json`) read the ones this test's
/// run of that command wrote. Each exits as the report's own run did (0, or 3 for the runs
/// that stop early, per the report's `summary.json`), and ends at the same ‖e‖.
#[test]
fn every_printed_command_runs_as_printed() {
    let q = quick();
    let block =
        q.md.split("## Every command")
            .nth(1)
            .and_then(|r| r.split("```sh\n").nth(1))
            .and_then(|r| r.split("```").next())
            .expect("the Every command block");
    let lines: Vec<&str> = block.lines().filter(|l| l.starts_with("vs3d ")).collect();
    assert!(lines.len() >= 30, "{} commands", lines.len());
    let fresh = tempfile::tempdir().unwrap();
    let from = format!("{}/runs/", q.out.display());
    let to = format!("{}/runs/", fresh.path().display());
    let root = env!("CARGO_MANIFEST_DIR");
    let mut ran = 0;
    for line in lines {
        let w = words(line);
        assert_eq!(w[0], "vs3d", "{line}");
        let args: Vec<String> = w[1..].iter().map(|a| a.replace(&from, &to)).collect();
        let o = Command::cargo_bin("vs3d")
            .unwrap()
            .current_dir(root)
            .args(&args)
            .timeout(Duration::from_secs(180))
            .output()
            .unwrap();
        let code = o.status.code();
        // The report's own run of this command, if it has an --out.
        let out_arg = w
            .iter()
            .position(|a| a == "--out")
            .map(|i| PathBuf::from(&w[i + 1]));
        match out_arg {
            Some(dir) => {
                let mine: serde_json::Value = serde_json::from_str(
                    &std::fs::read_to_string(dir.join("summary.json")).unwrap(),
                )
                .unwrap();
                let want = if mine["completed"].as_bool() == Some(true) {
                    0
                } else {
                    3
                };
                assert_eq!(
                    code,
                    Some(want),
                    "{line}\nstderr: {}",
                    String::from_utf8_lossy(&o.stderr)
                );
                let new_dir = PathBuf::from(dir.display().to_string().replace(&from, &to));
                let theirs: serde_json::Value = serde_json::from_str(
                    &std::fs::read_to_string(new_dir.join("summary.json"))
                        .unwrap_or_else(|e| panic!("{line}: no summary.json ({e})")),
                )
                .unwrap();
                let (a, b) = (
                    mine["final_error_norm"].as_f64().unwrap(),
                    theirs["final_error_norm"].as_f64().unwrap(),
                );
                assert!(
                    (a - b).abs() <= 1e-9 * a.abs().max(1e-12),
                    "{line}: ‖e‖ ends at {b}, the report's run at {a}"
                );
            }
            None => assert_eq!(
                code,
                Some(0),
                "{line}\nstderr: {}",
                String::from_utf8_lossy(&o.stderr)
            ),
        }
        ran += 1;
    }
    assert!(ran >= 30);
}

/// The number right after `key` in `r` (a decimal or 1.2e-3 form).
fn num_after(r: &str, key: &str) -> f64 {
    let i = r.find(key).unwrap_or_else(|| panic!("{key:?} not in {r}")) + key.len();
    r[i..]
        .trim_start()
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == 'e' || c == '-'))
        .next()
        .unwrap()
        .parse()
        .unwrap_or_else(|_| panic!("no number after {key:?} in {r}"))
}

/// The values behind the verdicts (quick mode, seed 1): exact where the computation is exact
/// and deterministic (the equation checks, the Prop. 3 counts with the seed, the geometric runs'
/// counts), ranges where a run measures them (the vision runs: SIFT/KLT differ across builds).
#[test]
fn quick_report_values_are_pinned() {
    let q = quick();
    let rows = table(&q.md);
    let row = |quantity: &str| -> String {
        rows.iter()
            .find(|r| r[1].starts_with(quantity))
            .map(|r| r[3].clone())
            .unwrap_or_else(|| panic!("no row {quantity:?}"))
    };
    // The equations as printed against the exact law: closed forms, exact to round-off.
    let r = row("Eq. (28)");
    assert!(
        num_after(&r, "law (9):") < 1e-12 && num_after(&r, "(r = z),") < 1e-12,
        "{r}"
    );
    let r = row("Eq. (29)");
    assert!(r.contains("0.555 at the Fig. 3 start"), "{r}");
    assert!(num_after(&r, "start;") < 1e-12, "{r}");
    let r = row("Eq. (27)");
    assert!(r.contains("0.432 at the Fig. 3 start"), "{r}");
    assert!(num_after(&r, "start;") < 1e-12, "{r}");
    let r = row("Eq. (30)");
    assert!(r.contains("= 1.413;") && r.contains("S(r̂): 8.6e-4"), "{r}");
    let r = row("Eq. (33)");
    assert!(
        r.contains("r̂_c: 2.000;") && r.contains("(32)): 2.0e-4"),
        "{r}"
    );
    let r = row("Eq. (13b)");
    for key in ["ŝ_c =", "e-"] {
        assert!(r.contains(key), "{r}");
    }
    let twists: Vec<f64> = r
        .split("ŝ_c = ")
        .nth(1)
        .unwrap()
        .split(", ")
        .map(|x| x.parse().unwrap())
        .collect();
    assert!(
        twists.len() == 3 && twists.iter().all(|x| *x < 1e-12),
        "{r}"
    );
    // Eq. (32) at the r = z start: with the first-order R it predicts the law's 1.64 °/s.
    let r = row("Eq. (32) off an eigen-axis");
    assert!(r.contains("the law 1.643 °/s"), "{r}");
    assert!(
        num_after(&r, "row") > 1.6 && num_after(&r, "row") < 1.7,
        "{r}"
    );
    assert!(num_after(&r, "(30)") < 0.5, "{r}");
    // (37)–(38): the centroid's distance from its segment in the sampled loop.
    let r = row("Section III-A, (37)–(38)");
    for run in ["178°", "122°", "160°"] {
        let d = num_after(&r, &format!("{run} "));
        assert!(d > 0.0 && d < 1e-3, "{run}: {r}");
    }
    assert!(num_after(&r, "(γ decreasing):") <= 1e-9, "{r}");
    // Proposition 3 with seed 1: every one of the 2000 starts converges; the times are a
    // measurement of the sampled loop (ranges).
    let r = row("Prop. 3");
    assert!(r.starts_with("2000 / 2000 converged (100.00 %)"), "{r}");
    assert!((3.5..6.0).contains(&num_after(&r, "median")), "{r}");
    assert!((4.0..8.0).contains(&num_after(&r, "p95")), "{r}");
    assert!((5.0..20.0).contains(&num_after(&r, "max")), "{r}");
    // Geometric runs: counts exact, times in ranges.
    let r = row("Fig. 7 (simulation)");
    assert!(
        r.starts_with("1 of 6 leave") && r.contains("with the FoV guard: 0 of 6"),
        "{r}"
    );
    assert!((2.0..4.0).contains(&num_after(&r, "first at")), "{r}");
    let r = row("Fig. 4: 122° start");
    assert!(r.starts_with("inflections: none;"), "{r}");
    assert!((20.0..30.0).contains(&num_after(&r, "1 % at")), "{r}");
    let r = row("Fig. 4: θ0 = 180°");
    assert!(r.contains("ends at ‖e‖ = 1.0125 m"), "{r}");
    assert!(num_after(&r, "max‖ω‖ =") < 1e-9, "{r}");
    assert!((5.0..60.0).contains(&num_after(&r, "from")), "{r}");
    let r = row("Prop. 2, eq. (22)");
    assert!(r.contains("e^(−λt)‖e_I(0)‖) − 1∣ = 0.039;"), "{r}");
    assert!(num_after(&r, "(1 − λ dt)^k:") < 1e-6, "{r}");
    assert!(num_after(&r, "‖ê‖∣/‖ê‖ =") < 1e-12, "{r}");
    let r = row("Lemma 1");
    for run in ["178°", "170°", "160°", "180° (r = z)", "122°"] {
        assert!(num_after(&r, &format!("{run} ")) <= 1e-3, "{run}: {r}");
    }
    let r = row("Fig. 6: the sufficient condition at 122°");
    assert!(
        r.starts_with(
            "condition (initial and target ellipses inside V): false geometric, false vision"
        ),
        "{r}"
    );
    let r = row("Section III-A: the sufficient condition holds");
    assert!(
        r.contains("initial margin 60.8 px, target 41.3 px") && r.contains("37 of 37"),
        "{r}"
    );
    let r = row("Fig. 9 right");
    assert!(r.contains("γ′ = 0.949"), "{r}");
    assert!((6.0..9.0).contains(&num_after(&r, "until")), "{r}");
    // Beyond the paper: the interaction matrix and the gain (geometric and basin runs).
    let r = row("Beyond the paper: ‖ω(0)‖ at 178° about r̂_c");
    assert!(
        r.contains("current 0.400 °/s (predicted 0.400 °/s); desired 0.400 °/s (predicted 0.400 °/s); mean 90.000 °/s (predicted 1312.989 °/s, saturated"),
        "{r}"
    );
    let r = row("Beyond the paper: time to ‖e‖ ≤ 1 % per interaction");
    let (c, m) = (num_after(&r, "(r = z): current"), num_after(&r, "mean"));
    assert!(
        m < c && (35.0..50.0).contains(&c) && (15.0..30.0).contains(&m),
        "{r}"
    );
    let r = row("Beyond the paper: the basin Monte-Carlo per interaction");
    for i in ["current", "desired", "mean"] {
        assert!(r.contains(&format!("{i}: 2000 / 2000 converged")), "{r}");
    }
    let r = row("Beyond the paper: adaptive gain");
    let (at178, at122) = r.split_once("; 122°:").unwrap();
    for part in [at178, at122] {
        assert!(num_after(part, "(initial twists within") < 1e-5, "{r}");
    }
    // 178°: slower than the constant gain with the same start; 122°: faster.
    let t = |p: &str| (num_after(p, "time to 1 %"), num_after(p, "adaptive vs"));
    let ((a1, c1), (a2, c2)) = (t(at178), t(at122));
    assert!(a1 > c1 && a2 < c2, "{r}");
    assert!((9.0..14.0).contains(&a1) && (4.0..7.0).contains(&c1), "{r}");
    let r = row("Beyond the paper: sampled-data stability of the adaptive gain");
    for x in ["0.5", "1.5", "1.9"] {
        assert!(num_after(&r, &format!("λ₀·dt = {x}:")) < 1e-2, "{r}");
    }
    for x in ["2.1", "2.5"] {
        assert!(num_after(&r, &format!("λ₀·dt = {x}:")) > 1e-2, "{r}");
    }
    let r = row("Beyond the paper: jerk of the twist");
    let j: Vec<f64> = r.split([' ', ',']).filter_map(|w| w.parse().ok()).collect();
    // Largest v, ω, then RMS v, ω: each pair (switch, blended) reduced at least 5×.
    assert_eq!(j.len(), 8, "{r}");
    for k in [0, 2, 4, 6] {
        assert!(j[k] >= 5.0 * j[k + 1], "{r}");
    }
    // Vision runs: ranges.
    let r = row("Fig. 2: number of matched features");
    assert!(
        num_after(&r, "vision:") >= 100.0 && num_after(&r, "matches,") >= 100.0,
        "{r}"
    );
    let r = row("Fig. 3: simulation from the experiment's e(0)");
    let x = num_after(&r, "mm =");
    assert!((0.5..2.0).contains(&x), "{r}");
    let r = row("Fig. 3: initial linear speed");
    assert!((2.0..5.0).contains(&num_after(&r, "vision")), "{r}");
    let r = row("Fig. 3: initial angular speed");
    assert!((0.5..3.0).contains(&num_after(&r, "vision")), "{r}");
}

#[test]
fn printed_command_lines_split_into_words() {
    assert_eq!(
        words("vs3d simulate --axis=0,0,1 --out 'a b' --x 'it'\\''s'"),
        [
            "vs3d",
            "simulate",
            "--axis=0,0,1",
            "--out",
            "a b",
            "--x",
            "it's"
        ]
    );
}
