//! Diagnostic: enclosure widths of the condition roots on shrinking boxes
//! around a point. `cargo run --release -p koopcert-verify --example enclosure -- model.json x1 x2 ...`

use symbolic::Interval;
use verify::conditions::{CONDITION_NAMES, NUM_CONDITIONS};
use verify::Conditions;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let (model, _) = koopcert_io::load_model(std::path::Path::new(&args[1])).expect("model");
    let x: Vec<f64> = args[2..]
        .iter()
        .map(|s| s.parse().expect("number"))
        .collect();
    let c = Conditions::build(&model, true);
    println!(
        "tape: {} value, {} gradient instructions",
        c.value_tape.len(),
        c.grad_tape.len()
    );
    println!("values at x: {:?}", c.values(&x));
    let n = x.len();
    for k in 1..12 {
        let w = 2f64.powi(-k);
        let b: Vec<Interval> = x
            .iter()
            .map(|&v| Interval::new(v - w / 2.0, v + w / 2.0))
            .collect();
        let f = c.value_tape.eval_interval(&b);
        let g = c.grad_tape.eval_interval(&b);
        let p: Vec<Interval> = x.iter().map(|&v| Interval::point(v)).collect();
        let fc = c.value_tape.eval_interval(&p);
        let mut line = format!("w=2^-{k:<2}");
        for j in 0..NUM_CONDITIONS {
            let mut mv = fc[j];
            for i in 0..n {
                mv = mv + g[j * n + i] * (b[i] - Interval::point(x[i]));
            }
            line += &format!(
                " | {}: nat [{:.2e},{:.2e}] mv [{:.2e},{:.2e}] grad0 [{:.1e},{:.1e}]",
                CONDITION_NAMES[j],
                f[j].lo,
                f[j].hi,
                mv.lo,
                mv.hi,
                g[j * n].lo,
                g[j * n].hi
            );
        }
        println!("{line}");
    }
}
