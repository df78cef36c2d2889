//! The example plants a new user would write (`examples/systems/`, physics
//! only or data only): every spec passes `check-spec`, none carries a tuned
//! `[network]`, `[loss]` or `[training]` table unless it says why, and one
//! (wing rock, unstable origin, quadratic drag `|p|·p`) runs end to end with a
//! small budget: model, certificate, crate and report written, the exit
//! status following the closed-loop verdict, and `koopcert check` confirming
//! what the run certified.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn koopcert(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_koopcert"))
        .args(args)
        .output()
        .expect("binary runs")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn p(path: &Path) -> &str {
    path.to_str().expect("utf-8 path")
}

fn systems() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/systems")
}

/// `koopcert run` of an example spec with a small budget (20 epochs, one
/// round, 20,000 boxes, 5 random starts, one prover thread) into `out`.
fn run_small(spec: &str, out: &Path) -> Output {
    koopcert(&[
        "run",
        p(&systems().join(spec)),
        "--out",
        p(out),
        "--epochs",
        "20",
        "--round-epochs",
        "5",
        "--max-rounds",
        "1",
        "--max-boxes",
        "20000",
        "--samples",
        "5",
        "--threads",
        "1",
    ])
}

/// The certificate a run wrote into `out/cert`.
fn certificate(out: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(out.join("cert/certificate.json")).unwrap()).unwrap()
}

/// [`run_small`] that must succeed with the closed loop proved: its stdout,
/// stderr and certificate.
fn run_small_proved(spec: &str, out: &Path) -> (String, String, serde_json::Value) {
    let o = run_small(spec, out);
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    assert!(o.status.success(), "{stdout}\n{stderr}");
    let cert = certificate(out);
    assert_eq!(cert["closed_loop"]["verdict"], "proved", "{stdout}");
    (stdout, stderr, cert)
}

/// The numbers of the emitted crate's array constant `name` (`pub const
/// NAME: [f64; K] = [a, b, …];`).
fn crate_constant(lib: &str, name: &str) -> Vec<f64> {
    let line = lib
        .lines()
        .find(|l| l.starts_with(&format!("pub const {name}:")))
        .unwrap_or_else(|| panic!("the crate has no {name}"));
    line[line.find("= [").unwrap() + 3..line.rfind(']').unwrap()]
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect()
}

/// `koopcert check` of the run's certificate confirms its closed-loop result.
fn assert_check_confirms(out: &Path) {
    let o = koopcert(&["check", p(&out.join("cert"))]);
    let checked = text(&o.stdout);
    assert!(o.status.success(), "{checked}\n{}", text(&o.stderr));
    assert!(
        checked.contains("closed-loop result             confirmed"),
        "{checked}"
    );
}

/// The plants that are not paper benchmarks (written with the physics or the data only).
const NEW_PLANTS: [&str; 22] = [
    "chemostat",
    "predator_prey_harvest",
    "ball_beam",
    "two_link_arm",
    "smib",
    "heater",
    "rigid_body",
    "tank1",
    "boost_converter",
    "coupled_tanks",
    "maglev",
    "maglev_gap",
    "cstr",
    "accel_pendulum",
    "lorenz_ctrl",
    "inverted_pendulum_friction",
    "duffing_saddle",
    "motor_pendulum",
    "wing_rock",
    "spring_drag_logged",
    "arm_coulomb",
    "weir_tanks",
];

#[test]
fn every_example_spec_passes_check_spec_and_new_plants_have_no_tuned_tables() {
    let mut specs: Vec<PathBuf> = std::fs::read_dir(systems())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    specs.sort();
    assert!(specs.len() >= 10, "{specs:?}");
    for spec in &specs {
        let o = koopcert(&["check-spec", p(spec)]);
        assert!(
            o.status.success(),
            "{}: {}",
            spec.display(),
            text(&o.stderr)
        );
    }
    for name in NEW_PLANTS {
        let src = std::fs::read_to_string(systems().join(format!("{name}.toml"))).unwrap();
        for table in ["[network]", "[loss]", "[training]"] {
            assert!(
                !src.lines().any(|l| l.trim_start().starts_with(table)),
                "{name} has a {table} table"
            );
        }
    }
    // the data-only plant: no f, g or X, its logs next to it
    let o = koopcert(&["check-spec", p(&systems().join("spring_drag_logged.toml"))]);
    let out = text(&o.stdout);
    assert!(
        out.contains("dynamics  not given: a data-only system"),
        "{out}"
    );
    assert!(out.contains("X         from the data's range"), "{out}");
}

#[test]
fn wing_rock_runs_end_to_end_with_a_small_budget() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = run_small("wing_rock.toml", &out);
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    // the Riccati origin term needs the plant's linearisation at 0, which
    // the drag term |p|·p once made NaN (the derivative of abs)
    assert!(stderr.contains("clf_origin riccati"), "{stderr}");
    // and the run says which Riccati weights the sampled plant chose
    assert!(
        stderr.contains("CLF origin term: Riccati weights Q = "),
        "{stderr}"
    );
    let code = o.status.code();
    assert!(
        matches!(code, Some(0) | Some(2) | Some(3)),
        "{stdout}\n{stderr}"
    );
    for f in [
        "model.json",
        "cert/certificate.json",
        "report.md",
        "controller/Cargo.toml",
    ] {
        assert!(out.join(f).exists(), "{f} missing:\n{stdout}\n{stderr}");
    }
    let cert = certificate(&out);
    let closed = cert["closed_loop"]["verdict"]
        .as_str()
        .expect("a closed-loop section");
    // after the loop the best trained round's CLF is searched with its
    // learned term scaled by the four scales in order, until the sweep's
    // time share is spent (then the run says so), and a scaled CLF is
    // shipped exactly when the run says it replaces the trained round
    let scales = ["0.8409", "0.7071", "0.5000", "0.2500"];
    let tried = scales
        .iter()
        .take_while(|s| {
            stderr.contains(&format!(
                "CLF with its learned term scaled by s = {s}: closed loop "
            ))
        })
        .count();
    if tried < scales.len() {
        let stop = format!("learned-term sweep stopped before s = {}", scales[tried]);
        assert!(stderr.contains(&stop), "{stop:?} not in\n{stderr}");
    }
    for s in &scales[tried..] {
        assert!(
            !stderr.contains(&format!("learned term scaled by s = {s}: closed")),
            "s = {s} searched after the sweep stopped:\n{stderr}"
        );
    }
    let model: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("model.json")).unwrap()).unwrap();
    let shipped_scale = model["metrics"]["clf_learned_term_scale"].as_f64();
    assert_eq!(
        shipped_scale.is_some(),
        stderr.contains("it replaces the trained round"),
        "{stderr}"
    );
    if let Some(s) = shipped_scale {
        assert!(
            [0.5f64.powf(0.25), 0.5f64.sqrt(), 0.5, 0.25]
                .iter()
                .any(|t| (s - t).abs() < 1e-12),
            "scale {s}"
        );
    }
    // the exit status follows the closed-loop verdict (the headline)
    let expected = match code {
        Some(0) => "proved",
        Some(2) => "counterexample",
        _ => "unknown",
    };
    assert_eq!(closed, expected, "{stdout}");
    // report.md leads with the closed-loop certificate (the headline), its
    // verdict the run's, and the lifted-model one comes after it
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let headline = md
        .find("## Closed-loop certificate on the true plant (the headline)\n")
        .unwrap_or_else(|| panic!("no closed-loop headline in report.md:\n{md}"));
    let lifted = md
        .find("## Lifted-model certificate (the paper's claim, a step)\n")
        .unwrap_or_else(|| panic!("no lifted-model section in report.md:\n{md}"));
    assert_eq!(md.find("\n## "), Some(headline - 1), "{md}");
    assert!(headline < lifted, "{md}");
    assert!(
        md[headline..lifted].contains(&format!("- verdict: **{closed}**")),
        "{md}"
    );
    // ... and keeps the CEGIS rounds the terminal printed: one table row per
    // round line, then why the loop ended, as the terminal said it
    let round_lines = stderr.lines().filter(|l| l.starts_with("round ")).count();
    let table = md
        .split("### CEGIS rounds\n")
        .nth(1)
        .unwrap_or_else(|| panic!("no rounds table in report.md:\n{md}"));
    let rows = table
        .lines()
        .take_while(|l| !l.starts_with("The loop ended"))
        .filter(|l| l.starts_with("| ") && l.as_bytes().get(2).is_some_and(u8::is_ascii_digit))
        .count();
    assert!(
        round_lines >= 1 && rows == round_lines,
        "{round_lines} round lines\n{md}"
    );
    let ended = stderr
        .lines()
        .find_map(|l| l.trim_start().strip_prefix("the loop ended after round "))
        .unwrap_or_else(|| panic!("no loop end in\n{stderr}"));
    assert!(
        table.contains(&format!("The loop ended after round {ended}.")),
        "{ended}\n{md}"
    );
    if closed == "proved" {
        // the terminal summary says how the sampled starts inside Omega_c
        // behave under the hold, with report.md's counts
        let line = stdout
            .lines()
            .find(|l| l.starts_with("closed loop at T (sampled)"))
            .unwrap_or_else(|| panic!("no closed-loop study line in\n{stdout}"));
        let words: Vec<&str> = line.split_whitespace().collect();
        let at = words.iter().position(|w| *w == "of").unwrap();
        let (reached, inside) = (words[at - 1], words[at + 1]);
        let md = std::fs::read_to_string(out.join("report.md")).unwrap();
        let want = format!("sampled starts inside Ω_c: {inside} of 5; ");
        let rest = md
            .split(&want)
            .nth(1)
            .unwrap_or_else(|| panic!("{want:?} not in report.md:\n{md}"));
        assert!(
            rest.contains(&format!("and {reached} enter and stay in Ω_(c_r)")),
            "{line}\n{rest}"
        );
    }
    let o = koopcert(&["check", p(&out.join("cert"))]);
    let checked = text(&o.stdout);
    if closed == "proved" {
        assert!(o.status.success(), "{checked}\n{}", text(&o.stderr));
        assert!(
            checked.contains("closed-loop result             confirmed"),
            "{checked}"
        );
        // every leaf the search left inside Omega_(c_r) unproved is one the
        // checker confirmed below c_r,
        // and each leaf is counted once, under its own status
        let leaves = cert["closed_loop"]["leaves"]
            .as_array()
            .expect("closed-loop leaves");
        for (status, label) in [
            ("sublevel", "  confirmed W < c_r"),
            ("proved", "  re-proved decreasing"),
            ("bounding", "  confirmed W > c"),
        ] {
            let n = leaves.iter().filter(|l| l["status"] == status).count();
            let line = format!("{label:<30} {n}\n");
            assert!(checked.contains(&line), "{line:?} in\n{checked}");
        }
    }
}

/// A spec written around its operating point (`maglev_gap.toml`: the gap h
/// and i² in SI units, `x_eq`, `u_eq`) runs end to end: the run says it
/// works in deviations, the model's X is the spec's X less x_eq, report.md
/// and the crate name the operating point, the crate has `control_plant`,
/// and `koopcert check` re-reads the folder (the model's spec parses back
/// with its operating point).
#[test]
fn maglev_gap_runs_around_its_operating_point() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let o = run_small("maglev_gap.toml", &out);
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    assert!(
        matches!(o.status.code(), Some(0) | Some(2) | Some(3)),
        "{stdout}\n{stderr}"
    );
    assert!(
        stderr.contains("operating point x_eq = [0.01, 0.0], u_eq = [0.49050000000000005]"),
        "{stderr}"
    );
    let model: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("model.json")).unwrap()).unwrap();
    let x_lb: Vec<f64> = serde_json::from_value(model["system"]["x_lb"].clone()).unwrap();
    let x_ub: Vec<f64> = serde_json::from_value(model["system"]["x_ub"].clone()).unwrap();
    assert_eq!(x_lb, vec![0.007 - 0.01, -0.1]);
    assert_eq!(x_ub, vec![0.013 - 0.01, 0.1]);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("Operating point x_eq = [0.01, 0.0]"), "{md}");
    let lib = std::fs::read_to_string(out.join("controller/src/lib.rs")).unwrap();
    assert!(
        lib.contains("pub const STATE_EQ: [f64; N_STATE] = [0.01, 0.0];")
            && lib.contains("pub fn control_plant(x: &[f64; N_STATE]) -> [f64; N_INPUT]"),
        "no operating point in the crate"
    );
    let readme = std::fs::read_to_string(out.join("controller/README.md")).unwrap();
    assert!(
        readme.contains("| operating point | x_eq = [0.01, 0.0]"),
        "{readme}"
    );
    // eval takes the deviation and shows the plant's coordinates beside it
    let o = koopcert(&["eval", p(&out.join("model.json")), "--x", "0.001,0.01"]);
    let shown = text(&o.stdout);
    assert!(o.status.success(), "{shown}{}", text(&o.stderr));
    assert!(
        shown.contains("x_eq + x (plant coords)      1.1e-2, 1e-2"),
        "{shown}"
    );
    if certificate(&out)["closed_loop"]["verdict"] == "proved" {
        assert_check_confirms(&out);
    }
}

/// A plant whose unscaled law chatters under the hold at T (a boost
/// converter at a 10 µs PWM period): the run scales the law, records σ in
/// the certificate and the crate, every sampled start inside Ω_c then
/// arrives, and the checker confirms the scaled certificate.
#[test]
fn boost_converter_gets_a_law_scale_for_its_hold() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let (stdout, stderr, cert) = run_small_proved("boost_converter.toml", &out);
    let cl = &cert["closed_loop"];
    let sigma = cl["law_scale"].as_f64().expect("a law scale");
    assert!(sigma < 1.0, "σ = {sigma}");
    assert!(cl["wdot_upper_max"].is_null());
    // the choice's line: σ = 1 brought fewer of the seeded starts
    let line = stderr
        .lines()
        .find(|l| l.contains("law scale σ = ") && l.contains("recorded as law_scale"))
        .expect("the choice's line");
    assert!(line.contains("σ = 1.000: "), "{line}");
    let lib = std::fs::read_to_string(out.join("controller/src/lib.rs")).unwrap();
    assert!(
        lib.contains(&format!("pub const LAW_SCALE: f64 = {sigma:?};"))
            && lib.contains("runtime::lin_sontag_scaled(a, &b, U_BAR, LAW_SCALE)"),
        "the crate does not apply σ = {sigma}"
    );
    assert!(
        !out.join("cert/smt/falsify_closed_loop_dreal.smt2").exists(),
        "the unscaled closed-loop query was written"
    );
    // every sampled start inside Ω_c arrives under the hold (the report's count)
    let at_t = stdout
        .lines()
        .find(|l| l.starts_with("closed loop at T (sampled)"))
        .expect("the sampled-data line");
    let words: Vec<&str> = at_t.split_whitespace().collect();
    let (k, of) = (words[5], words[7]);
    assert_eq!(k, of, "{at_t}");
    assert_check_confirms(&out);
    // eval with the recorded σ gives the crate's law, and differs from σ = 1
    let u_of = |scale: &str| {
        let o = koopcert(&[
            "eval",
            p(&out.join("model.json")),
            "--x",
            "0.05,0.5",
            "--law-scale",
            scale,
        ]);
        assert!(o.status.success(), "{}", text(&o.stderr));
        text(&o.stdout)
            .lines()
            .find(|l| l.starts_with("u ("))
            .map(str::to_string)
            .expect("a u line")
    };
    assert_ne!(u_of(&sigma.to_string()), u_of("1"));
    // without --law-scale, eval and emit read σ from the run's certificate
    // beside the model: the run's law and the run's crate, byte for byte
    let model = out.join("model.json");
    let o = koopcert(&["eval", p(&model), "--x", "0.05,0.5"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stderr).contains(&format!("law scale σ = {sigma} from")),
        "{}",
        text(&o.stderr)
    );
    let u_default = text(&o.stdout)
        .lines()
        .find(|l| l.starts_with("u ("))
        .map(str::to_string);
    assert_eq!(u_default, Some(u_of(&sigma.to_string())));
    let emitted = tmp.path().join("emitted");
    let cert = out.join("cert/certificate.json");
    let o = koopcert(&[
        "emit",
        p(&model),
        "--out",
        p(&emitted),
        "--certificate",
        p(&cert),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert_eq!(
        std::fs::read(emitted.join("src/lib.rs")).unwrap(),
        std::fs::read(out.join("controller/src/lib.rs")).unwrap(),
        "emit of the run's model is not the run's crate"
    );
    // both READMEs lead their certificate summary with the closed-loop
    // certificate, the same lines (the lifted part names the file as given)
    let headline = |readme: &str| {
        let at = readme
            .find("### Closed-loop certificate on the true plant (the headline)")
            .unwrap_or_else(|| panic!("no closed-loop certificate in\n{readme}"));
        let end = readme
            .find("### Lifted-model certificate")
            .expect("a lifted part");
        readme[at..end].to_string()
    };
    let run_readme = std::fs::read_to_string(out.join("controller/README.md")).unwrap();
    let emit_readme = std::fs::read_to_string(emitted.join("README.md")).unwrap();
    assert_eq!(headline(&run_readme), headline(&emit_readme));
    assert!(headline(&run_readme).contains("- verdict: **proved**"));
    // a copy of the model without its run folder: σ = 1
    let alone = tmp.path().join("alone");
    std::fs::create_dir(&alone).unwrap();
    std::fs::copy(&model, alone.join("model.json")).unwrap();
    let o = koopcert(&["eval", p(&alone.join("model.json")), "--x", "0.05,0.5"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let u_alone = text(&o.stdout)
        .lines()
        .find(|l| l.starts_with("u ("))
        .map(str::to_string);
    assert_eq!(u_alone, Some(u_of("1")));
    // an unreadable certificate beside it is an error naming the file
    std::fs::create_dir(alone.join("cert")).unwrap();
    std::fs::write(alone.join("cert/certificate.json"), "{ not json").unwrap();
    let o = koopcert(&["eval", p(&alone.join("model.json")), "--x", "0.05,0.5"]);
    assert!(!o.status.success());
    assert!(
        text(&o.stderr).contains("cert/certificate.json: not a certificate"),
        "{}",
        text(&o.stderr)
    );
    let o = koopcert(&[
        "eval",
        p(&out.join("model.json")),
        "--x",
        "0,0",
        "--law-scale",
        "0",
    ]);
    assert!(!o.status.success() && text(&o.stderr).contains("--law-scale 0"));
}

/// Two pumps on two coupled tanks, written in SI units in plant coordinates
/// (levels ~0.1 m, flows ~1e-5 m³/s, square roots in f): with a small
/// budget the run certifies the closed loop on the true plant, `check`
/// confirms it, and the crate has two inputs about the operating point the
/// physics gives.
#[test]
fn coupled_tanks_with_two_pumps_are_certified_from_their_physics() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let (stdout, _, cert) = run_small_proved("coupled_tanks.toml", &out);
    let cl = &cert["closed_loop"];
    assert!(
        cl["certified_roa_percent"].as_f64().unwrap() > 10.0,
        "{}",
        cl["certified_roa_percent"]
    );
    let lib = std::fs::read_to_string(out.join("controller/src/lib.rs")).unwrap();
    assert!(
        lib.contains("pub const N_INPUT: usize = 2;"),
        "not two inputs"
    );
    // u_eq = (a sqrt(2 g h1_0), a (sqrt(2 g h2_0) - sqrt(2 g h1_0))), from the spec's numbers
    let (a, g) = (1.78e-5_f64, 9.81_f64);
    let u1 = a * (2.0 * g * 0.10_f64).sqrt();
    let u2 = a * (2.0 * g * 0.20_f64).sqrt() - u1;
    let nums = crate_constant(&lib, "INPUT_EQ");
    assert!(
        (nums[0] - u1).abs() < 1e-12 * u1 && (nums[1] - u2).abs() < 1e-12 * u1,
        "{nums:?}"
    );
    let at_t = stdout
        .lines()
        .find(|l| l.starts_with("closed loop at T (sampled)"))
        .expect("the sampled-data line");
    let words: Vec<&str> = at_t.split_whitespace().collect();
    assert_eq!(words[5], words[7], "{at_t}");
    assert_check_confirms(&out);
}

/// A power-system plant written from the textbook swing equation, about its
/// operating angle δ₀ = asin(P_m X_l / (E V)) with X's bounds written as
/// expressions over δ₀ (`"delta0 - 0.8"`) and states whose scales differ by
/// 80×. Such a run once failed at its very end, reading its own model back
/// (the model file's spec check wanted numbers for `x_lb`): this runs the
/// whole pipeline on it and re-checks the certificate from the files.
#[test]
fn smib_swing_equation_is_certified_about_its_operating_angle() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let (_, _, cert) = run_small_proved("smib.toml", &out);
    let cl = &cert["closed_loop"];
    let roa = cl["certified_roa_percent"].as_f64().unwrap();
    assert!(roa > 10.0, "{roa}");
    // X in deviations: δ ∈ δ₀ ± 0.8 becomes ±0.8 (to rounding)
    let x_lb = cert["region"]["x_lb"].as_array().unwrap();
    assert!((x_lb[0].as_f64().unwrap() + 0.8).abs() < 1e-12, "{x_lb:?}");
    let lib = std::fs::read_to_string(out.join("controller/src/lib.rs")).unwrap();
    let eq = crate_constant(&lib, "STATE_EQ");
    let want = (0.8_f64 * 0.6 / 1.1).asin();
    assert!((eq[0] - want).abs() < 1e-15, "{eq:?}: want {want}");
    assert_check_confirms(&out);
}

/// The heater (radiation losses, a heater that cannot cool) is a plant whose
/// Riccati quadratic with weights above Bryson's (Q = 10 I, from the wider
/// search) certifies more than the trained CLF: the run ships that candidate,
/// records its weights and the round of its Φ in `model.json`, the
/// certificate's level is the candidate's, and `koopcert check` re-proves it.
#[test]
fn heater_ships_the_raised_weight_quadratic_when_it_certifies_more() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("out");
    let (_, stderr, cert) = run_small_proved("heater.toml", &out);
    let line = stderr
        .lines()
        .find(|l| l.contains("Φ with its learned term off and Riccati weights"))
        .unwrap_or_else(|| panic!("no raised-weight candidate searched:\n{stderr}"));
    assert!(line.contains("Q = diag(1.0e1, 1.0e1)"), "{line}");
    assert!(
        stderr.contains("with the raised-weight quadratic certifies"),
        "{stderr}"
    );
    // the candidate's own search result is the shipped level
    let roa_of = |l: &str| -> f64 {
        let at = l.rfind("ROA=").expect("a ROA") + 4;
        l[at..l[at..].find('%').unwrap() + at].parse().unwrap()
    };
    let shipped = cert["closed_loop"]["certified_roa_percent"]
        .as_f64()
        .unwrap();
    assert!(
        (roa_of(line) - shipped).abs() < 0.005,
        "{line} vs {shipped}"
    );
    let model: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("model.json")).unwrap()).unwrap();
    let metrics = &model["metrics"];
    for i in 0..2 {
        assert_eq!(metrics[format!("clf_origin_log10_q_{i}")], 1.0, "{metrics}");
    }
    assert!(
        metrics["clf_learned_term_off_round"].is_number(),
        "{metrics}"
    );
    assert!(metrics.get("clf_learned_term_scale").is_none(), "{metrics}");
    // report.md's rounds table says which model was shipped
    let k = metrics["clf_learned_term_off_round"].as_f64().unwrap() as usize;
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains(&format!(
            "Shipped: round {k}'s Φ with the raised-weight quadratic (the CLF's learned term off, \
             Riccati weights log10 Q = \\[1, 1\\])."
        )),
        "{md}"
    );
    assert_check_confirms(&out);
}
