//! The generated controller crates: they build offline as `no_std` without
//! warnings, their own recorded-pairs test passes, and a driver binary
//! compiled against them reproduces the in-tool evaluator to 1e-12
//! (relative) on 10⁴ random states, for every benchmark size (the pendulum
//! size with an input-affine lifted model, `b_i = ∇V·(Q_i z + q_i)`).

mod common;

use common::check_spec;
use test_support::benchmark_sized_specs;

#[test]
fn pendulum_and_vanderpol_sizes() {
    let specs = benchmark_sized_specs();
    let mut affine = specs[0].clone();
    affine.input_affine = true;
    check_spec(&affine, false, 10_000);
    check_spec(&specs[1], true, 10_000);
}
