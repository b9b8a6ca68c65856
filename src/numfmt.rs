//! Numbers in messages: readable whatever their size.
//!
//! `{}` of an `f64` prints every digit of its integer part (`1e300` becomes 301 digits) and
//! `{:?}` of an `Option` or a struct leaks Rust syntax (`Some(-125.76…)`). [`Num`] prints a
//! value as `{}` does when that is short (|x| in [10⁻⁴, 10⁹[, or 0) and in scientific notation
//! otherwise (`1e300`, `-2.5e-7`); [`Num3`] prints a vector as `[x, y, z]` of [`Num`]s.

use std::fmt;

/// A number for a message (see the module doc).
#[derive(Debug, Clone, Copy)]
pub struct Num(pub f64);

impl fmt::Display for Num {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let x = self.0;
        let a = x.abs();
        if !x.is_finite() || x == 0.0 || (1e-4..1e9).contains(&a) {
            write!(f, "{x}")
        } else {
            write!(f, "{x:e}")
        }
    }
}

/// A 3-vector for a message: `[x, y, z]`.
#[derive(Debug, Clone, Copy)]
pub struct Num3(pub [f64; 3]);

impl fmt::Display for Num3 {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [x, y, z] = self.0;
        write!(f, "[{}, {}, {}]", Num(x), Num(y), Num(z))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_numbers_stay_as_written_long_ones_go_scientific() {
        let s = |x: f64| Num(x).to_string();
        assert_eq!(s(0.0), "0");
        assert_eq!(s(0.2), "0.2");
        assert_eq!(s(-125.7621701793123), "-125.7621701793123");
        assert_eq!(s(123456789.0), "123456789");
        assert_eq!(s(1e300), "1e300");
        assert_eq!(s(-1e300), "-1e300");
        assert_eq!(s(1.5e-300), "1.5e-300");
        assert_eq!(s(2.5e-7), "2.5e-7");
        assert_eq!(s(f64::NAN), "NaN");
        assert_eq!(s(f64::NEG_INFINITY), "-inf");
        assert!(s(f64::MAX).len() < 30);
        assert_eq!(
            Num3([1.0, f64::NAN, -3e200]).to_string(),
            "[1, NaN, -3e200]"
        );
    }
}
