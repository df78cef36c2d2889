//! The runtime helpers against std's f64 functions (ulp distance) and
//! Sontag's formulas against their closed-loop identities.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Distance in units in the last place between two finite f64 of equal sign.
fn ulps(a: f64, b: f64) -> u64 {
    if a == b {
        return 0;
    }
    let key = |x: f64| -> i64 {
        let i = x.to_bits() as i64;
        if i < 0 {
            i64::MIN - i
        } else {
            i
        }
    };
    key(a).abs_diff(key(b))
}

/// Max ulp error of `f` against `reference` over `count` uniform points in `[lo, hi]`.
fn max_ulps(
    f: fn(f64) -> f64,
    reference: fn(f64) -> f64,
    lo: f64,
    hi: f64,
    count: usize,
    seed: u64,
) -> (u64, f64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut worst = (0, 0.0);
    for _ in 0..count {
        let x = rng.random_range(lo..hi);
        let (got, want) = (f(x), reference(x));
        let d = ulps(got, want);
        if d > worst.0 {
            worst = (d, x);
        }
    }
    worst
}

#[test]
fn sqrt_is_correctly_rounded() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut mismatches = 0;
    for _ in 0..200_000 {
        // random bit patterns cover every exponent, including subnormals
        let x = f64::from_bits(rng.random::<u64>() >> 1);
        if !x.is_finite() {
            continue;
        }
        if runtime::sqrt(x).to_bits() != x.sqrt().to_bits() {
            mismatches += 1;
        }
    }
    for x in [
        0.0,
        -0.0,
        1.0,
        4.0,
        2.0,
        f64::MIN_POSITIVE,
        5e-324,
        f64::MAX,
        f64::INFINITY,
    ] {
        assert_eq!(
            runtime::sqrt(x).to_bits(),
            x.sqrt().to_bits(),
            "sqrt({x:e})"
        );
    }
    assert!(runtime::sqrt(-1.0).is_nan() && runtime::sqrt(f64::NAN).is_nan());
    assert_eq!(
        mismatches, 0,
        "sqrt differs from std in {mismatches} of 200000 cases"
    );
}

#[test]
fn exp_expm1_within_one_ulp_tanh_within_three_ulps_of_std() {
    type Case = (&'static str, fn(f64) -> f64, fn(f64) -> f64, f64, f64, u64);
    let cases: [Case; 8] = [
        ("exp", runtime::exp, f64::exp, -20.0, 20.0, 1),
        ("exp wide", runtime::exp, f64::exp, -740.0, 709.0, 1),
        ("expm1", runtime::expm1, f64::exp_m1, -2.0, 2.0, 1),
        ("expm1 small", runtime::expm1, f64::exp_m1, -1e-6, 1e-6, 1),
        ("tanh", runtime::tanh, f64::tanh, -25.0, 25.0, 3),
        ("tanh mid", runtime::tanh, f64::tanh, -1.0, 1.0, 3),
        ("tanh small", runtime::tanh, f64::tanh, -1e-3, 1e-3, 3),
        ("tanh tiny", runtime::tanh, f64::tanh, -1e-9, 1e-9, 3),
    ];
    for (k, (name, f, r, lo, hi, tol)) in cases.into_iter().enumerate() {
        let (d, x) = max_ulps(f, r, lo, hi, 200_000, 10 + k as u64);
        println!("{name}: max {d} ulp (at {x:e})");
        assert!(d <= tol, "{name}: {d} ulp at x = {x:e}");
    }
    assert_eq!(runtime::exp(0.0), 1.0);
    assert_eq!(runtime::exp(f64::NEG_INFINITY), 0.0);
    assert_eq!(runtime::exp(1000.0), f64::INFINITY);
    assert_eq!(runtime::tanh(1e3), 1.0);
    assert_eq!(runtime::tanh(-1e3), -1.0);
    assert!(runtime::tanh(f64::NAN).is_nan() && runtime::exp(f64::NAN).is_nan());
    assert_eq!(runtime::tanh(0.0), 0.0);
}

#[test]
fn sin_cos_within_one_ulp_of_std() {
    for (k, (lo, hi)) in [(-1.0, 1.0), (-10.0, 10.0), (-1e5, 1e5)]
        .into_iter()
        .enumerate()
    {
        let (ds, xs) = max_ulps(runtime::sin, f64::sin, lo, hi, 200_000, 30 + k as u64);
        let (dc, xc) = max_ulps(runtime::cos, f64::cos, lo, hi, 200_000, 40 + k as u64);
        println!("[{lo}, {hi}]: sin {ds} ulp (at {xs:e}), cos {dc} ulp (at {xc:e})");
        assert!(
            ds <= 1 && dc <= 1,
            "sin {ds} ulp at {xs:e}, cos {dc} ulp at {xc:e}"
        );
    }
    assert!(runtime::sin(f64::INFINITY).is_nan() && runtime::cos(f64::NAN).is_nan());
}

/// Max ulp error of `f` against `reference` over the given points, and the
/// number of points checked.
fn max_ulps_over(
    f: fn(f64) -> f64,
    reference: fn(f64) -> f64,
    points: impl IntoIterator<Item = f64>,
) -> (u64, f64, usize) {
    let mut worst = (0, 0.0, 0);
    for x in points {
        let d = ulps(f(x), reference(x));
        if d > worst.0 {
            worst = (d, x, worst.2);
        }
        worst.2 += 1;
    }
    worst
}

/// `n + 1` evenly spaced points from `lo` to `hi`.
fn grid(lo: f64, hi: f64, n: usize) -> impl Iterator<Item = f64> {
    (0..=n).map(move |i| lo + (hi - lo) * (i as f64 / n as f64))
}

/// The `2r + 1` floats around `x` (`x` and its `r` neighbours on each side).
fn around(x: f64, r: i64) -> impl Iterator<Item = f64> {
    (-r..=r).map(move |i| f64::from_bits((x.to_bits() as i64 + i) as u64))
}

/// `count` seeded samples `±m·10^e` with `m` in [1, 10) and `e` uniform in
/// `[e_lo, e_hi)`: log-uniform over magnitudes (a random sign if `signed`).
fn log_uniform(count: usize, e_lo: i32, e_hi: i32, signed: bool, seed: u64) -> Vec<f64> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..count)
        .map(|_| {
            let x = rng.random_range(1.0..10.0) * 10f64.powi(rng.random_range(e_lo..e_hi));
            if signed && rng.random::<bool>() {
                -x
            } else {
                x
            }
        })
        .collect()
}

#[test]
fn atan_log_within_one_ulp_of_std() {
    type Set = (&'static str, Vec<f64>);
    let mut rng = ChaCha8Rng::seed_from_u64(50);
    let tiny: Vec<f64> = (0..=1074)
        .flat_map(|k| {
            let p = if k > 1022 {
                f64::from_bits(1 << (1074 - k))
            } else {
                f64::from_bits(((1023 - k) as u64) << 52)
            };
            [p, -p, 1.5 * p, -1.5 * p, 1.9 * p, -1.9 * p]
        })
        .collect();
    // the breakpoints of the argument reduction: 7/16, 11/16, 19/16, 39/16, 2^66
    let breaks: Vec<f64> = [
        0.4375,
        0.6875,
        1.1875,
        2.4375,
        2f64.powi(66),
        2f64.powi(-27),
    ]
    .into_iter()
    .flat_map(|b| around(b, 2000).chain(around(-b, 2000)))
    .collect();
    let atan_sets: [Set; 7] = [
        ("grid [-10, 10]", grid(-10.0, 10.0, 400_000).collect()),
        ("grid [-1e6, 1e6]", grid(-1e6, 1e6, 200_000).collect()),
        ("tiny ±2^-k", tiny),
        ("breakpoints", breaks),
        (
            "random [-10, 10]",
            (0..200_000)
                .map(|_| rng.random_range(-10.0..10.0))
                .collect(),
        ),
        (
            "random [-1e6, 1e6]",
            (0..200_000).map(|_| rng.random_range(-1e6..1e6)).collect(),
        ),
        (
            "random ±1e-300..1e6",
            log_uniform(200_000, -300, 6, true, 51),
        ),
    ];
    let mut total = 0;
    let mut max = 0;
    for (name, points) in atan_sets {
        let (d, x, n) = max_ulps_over(runtime::atan, f64::atan, points);
        println!("atan {name}: max {d} ulp over {n} points (at {x:e})");
        assert!(d <= 1, "atan {name}: {d} ulp at x = {x:e}");
        total += n;
        max = max.max(d);
    }
    println!("atan: max {max} ulp over {total} points");

    let mut rng = ChaCha8Rng::seed_from_u64(52);
    let near_one: Vec<f64> = (1..=16)
        .flat_map(|j| {
            let d = 10f64.powi(-j);
            [1.0 + d, 1.0 - d, 1.0 + 3.7 * d, 1.0 - 3.7 * d]
        })
        .chain(around(1.0, 20_000))
        .chain(grid(1.0 - 1e-6, 1.0 + 1e-6, 100_000))
        .chain(grid(1.0 - 1e-8, 1.0 + 1e-8, 100_000))
        .collect();
    let powers: Vec<f64> = (-1074..=1023)
        .flat_map(|k: i32| {
            let p = if k < -1022 {
                f64::from_bits(1 << (k + 1074))
            } else {
                f64::from_bits(((k + 1023) as u64) << 52)
            };
            around(p, 2)
        })
        .filter(|x| *x > 0.0)
        .collect();
    let subnormal: Vec<f64> = (1..=1000)
        .map(f64::from_bits)
        .chain((0..100_000).map(|_| f64::from_bits(rng.random_range(1..1u64 << 52))))
        .chain(around(f64::MIN_POSITIVE, 1000))
        .collect();
    let log_sets: [Set; 8] = [
        ("grid (0, 10]", grid(0.0, 10.0, 400_000).skip(1).collect()),
        ("grid [0.5, 2]", grid(0.5, 2.0, 300_000).collect()),
        ("near 1", near_one),
        ("powers of two and neighbours", powers),
        ("subnormals", subnormal),
        (
            "random (0, 10]",
            (0..200_000)
                .map(|_| rng.random_range(1e-300..10.0))
                .collect(),
        ),
        (
            "random (0, 1e300]",
            (0..200_000)
                .map(|_| rng.random_range(1e-300..1e300))
                .collect(),
        ),
        (
            "random 1e-308..1e300",
            log_uniform(200_000, -308, 300, false, 53),
        ),
    ];
    let (mut total, mut max) = (0, 0);
    for (name, points) in log_sets {
        let (d, x, n) = max_ulps_over(runtime::log, f64::ln, points);
        println!("log {name}: max {d} ulp over {n} points (at {x:e})");
        assert!(d <= 1, "log {name}: {d} ulp at x = {x:e}");
        total += n;
        max = max.max(d);
    }
    println!("log: max {max} ulp over {total} points");

    // special values, exactly
    use core::f64::consts::FRAC_PI_2;
    assert!(runtime::atan(f64::NAN).is_nan() && runtime::atan(-f64::NAN).is_nan());
    assert_eq!(runtime::atan(f64::INFINITY).to_bits(), FRAC_PI_2.to_bits());
    assert_eq!(
        runtime::atan(f64::NEG_INFINITY).to_bits(),
        (-FRAC_PI_2).to_bits()
    );
    assert_eq!(runtime::atan(1e300).to_bits(), FRAC_PI_2.to_bits());
    assert_eq!(runtime::atan(0.0).to_bits(), 0.0f64.to_bits());
    assert_eq!(runtime::atan(-0.0).to_bits(), (-0.0f64).to_bits());
    for x in [
        1e-9,
        -1e-9,
        1e-300,
        -1e-300,
        5e-324,
        -5e-324,
        f64::MIN_POSITIVE,
    ] {
        assert_eq!(runtime::atan(x).to_bits(), x.to_bits(), "atan({x:e})");
    }
    assert_eq!(runtime::log(0.0), f64::NEG_INFINITY);
    assert_eq!(runtime::log(-0.0), f64::NEG_INFINITY);
    assert_eq!(runtime::log(1.0).to_bits(), 0.0f64.to_bits());
    assert_eq!(runtime::log(f64::INFINITY), f64::INFINITY);
    for x in [
        -1.0,
        -5e-324,
        -1e300,
        f64::NEG_INFINITY,
        f64::NAN,
        -f64::NAN,
    ] {
        assert!(runtime::log(x).is_nan(), "log({x:e})");
    }
    for x in [
        5e-324,
        f64::MIN_POSITIVE,
        f64::MAX,
        2.0,
        0.5,
        core::f64::consts::E,
    ] {
        assert!(ulps(runtime::log(x), x.ln()) <= 1, "log({x:e})");
    }
}

#[test]
fn powi_abs_matvec_saturation() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for _ in 0..10_000 {
        let x: f64 = rng.random_range(-3.0..3.0);
        for k in -4..=7 {
            let (got, want) = (runtime::powi(x, k), x.powi(k));
            assert!(
                (got - want).abs() <= 4.0 * f64::EPSILON * want.abs(),
                "{x}^{k}: {got} vs {want}"
            );
        }
        assert_eq!(runtime::abs(x), x.abs());
    }
    let m = [[1.0, 2.0, 3.0], [-1.0, 0.5, 4.0]];
    assert_eq!(runtime::mat_vec(&m, &[1.0, -1.0, 2.0]), [5.0, 6.5]);
    assert_eq!(
        runtime::saturate_box(&[3.0, -5.0, 0.5], 1.0),
        [1.0, -1.0, 0.5]
    );
    let u = runtime::saturate_norm(&[3.0, 4.0], 1.0);
    assert!((u[0] - 0.6).abs() < 1e-15 && (u[1] - 0.8).abs() < 1e-15);
    assert_eq!(runtime::saturate_norm(&[0.3, 0.4], 1.0), [0.3, 0.4]);
}

fn random_ab<const M: usize>(rng: &mut ChaCha8Rng) -> (f64, [f64; M]) {
    let scale = 10f64.powi(rng.random_range(-6..4));
    let a = scale * rng.random_range(-1.0..1.0);
    let mut b = [0.0; M];
    for bi in &mut b {
        *bi = 10f64.powi(rng.random_range(-6..3)) * rng.random_range(-1.0..1.0);
    }
    (a, b)
}

#[test]
fn sontag_gives_vdot_minus_sqrt_a2_s2() {
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..100_000 {
        let (a, b) = random_ab::<2>(&mut rng);
        let u = runtime::sontag(a, &b);
        let s: f64 = b.iter().map(|v| v * v).sum();
        let vdot = a + b[0] * u[0] + b[1] * u[1];
        let want = -(a * a + s * s).sqrt();
        // a + b·u cancels when a > 0; compare with the scale of the terms
        let scale = a.abs() + (b[0] * u[0]).abs() + (b[1] * u[1]).abs();
        assert!(
            (vdot - want).abs() <= 1e-13 * scale,
            "a={a:e} b={b:?}: {vdot:e} vs {want:e}"
        );
    }
    assert_eq!(runtime::sontag(1.0, &[0.0, 0.0]), [0.0, 0.0]);
    assert_eq!(runtime::sontag(-1.0, &[0.0]), [0.0]);
    // near s = 0 with a < 0, u vanishes (continuity of the stable form)
    let u = runtime::sontag(-1.0, &[1e-8]);
    assert!(u[0].abs() < 1e-23, "{u:?}");
    // the stable form agrees with the textbook form where both are accurate
    let (a, b) = (-0.3, [0.7]);
    let s: f64 = 0.49;
    let textbook = -b[0] * (a + (a * a + s * s).sqrt()) / s;
    assert!((runtime::sontag(a, &b)[0] - textbook).abs() < 1e-15);
}

#[test]
fn lin_sontag_is_bounded_and_decreasing_where_the_clf_condition_holds() {
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let mut checked = 0;
    for _ in 0..100_000 {
        let (a, b) = random_ab::<2>(&mut rng);
        let u_bar: f64 = rng.random_range(0.1..10.0);
        let nb = (b[0] * b[0] + b[1] * b[1]).sqrt();
        let u = runtime::lin_sontag(a, &b, u_bar);
        let nu = (u[0] * u[0] + u[1] * u[1]).sqrt();
        assert!(nu <= u_bar * (1.0 + 1e-15), "‖u‖ = {nu} > ū = {u_bar}");
        if a < u_bar * nb * (1.0 - 1e-9) && nb > 0.0 {
            checked += 1;
            let vdot = a + b[0] * u[0] + b[1] * u[1];
            let s = u_bar * u_bar * nb * nb;
            let want = a - (a + (a * a + s * s).sqrt()) / (1.0 + (1.0 + s).sqrt());
            let scale = a.abs() + (b[0] * u[0]).abs() + (b[1] * u[1]).abs();
            assert!(
                (vdot - want).abs() <= 1e-12 * scale,
                "a={a:e} b={b:?}: {vdot:e} vs {want:e}"
            );
            assert!(
                vdot < 0.0 || (vdot.abs() <= 1e-12 * scale),
                "V̇ = {vdot:e} ≥ 0"
            );
            assert!(nu < u_bar, "‖u‖ = {nu} not < ū = {u_bar}");
        }
    }
    assert!(
        checked > 10_000,
        "only {checked} samples met the CLF condition"
    );
    assert_eq!(runtime::lin_sontag(1.0, &[0.0], 2.0), [0.0]);
}

/// The scaled formulas are the formulas of σW: `u_σ(a, b)` is, bit for bit,
/// the formula at `(σa, σb)` (so Lin–Sontag's bound and decrease carry
/// over), and scale 1 is the plain formula. The decrease `a + b·u_σ < 0`
/// wherever `a < ū‖b‖` is checked directly too, for σ over nine decades.
#[test]
fn scaled_formulas_are_the_formulas_of_sigma_w() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut checked = 0;
    for _ in 0..100_000 {
        let (a, b) = random_ab::<2>(&mut rng);
        let u_bar: f64 = rng.random_range(0.1..10.0);
        let sigma = 10f64.powf(rng.random_range(-6.0..3.0));
        let sb = [sigma * b[0], sigma * b[1]];
        let ls = runtime::lin_sontag_scaled(a, &b, u_bar, sigma);
        assert_eq!(ls, runtime::lin_sontag(sigma * a, &sb, u_bar));
        assert_eq!(
            runtime::sontag_scaled(a, &b, sigma),
            runtime::sontag(sigma * a, &sb)
        );
        assert_eq!(
            runtime::lin_sontag_scaled(a, &b, u_bar, 1.0),
            runtime::lin_sontag(a, &b, u_bar)
        );
        assert_eq!(runtime::sontag_scaled(a, &b, 1.0), runtime::sontag(a, &b));
        let nb = (b[0] * b[0] + b[1] * b[1]).sqrt();
        let nu = (ls[0] * ls[0] + ls[1] * ls[1]).sqrt();
        assert!(nu <= u_bar * (1.0 + 1e-15), "‖u‖ = {nu} > ū = {u_bar}");
        if a < u_bar * nb * (1.0 - 1e-9) && nb > 0.0 {
            let vdot = a + b[0] * ls[0] + b[1] * ls[1];
            let scale = a.abs() + (b[0] * ls[0]).abs() + (b[1] * ls[1]).abs();
            if scale.is_normal() && (sigma * nb * u_bar) > 1e-150 {
                checked += 1;
                assert!(
                    vdot < 0.0 || vdot.abs() <= 1e-12 * scale,
                    "σ = {sigma:e}, a = {a:e}, b = {b:?}: V̇ = {vdot:e}"
                );
            }
        }
    }
    assert!(checked > 10_000, "only {checked} samples met the condition");
}

#[test]
fn helpers_source_is_the_compiled_file() {
    assert!(runtime::HELPERS_SOURCE.contains("pub fn sontag<const M: usize>"));
    assert!(
        !runtime::HELPERS_SOURCE.contains("std::"),
        "helpers must use core only"
    );
}
