#![cfg(feature = "vision")]
//! The KLT-window depth validity rule (`DepthImage::window_ok`: no hole, a plane fitted in
//! inverse depth within half the edge rule, incidence ≤ `MAX_INCIDENCE_DEG`) on rendered and on
//! real data, against the depth-span rule it replaced (span ≤ 1 cm + 2 % z over the window).

mod common;

use common::*;
use nalgebra::{Matrix3, Vector3};
use vs3d::dataset::Sequence;
use vs3d::depth_image::{DepthImage, DEPTH_EDGE_ABS, DEPTH_EDGE_REL, MAX_INCIDENCE_DEG};
use vs3d::vision::{look_at, GreyImage, KeypointMatcher, MatcherConfig};

const R: i64 = 7; // the default 15 px KLT window

/// The replaced rule: every pixel valid and the depth span within 1 cm + 2 % z.
fn span_rule(d: &DepthImage, u: i64, v: i64) -> bool {
    let (w, h) = (d.width as i64, d.height as i64);
    if u - R < 0 || v - R < 0 || u + R >= w || v + R >= h {
        return false;
    }
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for y in v - R..=v + R {
        for x in u - R..=u + R {
            let z = d.data[(y * w + x) as usize] as f64;
            if !(z.is_finite() && z > 0.05) {
                return false;
            }
            lo = lo.min(z);
            hi = hi.max(z);
        }
    }
    hi - lo <= DEPTH_EDGE_ABS + DEPTH_EDGE_REL * lo
}

#[derive(Debug, PartialEq)]
enum Truth {
    /// All rays hit one plane; incidence angle (deg) at the centre.
    Face(f64),
    /// All valid, with a depth jump of more than 2 cm between neighbouring pixels.
    Edge,
    /// More than 10 % of the rays hit nothing.
    Hole,
    Other,
}

#[test]
fn rendered_grazing_view_slanted_faces_pass_edges_and_holes_do_not() {
    let v = table_top_reference();
    let k = v.k;
    // A low camera in front of the table: the floor and the box tops at ≈ 70° incidence, the
    // edges of the boxes over the floor, and the floor's far end against empty background.
    let world_from_cam = look_at(
        &Vector3::new(0.0, -0.55, 0.22),
        &Vector3::new(0.0, 0.15, 0.0),
        &Vector3::new(0.0, 0.0, 1.0),
    )
    .unwrap();
    let c_w = cam_from_world(&world_from_cam);
    let f = v.scene.render(&k, &c_w).unwrap();
    let depth = DepthImage::new(f.width, f.height, f.depth.clone()).unwrap();
    let (mut faces, mut edges, mut holes) = ((0, 0, 0), (0, 0), (0, 0));
    for vc in (R as u32 + 2..480 - R as u32 - 2).step_by(12) {
        for uc in (R as u32 + 2..640 - R as u32 - 2).step_by(12) {
            // Ground truth by ray casting over the window.
            let mut pts = Vec::new();
            let mut zs = vec![None; ((2 * R + 1) * (2 * R + 1)) as usize];
            let mut missing = 0;
            // Windows where the renderer and ray casting disagree (quad borders, back faces the
            // renderer culls) have no ground truth.
            let mut disagree = false;
            for (j, y) in (vc as i64 - R..=vc as i64 + R).enumerate() {
                for (i, x) in (uc as i64 - R..=uc as i64 + R).enumerate() {
                    match v.scene.ray_cast_depth(&k, &c_w, x as f64, y as f64) {
                        Some(z) => {
                            let r = depth.data[(y * 640 + x) as usize] as f64;
                            disagree |= (r - z).abs() > 1e-5;
                            pts.push(k.back_project(x as f64, y as f64, z).unwrap());
                            zs[j * (2 * R + 1) as usize + i] = Some(z);
                        }
                        None => missing += 1,
                    }
                }
            }
            let n = (2 * R + 1) as usize;
            let truth = if disagree {
                Truth::Other
            } else if missing as f64 > 0.1 * (n * n) as f64 {
                Truth::Hole
            } else if missing > 0 {
                Truth::Other
            } else {
                let jump = (0..n * n)
                    .flat_map(|i| {
                        let z = zs[i].unwrap();
                        let mut d = vec![];
                        if i % n + 1 < n {
                            d.push((zs[i + 1].unwrap() - z).abs());
                        }
                        if i + n < n * n {
                            d.push((zs[i + n].unwrap() - z).abs());
                        }
                        d
                    })
                    .fold(0.0, f64::max);
                // Plane through the points (smallest principal direction of the scatter).
                let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
                let cov: Matrix3<f64> = pts.iter().map(|p| (p - c) * (p - c).transpose()).sum();
                let e = cov.symmetric_eigen();
                let i = e.eigenvalues.imin();
                let normal = e.eigenvectors.column(i).into_owned();
                let off = pts
                    .iter()
                    .map(|p| (p - c).dot(&normal).abs())
                    .fold(0.0, f64::max);
                // (A face at grazing incidence can change depth by cm between pixels: an edge is
                // a jump where the window is not one plane.)
                if off < 2e-4 {
                    let ray = k
                        .back_project(uc as f64, vc as f64, 1.0)
                        .unwrap()
                        .normalize();
                    Truth::Face(ray.dot(&normal).abs().acos().to_degrees())
                } else if jump > 0.02 {
                    Truth::Edge
                } else {
                    Truth::Other
                }
            };
            let new = depth.window_ok(uc as f64, vc as f64, R as u32, &k);
            let old = span_rule(&depth, uc as i64, vc as i64);
            match truth {
                // Slanted faces the span rule could refuse, up to 2° short of the incidence
                // bound (the bound is checked on the fitted plane at the window's centre).
                Truth::Face(inc) if (60.0..MAX_INCIDENCE_DEG - 2.0).contains(&inc) => {
                    faces.0 += 1;
                    faces.1 += new as usize;
                    faces.2 += old as usize;
                }
                Truth::Edge => {
                    edges.0 += 1;
                    edges.1 += new as usize;
                }
                Truth::Hole => {
                    holes.0 += 1;
                    holes.1 += new as usize;
                }
                _ => {}
            }
        }
    }
    println!(
        "slanted faces (60°–68°): {} windows, plane rule accepts {}, span rule accepted {}; edges: {} windows, {} accepted; holes: {} windows, {} accepted",
        faces.0, faces.1, faces.2, edges.0, edges.1, holes.0, holes.1
    );
    assert!(
        faces.0 >= 50 && edges.0 >= 10 && holes.0 >= 10,
        "{faces:?} {edges:?} {holes:?}"
    );
    // Rendered faces can disagree with ray casting by a pixel on quad borders (see
    // bridge_render.rs): 98 % rather than all.
    assert!(faces.1 as f64 >= 0.98 * faces.0 as f64, "{faces:?}");
    assert!(
        faces.1 > faces.2,
        "the plane rule must accept more slanted faces: {faces:?}"
    );
    assert_eq!(edges.1, 0, "occlusion edges accepted: {edges:?}");
    assert_eq!(holes.1, 0, "holes accepted: {holes:?}");
}

#[test]
fn castel_matched_features_with_valid_depth() {
    let dir = std::path::Path::new("/usr/share/visp-images-data/ViSP-images/mbt-depth/castel");
    let seq = Sequence::open(dir, None).unwrap();
    let k = seq.colour;
    let first = seq.load(&seq.frames[0], "first").unwrap();
    let target_meta = seq
        .target
        .clone()
        .unwrap_or_else(|| seq.frames.last().unwrap().clone());
    let target = seq.load(&target_meta, "target").unwrap();
    let mut m = KeypointMatcher::new(&MatcherConfig::sift()).unwrap();
    m.build_reference(&GreyImage::packed(&target.grey, k.width, k.height).unwrap())
        .unwrap();
    let matches = m
        .match_image(&GreyImage::packed(&first.grey, k.width, k.height).unwrap())
        .unwrap();
    let (mut old, mut new) = (0, 0);
    for mm in &matches {
        old += (span_rule(
            &first.depth,
            mm.query_u.round() as i64,
            mm.query_v.round() as i64,
        ) && span_rule(
            &target.depth,
            mm.train_u.round() as i64,
            mm.train_v.round() as i64,
        )) as usize;
        new += (first.depth.window_ok(mm.query_u, mm.query_v, R as u32, &k)
            && target.depth.window_ok(mm.train_u, mm.train_v, R as u32, &k))
            as usize;
    }
    // Detection restricted to complete depth windows (what the front end does).
    let mut mm = KeypointMatcher::new(&MatcherConfig::sift()).unwrap();
    mm.build_reference_masked(
        &GreyImage::packed(&target.grey, k.width, k.height).unwrap(),
        Some(&target.depth.detection_mask(R as u32)),
    )
    .unwrap();
    let masked = mm
        .match_image_masked(
            &GreyImage::packed(&first.grey, k.width, k.height).unwrap(),
            Some(&first.depth.detection_mask(R as u32)),
        )
        .unwrap();
    let masked_ok = masked
        .iter()
        .filter(|m| {
            first.depth.window_ok(m.query_u, m.query_v, R as u32, &k)
                && target.depth.window_ok(m.train_u, m.train_v, R as u32, &k)
        })
        .count();
    println!(
        "castel: {} matches, valid window depth at both ends: span rule {old}, plane rule {new}; detecting where depth is complete: {} matches, {masked_ok} valid",
        matches.len(),
        masked.len()
    );
    // Half of castel's image has no depth (the SR300 sees only the castle and the table): an
    // unmasked detector spends its keypoints there. On the rest the two rules agree within a
    // crease or two (castel's windows are seldom steeper than 60°).
    assert!(new + 2 >= old, "plane rule {new}, span rule {old}");
    assert!(
        masked_ok >= 60,
        "only {masked_ok} of {} masked matches",
        masked.len()
    );
    // Real holes and occlusion edges: over a grid of windows of the first frame, every window
    // with a pixel without depth, or with a jump of more than 3 cm between neighbouring pixels
    // (the castle against the wall behind it), is refused.
    let d = &first.depth;
    let (w, h) = (d.width as i64, d.height as i64);
    let (mut holes, mut edges, mut accepted) = (0, 0, 0);
    for vc in (R + 1..h - R - 1).step_by(6) {
        for uc in (R + 1..w - R - 1).step_by(6) {
            let z = |x: i64, y: i64| d.data[(y * w + x) as usize] as f64;
            let mut hole = false;
            let mut jump = 0.0f64;
            for y in vc - R..=vc + R {
                for x in uc - R..=uc + R {
                    hole |= z(x, y).is_nan() || z(x, y) <= 0.05;
                    if x < uc + R {
                        jump = jump.max((z(x + 1, y) - z(x, y)).abs());
                    }
                    if y < vc + R {
                        jump = jump.max((z(x, y + 1) - z(x, y)).abs());
                    }
                }
            }
            let ok = d.window_ok(uc as f64, vc as f64, R as u32, &k);
            accepted += ok as usize;
            if hole {
                holes += 1;
                assert!(!ok, "window at ({uc}, {vc}) has a hole");
            } else if jump > 0.03 {
                edges += 1;
                assert!(
                    !ok,
                    "window at ({uc}, {vc}) straddles a {jump:.3} m depth jump"
                );
            }
        }
    }
    println!("castel frame 0: {holes} windows with holes, {edges} across depth jumps > 3 cm, all refused; {accepted} accepted");
    assert!(
        holes > 100 && edges >= 10 && accepted > 1000,
        "{holes} {edges} {accepted}"
    );
}
