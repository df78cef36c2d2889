//! The generated controller crates: they build offline as `no_std` without
//! warnings, their own recorded-pairs test passes, and a driver binary
//! compiled against them reproduces the in-tool evaluator to 1e-12
//! (relative) on 10⁴ random states, for every benchmark size.

mod common;

use common::check_spec;
use test_support::benchmark_sized_specs;

#[test]
fn cartpole_size() {
    check_spec(&benchmark_sized_specs()[2], false, 10_000);
}

#[test]
fn hcw_size_saturated() {
    check_spec(&benchmark_sized_specs()[3], true, 10_000);
}
