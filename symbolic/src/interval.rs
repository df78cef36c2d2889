//! Interval arithmetic with outward rounding.
//!
//! Soundness argument: every f64 operation used here is either exact
//! (negation, abs, comparisons) or correctly rounded to nearest by IEEE 754
//! (`+ - * / sqrt`), so its error is below one ulp and one `next_down`/`next_up`
//! step outward encloses the real result. `powi`, `tanh`, `sin`, `cos`, `exp`,
//! `atan`, `ln`
//! come from the platform libm, whose documented error is a few ulps at most;
//! we widen those by [`LIBM_ULPS`] ulps (and clamp to the functions' true
//! ranges). Division by an interval containing 0 gives [`Interval::ENTIRE`].
//! A NaN end point makes every comparison false, so nothing is ever proved from it.

use std::ops::{Add, Div, Mul, Neg, Sub};

/// Ulps of widening for results of libm functions (tanh, sin, cos, exp, atan, ln, powi).
pub const LIBM_ULPS: u32 = 4;

/// A closed interval `[lo, hi]` of reals (end points may be infinite).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Interval {
    /// Lower end.
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

fn down(x: f64) -> f64 {
    if x.is_nan() {
        f64::NEG_INFINITY
    } else {
        x.next_down()
    }
}

fn up(x: f64) -> f64 {
    if x.is_nan() {
        f64::INFINITY
    } else {
        x.next_up()
    }
}

fn down_n(mut x: f64, n: u32) -> f64 {
    for _ in 0..n {
        x = down(x);
    }
    x
}

fn up_n(mut x: f64, n: u32) -> f64 {
    for _ in 0..n {
        x = up(x);
    }
    x
}

/// Product for interval end points where `0 * inf` means 0 (an exact zero
/// end point times an unbounded one contributes 0 to the hull).
fn mul_ep(a: f64, b: f64) -> f64 {
    if a == 0.0 || b == 0.0 {
        0.0
    } else {
        a * b
    }
}

impl Interval {
    /// All reals.
    pub const ENTIRE: Interval = Interval {
        lo: f64::NEG_INFINITY,
        hi: f64::INFINITY,
    };

    /// `[lo, hi]`; panics if `lo > hi`.
    pub fn new(lo: f64, hi: f64) -> Self {
        assert!(
            lo <= hi || lo.is_nan() || hi.is_nan(),
            "empty interval [{lo}, {hi}]"
        );
        Interval { lo, hi }
    }

    /// The degenerate interval `[v, v]`.
    pub fn point(v: f64) -> Self {
        Interval { lo: v, hi: v }
    }

    /// Width `hi - lo` (rounded up).
    pub fn width(self) -> f64 {
        up(self.hi - self.lo)
    }

    /// Midpoint (not rounded outward; a point inside the interval). For an
    /// unbounded interval, a finite point inside it (0 for the whole line).
    /// NaN if an end point is NaN.
    pub fn mid(self) -> f64 {
        let (lo, hi) = (self.lo, self.hi);
        if lo.is_nan() || hi.is_nan() {
            return f64::NAN;
        }
        match (lo == f64::NEG_INFINITY, hi == f64::INFINITY) {
            (true, true) => 0.0,
            (true, false) => (if hi >= 0.0 { -1.0 } else { 2.0 * hi - 1.0 })
                .max(f64::MIN)
                .min(hi),
            (false, true) => (if lo <= 0.0 { 1.0 } else { 2.0 * lo + 1.0 })
                .min(f64::MAX)
                .max(lo),
            (false, false) => (0.5 * lo + 0.5 * hi).clamp(lo, hi),
        }
    }

    /// True if `x` lies in the interval.
    pub fn contains(self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }

    /// True if both end points are finite.
    pub fn is_bounded(self) -> bool {
        self.lo.is_finite() && self.hi.is_finite()
    }

    /// Hull of two intervals. A NaN end point stays NaN (never provable);
    /// `f64::min`/`max` alone would silently drop it.
    pub fn hull(self, o: Interval) -> Interval {
        let lo = if self.lo.is_nan() || o.lo.is_nan() {
            f64::NAN
        } else {
            self.lo.min(o.lo)
        };
        let hi = if self.hi.is_nan() || o.hi.is_nan() {
            f64::NAN
        } else {
            self.hi.max(o.hi)
        };
        Interval { lo, hi }
    }

    /// Largest absolute value in the interval (NaN if an end point is NaN).
    pub fn mag(self) -> f64 {
        if self.lo.is_nan() || self.hi.is_nan() {
            return f64::NAN;
        }
        self.lo.abs().max(self.hi.abs())
    }

    fn has_nan(self) -> bool {
        self.lo.is_nan() || self.hi.is_nan()
    }

    fn widened(lo: f64, hi: f64, ulps: u32) -> Interval {
        Interval {
            lo: down_n(lo, ulps),
            hi: up_n(hi, ulps),
        }
    }

    /// `|x|` (`[0, ∞)` if an end point is NaN, i.e. unknown).
    pub fn abs(self) -> Interval {
        if self.has_nan() {
            return Interval {
                lo: 0.0,
                hi: f64::INFINITY,
            };
        }
        if self.lo >= 0.0 {
            self
        } else if self.hi <= 0.0 {
            -self
        } else {
            Interval {
                lo: 0.0,
                hi: self.mag(),
            }
        }
    }

    /// `sign(x)` (1, 0, −1 above, at, below 0): `[1, 1]` / `[-1, -1]` for an
    /// interval strictly above / below 0, `[0, 0]` for the point 0, and
    /// `[-1, 1]` for an interval of nonzero width containing 0 — the hull of
    /// the Clarke gradient of `|x|` over it (`[-1, 1]` at 0), so the
    /// mean-value form `|x| − |c| ∈ sign(X)·(x − c)` stays sound across 0.
    /// [`Interval::ENTIRE`] if an end point is NaN (unknown), as division
    /// gives for `x / |x|`.
    pub fn sign(self) -> Interval {
        if self.has_nan() {
            return Interval::ENTIRE;
        }
        if self.lo > 0.0 {
            Interval::point(1.0)
        } else if self.hi < 0.0 {
            Interval::point(-1.0)
        } else if self.lo == 0.0 && self.hi == 0.0 {
            Interval::point(0.0)
        } else {
            Interval { lo: -1.0, hi: 1.0 }
        }
    }

    /// `x^k` for an integer `k`. `f64::powi` multiplies by repeated squaring
    /// (at most `2·bits(k)` roundings, each within one ulp step), so the
    /// end points are widened by [`LIBM_ULPS`] plus that many ulps; a
    /// negative power is `1 / x^|k|` by interval division.
    pub fn powi(self, k: i32) -> Interval {
        if k == 0 {
            return Interval::point(1.0);
        }
        if k == 1 {
            return self;
        }
        if k < 0 {
            return Interval::point(1.0) / self.powi_unsigned(k.unsigned_abs());
        }
        self.powi_unsigned(k.unsigned_abs())
    }

    fn powi_unsigned(self, k: u32) -> Interval {
        if k == 1 {
            return self;
        }
        if self.has_nan() {
            return if k & 1 == 0 {
                Interval {
                    lo: 0.0,
                    hi: f64::INFINITY,
                }
            } else {
                Interval::ENTIRE
            };
        }
        // i32::MIN's magnitude does not fit an i32: go through 2^30 twice.
        if k > i32::MAX as u32 {
            return self.powi_unsigned(k / 2).powi_unsigned(2);
        }
        let ulps = LIBM_ULPS + 2 * (u32::BITS - k.leading_zeros()) + 1;
        let k = k as i32;
        if k % 2 == 1 {
            Self::widened(self.lo.powi(k), self.hi.powi(k), ulps)
        } else {
            let a = self.abs();
            let r = Self::widened(a.lo.powi(k), a.hi.powi(k), ulps);
            Interval {
                lo: r.lo.max(0.0),
                hi: r.hi,
            }
        }
    }

    /// `sqrt(x)` over the part of the interval where it is defined (`x >= 0`);
    /// an interval entirely below 0 gives NaN end points (never provable).
    pub fn sqrt(self) -> Interval {
        if self.hi < 0.0 || self.hi.is_nan() {
            return Interval {
                lo: f64::NAN,
                hi: f64::NAN,
            };
        }
        let lo = self.lo.max(0.0);
        Interval {
            lo: down(lo.sqrt()).max(0.0),
            hi: up(self.hi.sqrt()),
        }
    }

    /// `tanh(x)` (increasing; clamped to `[-1, 1]`).
    pub fn tanh(self) -> Interval {
        let r = Self::widened(self.lo.tanh(), self.hi.tanh(), LIBM_ULPS);
        Interval {
            lo: r.lo.max(-1.0),
            hi: r.hi.min(1.0),
        }
    }

    /// `exp(x)` (increasing; clamped to `[0, ∞)`).
    pub fn exp(self) -> Interval {
        let r = Self::widened(self.lo.exp(), self.hi.exp(), LIBM_ULPS);
        Interval {
            lo: r.lo.max(0.0),
            hi: r.hi,
        }
    }

    /// `atan(x)` (increasing; clamped to `[−π/2, π/2]`, with π/2 rounded up).
    pub fn atan(self) -> Interval {
        let half_pi = up(std::f64::consts::FRAC_PI_2);
        let r = Self::widened(self.lo.atan(), self.hi.atan(), LIBM_ULPS);
        Interval {
            lo: r.lo.max(-half_pi),
            hi: r.hi.min(half_pi),
        }
    }

    /// `ln(x)` on the part of `x` where it is defined (increasing; `−∞`
    /// at the lower end when `x` reaches 0; NaN, so nothing is proved, when
    /// no point of `x` is above 0).
    pub fn ln(self) -> Interval {
        if self.hi <= 0.0 || self.hi.is_nan() {
            return Interval {
                lo: f64::NAN,
                hi: f64::NAN,
            };
        }
        let lo = if self.lo > 0.0 {
            down_n(self.lo.ln(), LIBM_ULPS)
        } else {
            f64::NEG_INFINITY
        };
        Interval {
            lo,
            hi: up_n(self.hi.ln(), LIBM_ULPS),
        }
    }

    /// `sin(x)`.
    pub fn sin(self) -> Interval {
        // sin has maxima at π/2 + 2kπ and minima at -π/2 + 2kπ.
        self.periodic(f64::sin, std::f64::consts::FRAC_PI_2)
    }

    /// `cos(x)`.
    pub fn cos(self) -> Interval {
        // cos has maxima at 2kπ and minima at π + 2kπ.
        self.periodic(f64::cos, 0.0)
    }

    /// Enclosure of a 2π-periodic function with maxima at `max_at + 2kπ`,
    /// minima at `max_at + π + 2kπ`, values in [-1, 1]. Extremum locations are
    /// tested with a margin, so float error in π can only add an extremum
    /// (looser, still sound), never drop one.
    fn periodic(self, f: fn(f64) -> f64, max_at: f64) -> Interval {
        use std::f64::consts::PI;
        if !self.is_bounded() || self.hi - self.lo >= 2.0 * PI {
            return Interval { lo: -1.0, hi: 1.0 };
        }
        let margin = 1e-9 * (1.0 + self.mag());
        let contains_point = |p0: f64| {
            // is there k with p0 + 2kπ in [lo - margin, hi + margin] ?
            let k = ((self.lo - margin - p0) / (2.0 * PI)).ceil();
            p0 + 2.0 * PI * k <= self.hi + margin
        };
        let r = Self::widened(
            f(self.lo).min(f(self.hi)),
            f(self.lo).max(f(self.hi)),
            LIBM_ULPS,
        );
        let hi = if contains_point(max_at) {
            1.0
        } else {
            r.hi.min(1.0)
        };
        let lo = if contains_point(max_at + PI) {
            -1.0
        } else {
            r.lo.max(-1.0)
        };
        Interval { lo, hi }
    }
}

impl Neg for Interval {
    type Output = Interval;
    fn neg(self) -> Interval {
        Interval {
            lo: -self.hi,
            hi: -self.lo,
        }
    }
}

impl Add for Interval {
    type Output = Interval;
    fn add(self, o: Interval) -> Interval {
        Interval {
            lo: down(self.lo + o.lo),
            hi: up(self.hi + o.hi),
        }
    }
}

impl Sub for Interval {
    type Output = Interval;
    fn sub(self, o: Interval) -> Interval {
        Interval {
            lo: down(self.lo - o.hi),
            hi: up(self.hi - o.lo),
        }
    }
}

impl Mul for Interval {
    type Output = Interval;
    fn mul(self, o: Interval) -> Interval {
        if self.lo == self.hi && o.lo == o.hi {
            let p = mul_ep(self.lo, o.lo);
            if p.is_nan() {
                return Interval::ENTIRE;
            }
            // exact point product needs no widening if it is exactly representable,
            // but we cannot cheaply tell; widen one ulp.
            return Interval {
                lo: down(p),
                hi: up(p),
            };
        }
        let c = [
            mul_ep(self.lo, o.lo),
            mul_ep(self.lo, o.hi),
            mul_ep(self.hi, o.lo),
            mul_ep(self.hi, o.hi),
        ];
        if c.iter().any(|v| v.is_nan()) {
            return Interval::ENTIRE;
        }
        let lo = c.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Interval {
            lo: down(lo),
            hi: up(hi),
        }
    }
}

impl Div for Interval {
    type Output = Interval;
    fn div(self, o: Interval) -> Interval {
        if o.lo <= 0.0 && o.hi >= 0.0 || o.lo.is_nan() || o.hi.is_nan() {
            return Interval::ENTIRE;
        }
        let c = [
            self.lo / o.lo,
            self.lo / o.hi,
            self.hi / o.lo,
            self.hi / o.hi,
        ];
        if c.iter().any(|v| v.is_nan()) {
            return Interval::ENTIRE;
        }
        let lo = c.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = c.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Interval {
            lo: down(lo),
            hi: up(hi),
        }
    }
}

/// Index of the widest side of the box `b` (lowest index on ties).
pub fn widest_side(b: &[Interval]) -> usize {
    let mut k = 0;
    for i in 1..b.len() {
        if b[i].hi - b[i].lo > b[k].hi - b[k].lo {
            k = i;
        }
    }
    k
}

/// The two halves of the box `b` split at the midpoint of side `k`.
pub fn bisect_at(b: &[Interval], k: usize) -> (Vec<Interval>, Vec<Interval>) {
    let m = b[k].mid();
    let mut left = b.to_vec();
    let mut right = b.to_vec();
    left[k] = Interval { lo: b[k].lo, hi: m };
    right[k] = Interval { lo: m, hi: b[k].hi };
    (left, right)
}

/// Bisect the box `b` at the midpoint of its widest side (lowest index on
/// ties): the split of the provers and of the spec checks.
pub fn bisect(b: &[Interval]) -> (Vec<Interval>, Vec<Interval>) {
    bisect_at(b, widest_side(b))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn division_by_interval_with_zero_is_unbounded() {
        let r = Interval::new(1.0, 2.0) / Interval::new(-1.0, 1.0);
        assert_eq!(r, Interval::ENTIRE);
    }

    #[test]
    fn add_is_rounded_outward() {
        let r = Interval::point(0.1) + Interval::point(0.2);
        assert!(r.lo < 0.1 + 0.2 && r.hi > 0.1 + 0.2);
    }

    #[test]
    fn sin_near_maximum_contains_one() {
        let r = Interval::new(1.5, 1.6).sin();
        assert_eq!(r.hi, 1.0);
        assert!(r.lo <= 1.6f64.sin());
        let r = Interval::new(0.1, 0.2).sin();
        assert!(r.hi < 1.0 && r.lo <= 0.1f64.sin() && r.hi >= 0.2f64.sin());
    }

    #[test]
    fn even_power_of_interval_with_zero_starts_at_zero() {
        let r = Interval::new(-2.0, 1.0).powi(2);
        assert_eq!(r.lo, 0.0);
        assert!(r.hi >= 4.0);
    }
}
