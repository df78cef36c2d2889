//! Batched tape evaluation against per-point graph evaluation on a 2×32
//! tanh network (the cart-pole/HCW size of docs/method.md): V, a and b of an MLP
//! CLF over N = 8 lifted variables.
//!
//! `cargo bench -p koopcert-symbolic --bench tape`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use symbolic::nn::{Activation, Clf, ClfTerms, Dense, LiftedModel, Mlp};
use symbolic::Tape;

fn mlp(rng: &mut ChaCha8Rng, sizes: &[usize]) -> Mlp {
    let layers = sizes
        .windows(2)
        .enumerate()
        .map(|(k, w)| {
            let s = 1.0 / (w[0] as f64).sqrt();
            Dense {
                weight: (0..w[1])
                    .map(|_| (0..w[0]).map(|_| rng.random_range(-s..s)).collect())
                    .collect(),
                bias: (0..w[1]).map(|_| rng.random_range(-0.5..0.5)).collect(),
                activation: if k + 2 == sizes.len() {
                    Activation::Linear
                } else {
                    Activation::Tanh
                },
            }
        })
        .collect();
    Mlp { layers }
}

fn bench(c: &mut Criterion) {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let nz = 8;
    let clf = Clf::Mlp {
        net: mlp(&mut rng, &[nz, 32, 32, 1]),
    };
    let mat = |rng: &mut ChaCha8Rng| -> Vec<Vec<f64>> {
        (0..nz)
            .map(|_| (0..nz).map(|_| rng.random_range(-0.01..0.01)).collect())
            .collect()
    };
    let lifted = LiftedModel {
        c: Vec::new(),
        k_d: mat(&mut rng),
        b: vec![mat(&mut rng), mat(&mut rng)],
        t: 0.005,
    };
    let terms = ClfTerms::build(&clf, &lifted);
    let roots = [terms.v, terms.a, terms.b[0], terms.b[1]];
    let tape = Tape::new(&terms.graph, &roots);
    eprintln!("tape: {} instructions, {} outputs", tape.len(), roots.len());
    let mut group = c.benchmark_group("clf_2x32");
    for n_pts in [64usize, 1024] {
        let xs: Vec<f64> = (0..n_pts * nz)
            .map(|_| rng.random_range(-1.0..1.0))
            .collect();
        group.throughput(Throughput::Elements(n_pts as u64));
        group.bench_with_input(BenchmarkId::new("tape_eval_batch", n_pts), &xs, |b, xs| {
            b.iter(|| tape.eval_batch(std::hint::black_box(xs), nz))
        });
        group.bench_with_input(
            BenchmarkId::new("tape_eval_with_per_point", n_pts),
            &xs,
            |b, xs| {
                let mut scratch = tape.scratch();
                let mut out = vec![0.0; roots.len()];
                b.iter(|| {
                    let mut acc = 0.0;
                    for x in xs.chunks_exact(nz) {
                        tape.eval_with(std::hint::black_box(x), &mut scratch, &mut out);
                        acc += out[0];
                    }
                    acc
                })
            },
        );
        group.bench_with_input(
            BenchmarkId::new("graph_eval_per_point", n_pts),
            &xs,
            |b, xs| {
                b.iter(|| {
                    let mut acc = 0.0;
                    for x in xs.chunks_exact(nz) {
                        acc += terms.graph.eval(&roots, std::hint::black_box(x))[0];
                    }
                    acc
                })
            },
        );
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
