//! The one geometric clipper of the report drawings: an axis-aligned rectangle with
//! Liang–Barsky segment clipping, polyline splitting and Sutherland–Hodgman polygon
//! clipping.
//!
//! Used by the plots ([`super::plots`], the image-plane view, where plotters neither clips to
//! the plotting area nor copes with pixel coordinates near the `i32` range) and by the
//! key-frame overlays (`report::frames`, the image grown by a margin, so that OpenCV's
//! fixed-point drawing never sees huge coordinates). Not behind the `vision` feature.

/// Axis-aligned rectangle `[x0, x1] × [y0, y1]` (x0 ≤ x1, y0 ≤ y1).
#[derive(Debug, Clone, Copy)]
pub(crate) struct Rect {
    pub(crate) x0: f64,
    pub(crate) x1: f64,
    pub(crate) y0: f64,
    pub(crate) y1: f64,
}

impl Rect {
    pub(crate) fn contains(&self, p: (f64, f64)) -> bool {
        p.0 >= self.x0 && p.0 <= self.x1 && p.1 >= self.y0 && p.1 <= self.y1
    }

    /// Liang–Barsky: the part of segment `a–b` inside the rectangle. The end points are
    /// expected to be finite (callers filter non-finite input first).
    pub(crate) fn clip_segment(
        &self,
        a: (f64, f64),
        b: (f64, f64),
    ) -> Option<((f64, f64), (f64, f64))> {
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let mut t0: f64 = 0.0;
        let mut t1: f64 = 1.0;
        for (p, q) in [
            (-dx, a.0 - self.x0),
            (dx, self.x1 - a.0),
            (-dy, a.1 - self.y0),
            (dy, self.y1 - a.1),
        ] {
            if p == 0.0 {
                if q < 0.0 {
                    return None;
                }
            } else {
                let r = q / p;
                if p < 0.0 {
                    t0 = t0.max(r);
                } else {
                    t1 = t1.min(r);
                }
                if t0 > t1 {
                    return None;
                }
            }
        }
        Some((
            (a.0 + t0 * dx, a.1 + t0 * dy),
            (a.0 + t1 * dx, a.1 + t1 * dy),
        ))
    }

    /// The parts of a polyline inside the rectangle, as separate polylines (a single point
    /// is kept if it is inside).
    pub(crate) fn clip_polyline(&self, line: &[(f64, f64)]) -> Vec<Vec<(f64, f64)>> {
        let mut out: Vec<Vec<(f64, f64)>> = Vec::new();
        let mut cur: Vec<(f64, f64)> = Vec::new();
        if line.len() == 1 {
            if self.contains(line[0]) {
                out.push(vec![line[0]]);
            }
            return out;
        }
        for w in line.windows(2) {
            match self.clip_segment(w[0], w[1]) {
                Some((a, b)) => {
                    let continues = cur.last().is_some_and(|l| {
                        (l.0 - a.0).abs() <= 1e-9 * (1.0 + l.0.abs())
                            && (l.1 - a.1).abs() <= 1e-9 * (1.0 + l.1.abs())
                    });
                    if !continues {
                        if !cur.is_empty() {
                            out.push(std::mem::take(&mut cur));
                        }
                        cur.push(a);
                    }
                    cur.push(b);
                }
                None => {
                    if !cur.is_empty() {
                        out.push(std::mem::take(&mut cur));
                    }
                }
            }
        }
        if !cur.is_empty() {
            out.push(cur);
        }
        out
    }

    /// Sutherland–Hodgman: the closed polygon `poly` clipped to the rectangle; empty if
    /// fewer than three vertices are left.
    #[cfg_attr(not(feature = "vision"), allow(dead_code))] // polygons: key frames only
    pub(crate) fn clip_polygon(&self, poly: &[(f64, f64)]) -> Vec<(f64, f64)> {
        let mut out: Vec<(f64, f64)> = poly.to_vec();
        for side in 0..4 {
            if out.is_empty() {
                break;
            }
            let inside = |p: (f64, f64)| match side {
                0 => p.0 >= self.x0,
                1 => p.0 <= self.x1,
                2 => p.1 >= self.y0,
                _ => p.1 <= self.y1,
            };
            let cut = |a, b| match side {
                0 => lerp_x(a, b, self.x0),
                1 => lerp_x(a, b, self.x1),
                2 => lerp_y(a, b, self.y0),
                _ => lerp_y(a, b, self.y1),
            };
            let input = std::mem::take(&mut out);
            let mut prev = input[input.len() - 1];
            for &cur in &input {
                match (inside(prev), inside(cur)) {
                    (true, true) => out.push(cur),
                    (true, false) => out.push(cut(prev, cur)),
                    (false, true) => {
                        out.push(cut(prev, cur));
                        out.push(cur);
                    }
                    (false, false) => {}
                }
                prev = cur;
            }
        }
        if out.len() < 3 {
            out.clear();
        }
        out
    }
}

/// The point of line `a b` at abscissa `x`.
#[cfg_attr(not(feature = "vision"), allow(dead_code))]
fn lerp_x(a: (f64, f64), b: (f64, f64), x: f64) -> (f64, f64) {
    let t = if b.0 != a.0 {
        (x - a.0) / (b.0 - a.0)
    } else {
        0.0
    };
    (x, a.1 + t * (b.1 - a.1))
}

/// The point of line `a b` at ordinate `y`.
#[cfg_attr(not(feature = "vision"), allow(dead_code))]
fn lerp_y(a: (f64, f64), b: (f64, f64), y: f64) -> (f64, f64) {
    let t = if b.1 != a.1 {
        (y - a.1) / (b.1 - a.1)
    } else {
        0.0
    };
    (a.0 + t * (b.0 - a.0), y)
}

#[cfg(test)]
mod tests {
    use super::*;

    const R: Rect = Rect {
        x0: 0.0,
        x1: 10.0,
        y0: 0.0,
        y1: 10.0,
    };

    #[test]
    fn segments() {
        assert_eq!(
            R.clip_segment((-5.0, 5.0), (15.0, 5.0)),
            Some(((0.0, 5.0), (10.0, 5.0)))
        );
        assert_eq!(R.clip_segment((-5.0, -5.0), (-1.0, 20.0)), None);
        assert_eq!(
            R.clip_segment((2.0, 2.0), (3.0, 4.0)),
            Some(((2.0, 2.0), (3.0, 4.0)))
        );
        // Degenerate segment: kept if inside, dropped if outside.
        assert_eq!(
            R.clip_segment((1.0, 1.0), (1.0, 1.0)),
            Some(((1.0, 1.0), (1.0, 1.0)))
        );
        assert_eq!(R.clip_segment((11.0, 1.0), (11.0, 1.0)), None);
    }

    #[test]
    fn clip_polyline_splits_at_the_border() {
        let pieces = R.clip_polyline(&[(5.0, 5.0), (15.0, 5.0), (15.0, 7.0), (5.0, 7.0)]);
        assert_eq!(pieces.len(), 2);
        assert_eq!(pieces[0], vec![(5.0, 5.0), (10.0, 5.0)]);
        assert_eq!(pieces[1], vec![(10.0, 7.0), (5.0, 7.0)]);
        assert!(R.clip_polyline(&[(-1.0, -1.0), (-2.0, 20.0)]).is_empty());
        assert_eq!(R.clip_polyline(&[(3.0, 3.0)]), vec![vec![(3.0, 3.0)]]);
        assert!(R.clip_polyline(&[(30.0, 3.0)]).is_empty());
    }

    #[test]
    fn polygons() {
        let big = [
            (-100.0, -100.0),
            (100.0, -100.0),
            (100.0, 100.0),
            (-100.0, 100.0),
        ];
        let clipped = R.clip_polygon(&big);
        assert_eq!(clipped.len(), 4);
        assert!(clipped.iter().all(|p| R.contains(*p)));
        let away = [(20.0, 20.0), (30.0, 20.0), (30.0, 30.0)];
        assert!(R.clip_polygon(&away).is_empty());
        // A triangle crossing the right border becomes a quadrilateral.
        let tri = [(5.0, 2.0), (15.0, 5.0), (5.0, 8.0)];
        let q = R.clip_polygon(&tri);
        assert_eq!(q.len(), 4);
        assert!(q.iter().all(|p| R.contains(*p)));
        assert!(q.contains(&(10.0, 3.5)) && q.contains(&(10.0, 6.5)));
    }
}
