//! Shared harness of the generated-crate tests: emit a crate for a
//! benchmark-sized synthetic model, build it offline, run its own test and a
//! driver binary, and compare with the in-tool evaluator.

#![allow(clippy::needless_range_loop)]

use std::path::Path;
use std::process::Command;

use emit::rust::{generate, ControllerIr, ControllerTapes, EmitOptions, MathLib};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

const DRIVER: &str = r#"
use std::io::{BufRead, Write};
fn main() {
    let path = std::env::args().nth(1).unwrap();
    let file = std::io::BufReader::new(std::fs::File::open(path).unwrap());
    let mut out = std::io::BufWriter::new(std::io::stdout());
    for line in file.lines() {
        let line = line.unwrap();
        let v: Vec<f64> = line.split_whitespace().map(|h| f64::from_bits(u64::from_str_radix(h, 16).unwrap())).collect();
        let mut x = [0.0; LIB::N_STATE];
        x.copy_from_slice(&v);
        let u = LIB::control(&x);
        let z = LIB::lift(&x);
        let mut fields: Vec<f64> = u.to_vec();
        fields.push(LIB::clf(&x));
        fields.extend_from_slice(&z);
        let s: Vec<String> = fields.iter().map(|f| format!("{:016x}", f.to_bits())).collect();
        writeln!(out, "{}", s.join(" ")).unwrap();
    }
}
"#;

fn cargo(dir: &Path, args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO"))
        .args(args)
        .arg("--offline")
        .current_dir(dir)
        .env("CARGO_TARGET_DIR", dir.join("target"))
        .env_remove("RUSTFLAGS")
        .output()
        .expect("run cargo");
    let text =
        String::from_utf8_lossy(&out.stderr).into_owned() + &String::from_utf8_lossy(&out.stdout);
    (out.status.success(), text)
}

fn rel_err(got: f64, want: f64) -> f64 {
    if got == want {
        0.0
    } else {
        (got - want).abs() / want.abs().max(f64::MIN_POSITIVE)
    }
}

/// Emit, build and compare one benchmark-sized model on `samples` random states.
pub fn check_spec(spec: &test_support::SyntheticSpec, saturate: bool, samples: usize) {
    check_spec_at(spec, saturate, samples, None)
}

/// [`check_spec`] with an operating point: the crate then also has
/// `control_plant`, which its own third test checks against the recorded
/// pairs shifted by the operating point.
pub fn check_spec_at(
    spec: &test_support::SyntheticSpec,
    saturate: bool,
    samples: usize,
    operating_point: Option<symbolic::plant::OperatingPoint>,
) {
    check_spec_with(spec, saturate, samples, operating_point, None)
}

/// [`check_spec_at`] with the law's scale σ (`EmitOptions::law_scale`): the
/// crate must then have `LAW_SCALE` and agree with the in-tool evaluator of
/// the same σ, and its controls must differ from those of σ = 1 (so a crate
/// that ignored σ would fail).
pub fn check_spec_with(
    spec: &test_support::SyntheticSpec,
    saturate: bool,
    samples: usize,
    operating_point: Option<symbolic::plant::OperatingPoint>,
    law_scale: Option<f64>,
) {
    let model = test_support::synthetic_model(spec);
    let crate_tests = if operating_point.is_some() { 3 } else { 2 };
    let opts = EmitOptions {
        saturate,
        source_name: format!("{}.json", spec.name),
        operating_point,
        law_scale,
        ..Default::default()
    };
    let krate = generate(&model, &opts).expect("generate");
    let tmp = tempfile::tempdir().unwrap();
    krate.write_to(tmp.path()).unwrap();
    let lib = krate.file("src/lib.rs").unwrap();
    assert!(lib.starts_with("//! @generated"), "header");
    assert!(lib.contains("#![no_std]") && lib.contains("#![deny(warnings)]"));
    assert_eq!(
        lib.contains("pub fn control_plant(x: &[f64; N_STATE]) -> [f64; N_INPUT]"),
        crate_tests == 3,
        "control_plant exactly with an operating point"
    );
    assert_eq!(
        lib.contains("pub const LAW_SCALE: f64"),
        law_scale.is_some(),
        "LAW_SCALE exactly with a law scale"
    );

    // the crate itself: builds without warnings, and its recorded-pairs test passes
    let (ok, log) = cargo(tmp.path(), &["test"]);
    assert!(
        ok && log.contains(&format!("test result: ok. {crate_tests} passed")),
        "{}: crate tests failed:\n{log}",
        spec.name
    );

    // a driver binary against the generated library
    let bin = tmp.path().join("src/bin");
    std::fs::create_dir_all(&bin).unwrap();
    std::fs::write(
        bin.join("driver.rs"),
        DRIVER.replace("LIB", &krate.lib_name),
    )
    .unwrap();
    let (ok, log) = cargo(tmp.path(), &["build", "--release"]);
    assert!(
        ok,
        "{}: release build (library + driver) failed:\n{log}",
        spec.name
    );
    assert!(!log.contains("warning"), "{}: warnings:\n{log}", spec.name);

    let ir = ControllerIr::build(&model, &emit::rust::deterministic_limits()).unwrap();
    let sigma = law_scale.unwrap_or(1.0);
    let tapes = ControllerTapes::new(&ir, saturate).with_law_scale(sigma);
    let std_tapes = ControllerTapes::with_math(&ir, saturate, MathLib::Std).with_law_scale(sigma);
    let unscaled = ControllerTapes::new(&ir, saturate);
    let mut differs_from_unscaled = 0usize;
    let mut rng = ChaCha8Rng::seed_from_u64(2024);
    let xs: Vec<Vec<f64>> = (0..samples)
        .map(|_| {
            (0..spec.n_state)
                .map(|i| rng.random_range(model.system.x_lb[i]..model.system.x_ub[i]))
                .collect()
        })
        .collect();
    let input: String = xs
        .iter()
        .map(|x| {
            x.iter()
                .map(|v| format!("{:016x}", v.to_bits()))
                .collect::<Vec<_>>()
                .join(" ")
                + "\n"
        })
        .collect();
    let input_path = tmp.path().join("states.txt");
    std::fs::write(&input_path, input).unwrap();
    let out = Command::new(tmp.path().join("target/release/driver"))
        .arg(&input_path)
        .output()
        .unwrap();
    assert!(out.status.success(), "driver failed");
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), samples);
    let (mut worst_u, mut worst_v, mut worst_z) = (0.0f64, 0.0f64, 0.0f64);
    let mut max_u = 0.0f64;
    let mut worst_std = 0.0f64;
    let mut std_within = 0usize;
    for (x, line) in xs.iter().zip(lines) {
        let got: Vec<f64> = line
            .split(' ')
            .map(|h| f64::from_bits(u64::from_str_radix(h, 16).unwrap()))
            .collect();
        let want = tapes.eval(x);
        let m = spec.n_input;
        differs_from_unscaled += usize::from(unscaled.eval(x).u != want.u);
        // relative to the control's size (per state, max-norm)
        let scale = want
            .u
            .iter()
            .fold(0.0f64, |s, v| s.max(v.abs()))
            .max(f64::MIN_POSITIVE);
        for i in 0..m {
            worst_u = worst_u.max((got[i] - want.u[i]).abs() / scale);
        }
        max_u = max_u.max(scale);
        // independent reference: the same IR with std's tanh/exp/... (glibc)
        let reference = std_tapes.eval(x);
        let mut d = 0.0f64;
        for i in 0..m {
            d = d.max((got[i] - reference.u[i]).abs() / scale);
        }
        worst_std = worst_std.max(d);
        std_within += usize::from(d <= 1e-12);
        worst_v = worst_v.max(rel_err(got[m], want.v));
        let zs = want
            .z
            .iter()
            .fold(0.0f64, |s, v| s.max(v.abs()))
            .max(f64::MIN_POSITIVE);
        for (g, w) in got[m + 1..].iter().zip(&want.z) {
            worst_z = worst_z.max((g - w).abs() / zs);
        }
    }
    println!(
        "{} (n={}, m={}, N={}, saturate={saturate}): {samples} states, max rel. diff u {worst_u:.2e}, V {worst_v:.2e}, z {worst_z:.2e} (max |u| {max_u:.3e}); vs std math: max {worst_std:.2e}, {std_within} of {samples} within 1e-12; lib.rs {} bytes",
        spec.name, spec.n_state, spec.n_input, spec.n_lifted, lib.len()
    );
    assert!(
        worst_std <= 1e-9,
        "{}: {worst_std:e} from the std-math reference",
        spec.name
    );
    assert!(
        worst_u <= 1e-12 && worst_v <= 1e-12 && worst_z <= 1e-12,
        "{}: u {worst_u:e} V {worst_v:e} z {worst_z:e}",
        spec.name
    );
    if sigma != 1.0 {
        assert!(
            differs_from_unscaled > samples / 2,
            "{}: σ = {sigma} changed u at only {differs_from_unscaled} of {samples} states",
            spec.name
        );
    }
}
