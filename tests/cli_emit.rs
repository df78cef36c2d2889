//! `koopcert emit` end to end, the closed-loop controller against the
//! writer's evaluator, and the closed-loop simulate / report artefacts.

use std::path::Path;
use std::process::Command;

use emit::rust::{ControllerIr, ControllerTapes};
use frontend::closed_loop::{sample_states, Controller};
use test_support::{benchmark_sized_specs, synthetic_model};

fn koopcert(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_koopcert"))
        .args(args)
        .output()
        .expect("run koopcert");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned() + &String::from_utf8_lossy(&out.stderr),
    )
}

fn pendulum_model() -> symbolic::model::Model {
    let mut m = synthetic_model(&benchmark_sized_specs()[0]);
    m.system.spec_toml = frontend::spec::builtin_source("pendulum")
        .expect("builtin pendulum")
        .to_string();
    let spec =
        frontend::spec::SystemSpec::from_toml_str(&m.system.spec_toml, "builtin:pendulum").unwrap();
    // the whole summary from the spec: the loaders check that they agree
    m.system = spec.summary();
    m
}

fn write_model(dir: &Path, m: &symbolic::model::Model) -> std::path::PathBuf {
    let p = dir.join("model.json");
    std::fs::write(
        &p,
        serde_json::to_string(&koopcert_io::model::ModelFile::from(m)).unwrap(),
    )
    .unwrap();
    p
}

#[test]
fn closed_loop_controller_equals_the_writers_evaluator_bit_for_bit() {
    for spec in benchmark_sized_specs() {
        let model = synthetic_model(&spec);
        for saturate in [false, true] {
            let ctrl = Controller::from_model(&model, saturate).unwrap();
            let ir = ControllerIr::build(&model, &emit::rust::deterministic_limits()).unwrap();
            let tapes = ControllerTapes::new(&ir, saturate);
            for x in sample_states(&model.system.x_lb, &model.system.x_ub, 500, 3) {
                let (u, v) = ctrl.eval(&x);
                let e = tapes.eval(&x);
                assert_eq!(u, e.u, "{} at {x:?}", spec.name);
                assert_eq!(v.to_bits(), e.v.to_bits());
            }
        }
    }
}

#[test]
fn emit_writes_a_crate_with_the_certificate_summary() {
    let tmp = tempfile::tempdir().unwrap();
    let model = write_model(tmp.path(), &pendulum_model());
    let cert = tmp.path().join("certificate.json");
    std::fs::write(
        &cert,
        r#"{"verdict": "proved", "r": 0.1, "solver": "builtin"}"#,
    )
    .unwrap();
    let out = tmp.path().join("controller");
    let (ok, log) = koopcert(&[
        "emit",
        model.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--certificate",
        cert.to_str().unwrap(),
    ]);
    assert!(ok, "{log}");
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    assert!(
        readme.contains("verdict: **proved**") && readme.contains("- solver: builtin"),
        "{readme}"
    );
    let lib = std::fs::read_to_string(out.join("src/lib.rs")).unwrap();
    assert!(lib.contains("pub fn control(x: &[f64; N_STATE]) -> [f64; N_INPUT]"));
    // a second emission gives the same bytes
    let out2 = tmp.path().join("controller2");
    let (ok, log) = koopcert(&[
        "emit",
        model.to_str().unwrap(),
        "--out",
        out2.to_str().unwrap(),
        "--certificate",
        cert.to_str().unwrap(),
    ]);
    assert!(ok, "{log}");
    for f in ["Cargo.toml", "README.md", "src/lib.rs", "src/runtime.rs"] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(out2.join(f)).unwrap(),
            "{f}"
        );
    }
    // a broken model is an error naming the file
    let bad = tmp.path().join("bad.json");
    std::fs::write(&bad, "{}").unwrap();
    let (ok, log) = koopcert(&[
        "emit",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok && log.contains("bad.json"), "{log}");
}

#[test]
fn simulate_without_out_prints_the_same_summary_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let model = write_model(tmp.path(), &pendulum_model());
    let csv = tmp.path().join("cl.csv");
    let summary = |out: Option<&std::path::Path>| {
        let mut args = vec![
            "simulate",
            "pendulum",
            "--controller",
            model.to_str().unwrap(),
            "--steps",
            "300",
            "--samples",
            "70",
            "--saturate",
        ];
        if let Some(o) = out {
            args.extend(["--out", o.to_str().unwrap()]);
        }
        let (ok, log) = koopcert(&args);
        assert!(ok, "{log}");
        log.lines()
            .find(|l| l.starts_with("closed loop of"))
            .unwrap_or_else(|| panic!("no summary line: {log}"))
            .to_string()
    };
    // 70 starts without --out: the batched summaries; with --out: every run
    // kept and written. The same summary line either way.
    let batched = summary(None);
    assert!(!csv.exists());
    let full = summary(Some(&csv));
    assert_eq!(batched, full);
    assert!(batched.contains("runs converged"), "{batched}");
    assert_eq!(
        std::fs::read_to_string(&csv).unwrap().lines().count(),
        1 + 70 * 301
    );
    // the open loop still needs --out
    let (ok, log) = koopcert(&["simulate", "pendulum", "--x0", "0.1,0", "--steps", "5"]);
    assert!(!ok && log.contains("--out"), "{log}");
}

#[test]
fn simulate_with_controller_reports_and_plots() {
    let tmp = tempfile::tempdir().unwrap();
    let model = write_model(tmp.path(), &pendulum_model());
    let csv = tmp.path().join("cl.csv");
    let plots = tmp.path().join("plots");
    let (ok, log) = koopcert(&[
        "simulate",
        "pendulum",
        "--controller",
        model.to_str().unwrap(),
        "--steps",
        "400",
        "--samples",
        "12",
        "--out",
        csv.to_str().unwrap(),
        "--plots",
        plots.to_str().unwrap(),
    ]);
    assert!(ok, "{log}");
    assert!(
        log.contains("runs converged") && log.contains("max |u|"),
        "{log}"
    );
    let text = std::fs::read_to_string(&csv).unwrap();
    assert_eq!(
        text.lines().count(),
        1 + 12 * 401,
        "12 trajectories of 401 states"
    );
    for f in ["closed_loop_states", "closed_loop_inputs", "phase_portrait"] {
        let png = std::fs::read(plots.join(format!("{f}.png"))).unwrap();
        assert_eq!(&png[1..4], b"PNG");
        let svg = std::fs::read_to_string(plots.join(format!("{f}.svg"))).unwrap();
        assert!(
            svg.contains("<svg") && svg.contains("time t [s]") || f == "phase_portrait",
            "{f}"
        );
        if f == "phase_portrait" {
            assert!(
                svg.contains("level sets of V") && svg.contains("theta"),
                "legend and axis label"
            );
        }
    }
}

#[test]
fn evil_model_name_cannot_rewrite_the_generated_cargo_toml() {
    // issue 16: a model.json with system.name = `evil"` + newline + `build = "build.rs`
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("ctrl");
    let evil_name = "evil\"\nbuild = \"build.rs";
    let mut m = pendulum_model();
    m.system.name = evil_name.into();
    for agreeing_spec in [false, true] {
        if agreeing_spec {
            // the spec text says the same: still not a valid system name
            m.system.spec_toml = m.system.spec_toml.replace(
                "name = \"pendulum\"",
                "name = \"evil\\\"\\nbuild = \\\"build.rs\"",
            );
            assert!(m.system.spec_toml.contains("build.rs"));
        }
        let evil = tmp.path().join("evil.json");
        std::fs::write(
            &evil,
            serde_json::to_string(&koopcert_io::model::ModelFile::from(&m)).unwrap(),
        )
        .unwrap();
        let (ok, log) = koopcert(&[
            "emit",
            evil.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(!ok, "{log}");
        assert!(
            log.contains("evil.json") && log.contains("system.name"),
            "the error names the file and the field: {log}"
        );
        assert!(!out.join("Cargo.toml").exists(), "nothing is written");
    }
}

#[test]
fn hostile_certificate_text_adds_no_readme_structure() {
    let tmp = tempfile::tempdir().unwrap();
    let model = write_model(tmp.path(), &pendulum_model());
    let cert = tmp.path().join("certificate.json");
    std::fs::write(
        &cert,
        r#"{"verdict": "proved**\n# pwned", "claim": "x\n[dependencies]\nevil = 1",
            "`k`\n- injected": "v | w", "note": "<!-- ``` <script>"}"#,
    )
    .unwrap();
    let out = tmp.path().join("ctrl");
    let (ok, log) = koopcert(&[
        "emit",
        model.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--certificate",
        cert.to_str().unwrap(),
    ]);
    assert!(ok, "{log}");
    let readme = std::fs::read_to_string(out.join("README.md")).unwrap();
    for l in readme.lines() {
        assert!(
            !(l.starts_with("# pwned")
                || l.starts_with("[dependencies]")
                || l.starts_with("- injected")
                || l.starts_with("evil")),
            "injected line {l:?} in\n{readme}"
        );
    }
    // one list item per certificate field, each on its own line
    let items: Vec<&str> = readme.lines().filter(|l| l.starts_with("- ")).collect();
    assert_eq!(items.len(), 4, "{readme}");
    assert_eq!(
        readme.lines().filter(|l| l.starts_with("```")).count(),
        2,
        "only the API block's fences"
    );
    let cargo = std::fs::read_to_string(out.join("Cargo.toml")).unwrap();
    assert!(!cargo.contains("evil"));
}

/// Without `--law`, `simulate` and `emit` run and write what `koopcert run`
/// ships for a spec with f and g: Lin–Sontag on the plant (they once
/// defaulted to unbounded Sontag on the lifted model, whose inputs exceed ū
/// and whose crate's hash is not the certificate's).
#[test]
fn simulate_and_emit_default_to_the_law_a_run_ships() {
    use symbolic::plant::ControlLaw;
    let tmp = tempfile::tempdir().unwrap();
    let m = pendulum_model();
    let model = write_model(tmp.path(), &m);
    let (ok, log) = koopcert(&[
        "simulate",
        "pendulum",
        "--controller",
        model.to_str().unwrap(),
        "--steps",
        "200",
        "--samples",
        "30",
    ]);
    assert!(ok, "{log}");
    let line = log
        .lines()
        .find(|l| l.starts_with("closed loop of"))
        .expect("summary");
    assert!(
        line.contains(ControlLaw::PlantLinSontag.describe()),
        "{line}"
    );
    let max_u: f64 = line
        .split("max |u| = ")
        .nth(1)
        .and_then(|s| s.split(|c: char| c == ';' || c.is_whitespace()).next())
        .expect("max |u|")
        .parse()
        .unwrap();
    assert!(max_u <= m.system.u_bar, "{line}");
    // --saturate still means the lifted model's bounded formula
    let (ok, log) = koopcert(&[
        "simulate",
        "pendulum",
        "--controller",
        model.to_str().unwrap(),
        "--steps",
        "20",
        "--samples",
        "30",
        "--saturate",
    ]);
    assert!(
        ok && log.contains(ControlLaw::LinSontag.describe()),
        "{log}"
    );

    let out = tmp.path().join("controller");
    let (ok, log) = koopcert(&[
        "emit",
        model.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{log}");
    let spec = frontend::closed_loop::spec_of_model(&m).unwrap();
    let art = symbolic::artifact::CompiledArtifact::build(
        &m,
        spec.plant.as_ref(),
        ControlLaw::PlantLinSontag,
    )
    .unwrap();
    let lib = std::fs::read_to_string(out.join("src/lib.rs")).unwrap();
    assert!(
        lib.contains(&format!(
            "pub const ARTIFACT_SHA256: &str = \"{}\";",
            art.sha256()
        )),
        "the crate is not the plant law's artifact"
    );
}
