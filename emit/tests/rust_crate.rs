//! The generated controller crates: they build offline as `no_std` without
//! warnings, their own recorded-pairs test passes, and a driver binary
//! compiled against them reproduces the in-tool evaluator to 1e-12
//! (relative) on 10⁴ random states, for every benchmark size.

mod common;

use common::check_spec;
use emit::rust::benchmark_sized_specs;

#[test]
fn pendulum_and_vanderpol_sizes() {
    let specs = benchmark_sized_specs();
    check_spec(&specs[0], false, 10_000);
    check_spec(&specs[1], true, 10_000);
}
