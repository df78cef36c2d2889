//! ns per `control` call: the generated controller crate (compiled here as
//! a module from `benches/generated/`, kept current by
//! `tests/rust_bench_fixtures.rs`) against the in-tool tape evaluator of the
//! same simplified IR, for pendulum- and cart-pole-sized models.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion};
use emit::rust::{ControllerIr, ControllerTapes};
use test_support::{benchmark_sized_specs, synthetic_model};

#[allow(dead_code, unused_imports, clippy::all)]
#[rustfmt::skip]
#[path = "generated/pendulum.rs"]
mod pendulum;

#[allow(dead_code, unused_imports, clippy::all)]
#[rustfmt::skip]
#[path = "generated/cartpole.rs"]
mod cartpole;

fn states(n: usize, k: usize, w: f64) -> Vec<Vec<f64>> {
    // deterministic spread of states in [-w, w]^n
    (0..k)
        .map(|i| {
            (0..n)
                .map(|j| w * (((i * 7 + j * 13) % 97) as f64 / 48.0 - 1.0))
                .collect()
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let specs = benchmark_sized_specs();
    for (name, spec) in [("pendulum", &specs[0]), ("cartpole", &specs[2])] {
        let model = synthetic_model(spec);
        let ir = ControllerIr::build(&model, &emit::rust::deterministic_limits()).unwrap();
        let tapes = ControllerTapes::new(&ir, false);
        let mut scratch = tapes.scratch();
        let xs = states(spec.n_state, 64, spec.half_width);
        let mut u = vec![0.0; spec.n_input];
        let mut group = c.benchmark_group(format!("control/{name}"));
        group.bench_function("in-tool tape", |b| {
            let mut k = 0;
            b.iter(|| {
                k = (k + 1) % xs.len();
                tapes.control_with(black_box(&xs[k]), &mut scratch, &mut u);
                black_box(u[0])
            })
        });
        match name {
            "pendulum" => {
                let xa: Vec<[f64; 2]> = xs.iter().map(|x| [x[0], x[1]]).collect();
                group.bench_function("generated crate", |b| {
                    let mut k = 0;
                    b.iter(|| {
                        k = (k + 1) % xa.len();
                        black_box(pendulum::control(black_box(&xa[k])))
                    })
                });
            }
            _ => {
                let xa: Vec<[f64; 4]> = xs.iter().map(|x| [x[0], x[1], x[2], x[3]]).collect();
                group.bench_function("generated crate", |b| {
                    let mut k = 0;
                    b.iter(|| {
                        k = (k + 1) % xa.len();
                        black_box(cartpole::control(black_box(&xa[k])))
                    })
                });
            }
        }
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
