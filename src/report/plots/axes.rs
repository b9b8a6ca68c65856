//! Axis ranges and tick labels shared by the figures: data extents that skip unplottable
//! values, padded and zero-based ranges, and compact tick-label formatting.

use super::ok;

/// Min and max of the plottable values, if any.
pub(super) fn extent(values: impl IntoIterator<Item = f64>) -> Option<(f64, f64)> {
    values
        .into_iter()
        .filter(|v| ok(*v))
        .fold(None, |acc, v| match acc {
            None => Some((v, v)),
            Some((lo, hi)) => Some((lo.min(v), hi.max(v))),
        })
}

/// Widen `[lo, hi]` by `frac` of its width on both sides; a (near) zero-width range becomes
/// `centre ± max(10 % of |centre|, min_half)`.
pub(super) fn pad_range(lo: f64, hi: f64, frac: f64, min_half: f64) -> (f64, f64) {
    let w = hi - lo;
    let scale = lo.abs().max(hi.abs());
    if w < 1e-12 || w <= 1e-9 * scale {
        let c = 0.5 * (lo + hi);
        let h = (0.1 * c.abs()).max(min_half);
        (c - h, c + h)
    } else {
        (lo - frac * w, hi + frac * w)
    }
}

/// `[0, max·(1 + frac)]`, with a default top when there is no positive value.
pub(super) fn zero_based(hi: Option<f64>, frac: f64, default_hi: f64) -> (f64, f64) {
    match hi {
        Some(h) if h > 1e-12 => (0.0, h * (1.0 + frac)),
        _ => (0.0, default_hi),
    }
}

/// Tick-label formatter for an axis spanning `span` with about `n` ticks: enough decimals for
/// the tick step, trailing zeros trimmed, no `-0`.
pub(super) fn tick_formatter(span: f64, n: usize) -> impl Fn(&f64) -> String {
    let step = (span.abs() / n.max(1) as f64).max(1e-300);
    let decimals = (-step.log10()).ceil().clamp(0.0, 9.0) as usize + 1;
    let tiny = step * 1e-3;
    move |v: &f64| {
        let v = if v.abs() < tiny { 0.0 } else { *v };
        let mut t = format!("{v:.decimals$}");
        if t.contains('.') {
            while t.ends_with('0') {
                t.pop();
            }
            if t.ends_with('.') {
                t.pop();
            }
        }
        if t == "-0" {
            t = "0".into();
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tick_labels_are_trimmed() {
        let f = tick_formatter(4.0, 8);
        assert_eq!(f(&0.5), "0.5");
        assert_eq!(f(&2.0), "2");
        assert_eq!(f(&-1e-9), "0");
    }

    #[test]
    fn ranges() {
        assert_eq!(extent([3.0, f64::NAN, -1.0, 1e16, 2.0]), Some((-1.0, 3.0)));
        assert_eq!(extent([f64::NAN]), None);
        assert_eq!(pad_range(0.0, 10.0, 0.1, 1.0), (-1.0, 11.0));
        assert_eq!(pad_range(5.0, 5.0, 0.1, 1.0), (4.0, 6.0));
        assert_eq!(zero_based(Some(2.0), 0.5, 1.0), (0.0, 3.0));
        assert_eq!(zero_based(None, 0.5, 1.0), (0.0, 1.0));
    }
}
