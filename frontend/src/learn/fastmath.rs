//! A branch-free `tanh` for the learner's batched forward passes.
//!
//! Why: glibc's scalar `tanh` (through `expm1`) was about 30 % of the
//! learner's time (issue 14's profile). This one computes both branches of
//! Cephes' `tanh` for every element and selects, so loops over slices
//! compile to SIMD code:
//! * `|x| < 0.625`: `x + x·s·P(s)/Q(s)`, `s = x²` (Cephes' rational, relative error ≈ 2·10⁻¹⁶);
//! * otherwise `(e^{2|x|} − 1)/(e^{2|x|} + 1)` with our own exp (Cody–Waite reduction
//!   to `|r| ≤ ln2/2`, degree-13 Taylor polynomial, exponent by bit
//!   arithmetic), the argument clamped to 40 (tanh(20) rounds to 1).
//!
//! Measured against libm over `[−30, 30]`: ≤ 4 ulp (the test below). Only
//! training uses it: the exported weights are proved by the prover's own
//! outward-rounded interval `tanh`, so this function never enters a proof.
//! NaN stays NaN (the trainer's divergence check relies on it).

const P: [f64; 3] = [
    -9.643_991_794_250_523e-1,
    -9.928_772_310_019_186e1,
    -1.614_687_684_417_084_5e3,
];
const Q: [f64; 3] = [
    1.128_116_784_916_329_3e2,
    2.235_488_390_601_004_6e3,
    4.844_063_053_251_255e3,
];

/// `e^t` for `t ∈ [0, 40]` (or NaN), branch-free.
#[inline(always)]
fn exp_small_range(t: f64) -> f64 {
    const LOG2E: f64 = std::f64::consts::LOG2_E;
    // fdlibm's split of ln 2 (the high part has 32 trailing zero bits)
    const LN2_HI: f64 = f64::from_bits(0x3fe6_2e42_fee0_0000);
    const LN2_LO: f64 = f64::from_bits(0x3dea_39ef_3579_3c76);
    // round-to-nearest by the 1.5·2^52 trick; the low bits of `v` hold n
    const MAGIC: f64 = 6_755_399_441_055_744.0;
    let v = t * LOG2E + MAGIC;
    let n = v - MAGIC;
    let r = (t - n * LN2_HI) - n * LN2_LO;
    // Taylor to degree 13 on |r| ≤ 0.347 (remainder < 5e-18)
    let mut p = 1.0 / 6_227_020_800.0;
    for c in [
        1.0 / 479_001_600.0,
        1.0 / 39_916_800.0,
        1.0 / 3_628_800.0,
        1.0 / 362_880.0,
        1.0 / 40_320.0,
        1.0 / 5_040.0,
        1.0 / 720.0,
        1.0 / 120.0,
        1.0 / 24.0,
        1.0 / 6.0,
        0.5,
        1.0,
        1.0,
    ] {
        p = p * r + c;
    }
    // 2^n from the integer in v's mantissa (0 ≤ n ≤ 58 here)
    let bits = (v.to_bits().wrapping_sub(MAGIC.to_bits()).wrapping_add(1023)) << 52;
    p * f64::from_bits(bits)
}

/// `tanh(x)`, within a few ulp of libm's, NaN for NaN, ±1 for ±∞.
#[inline(always)]
pub fn tanh(x: f64) -> f64 {
    let a = x.abs();
    let s = a * a;
    let q = ((s + Q[0]) * s + Q[1]) * s + Q[2];
    let t = 2.0 * a;
    // written so that NaN passes through (NaN > 40 is false)
    let t = if t > 40.0 { 40.0 } else { t };
    let e = exp_small_range(t);
    // one division for both branches: small = (a q + a s P(s)) / q,
    // large = 1 − 2/(e + 1) = (e − 1)/(e + 1)
    let (num, den) = if a < 0.625 {
        (a * q + a * s * ((P[0] * s + P[1]) * s + P[2]), q)
    } else {
        (e - 1.0, e + 1.0)
    };
    (num / den).copysign(x)
}

/// `tanh` of every element, in place, compiled for the widest vector unit
/// the CPU has (pulp's runtime dispatch: AVX2 here, SSE2 on any x86-64).
/// Every width gives the same bits: the loop runs the same IEEE operations
/// per element, and Rust never contracts `a * b + c` into an FMA.
pub fn tanh_in_place(v: &mut [f64]) {
    pulp::Arch::new().dispatch(|| tanh_in_place_portable(v));
}

/// [`tanh_in_place`] for the compile-time target only (the reference of
/// the dispatch test).
#[inline(always)]
fn tanh_in_place_portable(v: &mut [f64]) {
    for x in v {
        *x = tanh(*x);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ulps(a: f64, b: f64) -> u64 {
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn matches_libm_within_a_few_ulp() {
        let mut worst = 0;
        let n = 2_000_000;
        for k in 0..=n {
            let x = -30.0 + 60.0 * k as f64 / n as f64;
            worst = worst.max(ulps(tanh(x), x.tanh()));
        }
        // tiny arguments and the branch point
        for x in [
            1e-300,
            1e-20,
            1e-8,
            1e-3,
            0.624_999_999,
            0.625,
            0.625_000_001,
            19.9,
            20.1,
        ] {
            worst = worst.max(ulps(tanh(x), x.tanh()));
            worst = worst.max(ulps(tanh(-x), (-x).tanh()));
        }
        assert!(worst <= 4, "worst error {worst} ulp");
    }

    #[test]
    fn dispatched_loop_is_the_scalar_function() {
        let xs: Vec<f64> = (0..10_007).map(|k| -25.0 + 0.005 * k as f64).collect();
        let mut v = xs.clone();
        tanh_in_place(&mut v);
        let mut w = xs.clone();
        tanh_in_place_portable(&mut w);
        for ((x, y), z) in xs.iter().zip(&v).zip(&w) {
            assert_eq!(tanh(*x).to_bits(), y.to_bits(), "x = {x}");
            assert_eq!(
                y.to_bits(),
                z.to_bits(),
                "x = {x}: dispatched vs portable loop"
            );
        }
    }

    #[test]
    fn special_values() {
        assert!(tanh(f64::NAN).is_nan());
        assert_eq!(tanh(f64::INFINITY), 1.0);
        assert_eq!(tanh(f64::NEG_INFINITY), -1.0);
        assert_eq!(tanh(0.0).to_bits(), 0.0f64.to_bits());
        assert_eq!(tanh(-0.0).to_bits(), (-0.0f64).to_bits());
        assert_eq!(tanh(1e6), 1.0);
    }
}
