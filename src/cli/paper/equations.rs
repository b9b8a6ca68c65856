//! Eqs. (13), (27)–(33) of Section II as printed, evaluated literally against the exact law.

use super::common::{angle_deg, target37};
use super::text::{num, row};
use super::Ctx;
use nalgebra::Vector3;
use vs3d::analysis::equilibria;
use vs3d::analysis::paper::{omega_eq32, section_ii_c, Verdict};

pub(super) fn equations(ctx: &mut Ctx) -> anyhow::Result<()> {
    let t = target37()?;
    let eqs = equilibria(&t)?;
    let rc = Vector3::from(eqs[2].axis);
    let p = Vector3::new(0.0, 0.0, -0.12);
    let th = 178f64.to_radians();
    let at_z = section_ii_c(&t, &Vector3::z(), th, &p, 0.2)?;
    let at_c = section_ii_c(&t, &rc, th, &p, 0.2)?;
    let c = vs3d::geometry::centroid(&t);
    let centred: Vec<_> = t.iter().map(|s| s - c).collect();
    let cen = section_ii_c(&centred, &Vector3::z(), th, &p, 0.2)?;
    let e = |x: f64| format!("{x:.1e}");
    ctx.rows.push(row(
        "Eq. (28): ω in closed form",
        "ω = −λ R G⁻¹ Σ S(q*_i)(I − Rᵀ) q*_i",
        format!(
            "relative error vs the law (9): {} (r = z), {} (r = r̂_c)",
            e(at_z.eq28.rel_error),
            e(at_c.eq28.rel_error)
        ),
        if at_z.eq28.rel_error < 1e-9 && at_c.eq28.rel_error < 1e-9 {
            Verdict::Agrees
        } else {
            Verdict::Differs
        },
        "exact under the rigid constraint (11), with G = Σ S²(q*_i) as printed".into(),
    ).rule("agrees iff the printed form is within 1e-9 (relative) of the law at both starts; else differs"));
    // A printed form is inconsistent when it is off at the paper's start and a stated
    // correction is exact.
    let judge = |printed: f64, corrected: f64, off: f64, exact: f64| {
        if printed <= exact {
            Verdict::Agrees
        } else if printed > off && corrected <= exact {
            Verdict::PaperInconsistent
        } else {
            Verdict::Differs
        }
    };
    ctx.rows.push(row(
        "Eq. (29): linear velocity",
        "v = λ p + S(p) ω",
        format!("relative error vs the law: {} at the Fig. 3 start; {} for the same target centred (s*_Σ = 0)", num(at_z.eq29.rel_error, 3), e(cen.eq29.rel_error)),
        judge(at_z.eq29.rel_error, cen.eq29.rel_error, 1e-3, 1e-9),
        format!("exactly v = λ(p + (R − I) s*_Σ) + s_Σ × ω: (29) drops the s*_Σ terms, wrong unless s*_Σ = 0 (here ‖s*_Σ‖ = {} m)", num(c.norm(), 3)),
    ).rule("paper inconsistent iff the printed form is > 1e-3 off the law at the Fig. 3 start while exact (< 1e-9) for the centred target; agrees iff < 1e-9 at the start"));
    ctx.rows.push(row(
        "Eq. (27): the pseudo-inverse L_e⁺ in closed form",
        "blocks [−I/n + S(p) R G⁻¹ S(q*_i) Rᵀ ; R G⁻¹ S(q*_i) Rᵀ]",
        format!("relative (Frobenius) error vs (LᵀL)⁻¹Lᵀ: {} at the Fig. 3 start; {} centred", num(at_z.eq27.rel_error, 3), e(cen.eq27.rel_error)),
        judge(at_z.eq27.rel_error, cen.eq27.rel_error, 1e-3, 1e-9),
        "the top blocks hold only for s*_Σ = 0 (the origin of (29)'s error); the bottom blocks give (28) exactly".into(),
    ).rule("as (29): > 1e-3 off (LᵀL)⁻¹Lᵀ at the Fig. 3 start, < 1e-9 for the centred target ⇒ paper inconsistent"));
    ctx.rows.push(row(
        "Eq. (30): R near θ = π",
        "R̃ = (π − θ) S(r̂) + r̂ r̂ᵀ",
        format!("‖R(r̂, 178°) − R̃‖_F = {}; with 2 r̂ r̂ᵀ − I + (π − θ) S(r̂): {}", num(at_c.eq30_abs_error, 3), e(at_c.first_order_abs_error)),
        judge(at_c.eq30_abs_error, at_c.first_order_abs_error, 0.1, 1e-2),
        "at θ = π, R̃ = r̂ r̂ᵀ is a projector, not a rotation (R(r̂, π) = 2 r̂ r̂ᵀ − I); Euler–Rodrigues gives R ≈ 2 r̂ r̂ᵀ − I + (π − θ) S(r̂)".into(),
    ).rule("a first-order form at 2° from π must be within 1e-2 (Frobenius; (π − θ)²/2 ≈ 6e-4): paper inconsistent iff (30) is > 0.1 off and the corrected form within 1e-2"));
    ctx.rows.push(row(
        "Eq. (33): ω near θ = π on an eigen-axis",
        "ω = λ δθ r̂ with θ = π + δθ",
        format!("relative error of (33) vs the law at 178° about r̂_c: {}; of λ(π − θ) r̂ (the first term of (32)): {}", num(at_c.eq33.rel_error, 3), e(at_c.eq33_sign_of_32.rel_error)),
        judge(at_c.eq33.rel_error, at_c.eq33_sign_of_32.rel_error, 1.0, 1e-2),
        "magnitude right (|ω| = λ|δθ|, the slow start), sign wrong: (32) gives λ(π − θ) r̂ = −λ δθ r̂, and the law agrees with (32); exactly ω = λ sin θ r̂ on an eigen-axis".into(),
    ).rule("first order in δθ = −2°: paper inconsistent iff (33) is > 100 % off the law while −(33) is within 1e-2; agrees iff (33) within 1e-2"));
    // Eq. (32) off an eigen-axis: the paper's start r = z.
    let w_law = vs3d::control::law(
        &t.iter()
            .map(|s| nalgebra::Rotation3::from_axis_angle(&Vector3::z_axis(), th) * s + p)
            .collect::<Vec<_>>(),
        &t,
        0.2,
    )?
    .w
    .norm();
    let w32 = omega_eq32(&t, &Vector3::z(), th, 0.2, false)
        .map(|w| w.norm())
        .unwrap_or(f64::NAN);
    let w32c = omega_eq32(&t, &Vector3::z(), th, 0.2, true)
        .map(|w| w.norm())
        .unwrap_or(f64::NAN);
    let w32_first = 0.2 * (std::f64::consts::PI - th);
    let off32 = (w32 - w_law).abs() / w_law;
    let off32c = (w32c - w_law).abs() / w_law;
    ctx.rows.push(row(
        "Eq. (32) off an eigen-axis: ‖ω(0)‖ of the r = z start",
        "ω = λ(π − θ) r̂ + 2λ R̃ G⁻¹ Sᵀ(r̂) M̂ r̂; the second term vanishes only on an eigen-axis",
        format!("at 178° about r = z: the law {} °/s; (32) with R̃ of (30) {} °/s ({} % off); with the first-order R of the (30) row {} °/s ({} % off); its first term alone {} °/s", num(w_law.to_degrees(), 3), num(w32.to_degrees(), 3), num(100.0 * off32, 1), num(w32c.to_degrees(), 3), num(100.0 * off32c, 1), num(w32_first.to_degrees(), 3)),
        if off32 <= 0.1 { Verdict::Agrees } else if off32c <= 0.1 { Verdict::PaperInconsistent } else { Verdict::Differs },
        format!("off an eigen-axis the second term does not shrink with π − θ: it is what makes the paper's own r = z start rotate faster than the λ(π − θ) = {} °/s of (33) (z is {}° from r̂_c here)", num(w32_first.to_degrees(), 3), num(angle_deg(&Vector3::z(), &rc), 1)),
    ).rule("agrees iff ‖ω‖ of (32) as printed is within 10 % of the law's at the Fig. 3 start; paper inconsistent iff only (32) with the first-order R (the corrected (30)) is; else differs"));
    let eq_twist = eqs
        .iter()
        .map(|q| vs3d::control::law(&q.features, &t, 0.2).map(|tw| tw.v.norm() + tw.w.norm()))
        .collect::<Result<Vec<_>, _>>()?;
    ctx.rows.push(row(
        "Eq. (13b): translation of the undesired equilibria",
        "p̂ = (I₃ − R̂) s*",
        format!("with s*_Σ in place of s*: ‖v‖ + ‖ω‖ at ŝ_a, ŝ_b, ŝ_c = {}", eq_twist.iter().map(|x| format!("{x:.1e}")).collect::<Vec<_>>().join(", ")),
        if eq_twist.iter().all(|x| *x < 1e-12) { Verdict::PaperInconsistent } else { Verdict::Differs },
        "s* ∈ ℝ³ⁿ cannot multiply a 3×3 matrix; the equilibria are rotations by π about the target centroid, p̂ = (I₃ − R̂) s*_Σ (notation slip; vs3d's equilibria are exact zeros of the law)".into(),
    ).rule("dimensional: (I₃ − R̂) s* is undefined for s* ∈ ℝ³ⁿ; paper inconsistent iff the corrected p̂ = (I₃ − R̂) s*_Σ gives a zero twist (‖v‖ + ‖ω‖ < 1e-12) at all three"));
    ctx.push("## Eqs. (13), (27)–(33) against the exact law\n");
    ctx.push(&format!(
        "vs3d implements the law (9) in an exact closed form (`src/control/law.rs`: ω = λ G*⁻¹ Σ q_i × e_i, v = λ ē + s_Σ × ω), tested against an SVD pseudo-inverse. The printed equations were evaluated literally (`src/analysis/paper.rs`) on the 37-feature target (‖s*_Σ‖ = {} m) at the Fig. 3 start and at the same angle about r̂_c; rows above. Summary: (28) is exact; (27) and (29) hold only for a target centred on the camera (s*_Σ = 0), which no camera sees; (30) is not a first-order expansion of R at π; (33) has the right magnitude and the wrong sign; (13b) writes s* for s*_Σ. The conclusion the paper draws from them, a slow rotation near θ = π at |ω| ≈ λ|δθ|, does hold (the rows on ‖ω(0)‖ and eq. (33)).\n",
        num(c.norm(), 3)
    ));
    Ok(())
}
