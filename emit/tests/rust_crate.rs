//! The generated controller crates: they build offline as `no_std` without
//! warnings, their own recorded-pairs test passes, and a driver binary
//! compiled against them reproduces the in-tool evaluator to 1e-12
//! (relative) on 10⁴ random states, for every benchmark size (the pendulum
//! size with an input-affine lifted model, `b_i = ∇V·(Q_i z + q_i)`).

mod common;

use common::{check_spec, check_spec_at, check_spec_with};
use test_support::benchmark_sized_specs;

#[test]
fn pendulum_and_vanderpol_sizes() {
    let specs = benchmark_sized_specs();
    let mut affine = specs[0].clone();
    affine.input_affine = true;
    check_spec(&affine, false, 10_000);
    check_spec(&specs[1], true, 10_000);
}

/// With an operating point the crate has `STATE_EQ`, `INPUT_EQ` and
/// `control_plant(x) = INPUT_EQ + control(x − STATE_EQ)`; its own test checks
/// that against the in-tool evaluator's recorded pairs.
#[test]
fn pendulum_size_with_an_operating_point() {
    let spec = benchmark_sized_specs()[0].clone();
    check_spec_at(
        &spec,
        true,
        1_000,
        Some(symbolic::plant::OperatingPoint {
            x_eq: vec![std::f64::consts::PI, 0.0],
            u_eq: vec![-0.1],
        }),
    );
}

/// With a law scale σ the crate has `LAW_SCALE` and applies the formula to
/// `(σa, σb)`: it agrees with the in-tool evaluator of the same σ to 1e-12,
/// and differs from the law of σ = 1 (both formulas).
#[test]
fn pendulum_size_with_a_law_scale() {
    let spec = benchmark_sized_specs()[0].clone();
    check_spec_with(&spec, true, 1_000, None, Some(0.05));
    check_spec_with(&spec, false, 1_000, None, Some(0.05));
}
