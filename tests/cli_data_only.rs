//! A data-only system end to end: `koopcert data` on a built-in writes the
//! logs, a spec without f, g and X names them with its `data` key, and
//! `koopcert run` learns and proves the lifted model only: exit status by the
//! lifted verdict, no closed-loop section (the certificate says why, its
//! claim is about the lifted model only), X from the data's range, and the
//! report's held-out evidence (prediction error by region, W along the
//! logged transitions). Commands that need the plant refuse plainly.

use std::path::Path;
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

/// The pendulum's names, T and U; no f, g, x_lb, x_ub.
const SPEC: &str = r#"name = "logged_pendulum"
states = ["theta", "omega"]
inputs = ["u"]
T = 0.005
data = "logs/pendulum.csv"
u_lb = [-2.0]
u_ub = [2.0]
"#;

#[test]
fn run_on_a_data_only_spec_certifies_the_lifted_model_and_reports_the_held_out_evidence() {
    let tmp = tempfile::tempdir().unwrap();
    let logs = tmp.path().join("logs");
    std::fs::create_dir(&logs).unwrap();
    let csv = logs.join("pendulum.csv");
    let o = koopcert(&[
        "data",
        "pendulum",
        "--trajectories",
        "30",
        "--horizon",
        "60",
        "--out",
        p(&csv),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let spec = tmp.path().join("logged.toml");
    std::fs::write(&spec, SPEC).unwrap();

    // check-spec: loads, says what is missing and why that is fine
    let o = koopcert(&["check-spec", p(&spec)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let out = text(&o.stdout);
    for needle in [
        "dynamics  not given: a data-only system",
        "X         from the data's range",
        "clf_origin free",
        "note: clf_origin free, not the koopcert preset's \"riccati\"",
    ] {
        assert!(out.contains(needle), "check-spec lacks {needle:?}:\n{out}");
    }

    // run from another folder: the data path is relative to the spec file
    let dir = tmp.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_koopcert"))
        .current_dir(std::env::temp_dir())
        .args([
            "run",
            p(&spec),
            "--out",
            p(&dir),
            "--epochs",
            "2",
            "--max-rounds",
            "1",
            "--max-boxes",
            "2000",
            "--round-epochs",
            "1",
            "--samples",
            "5",
            "--threads",
            "1",
        ])
        .output()
        .unwrap();
    let (stdout, stderr) = (text(&o.stdout), text(&o.stderr));
    let code = o.status.code();
    assert!(
        matches!(code, Some(0) | Some(2) | Some(3)),
        "{stdout}\n{stderr}"
    );
    let cert: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("cert/certificate.json")).unwrap()).unwrap();
    // the exit status follows the lifted-model verdict
    let expected = match code {
        Some(0) => "proved",
        Some(2) => "counterexample",
        _ => "unknown",
    };
    assert_eq!(cert["verdict"], expected, "{stdout}");
    // no closed-loop section, and the certificate says why and what it claims
    assert!(cert.get("closed_loop").is_none(), "{cert}");
    let why = cert["no_closed_loop"].as_str().unwrap();
    assert!(
        why.contains("no plant (f and g)") && why.contains("logged data"),
        "{why}"
    );
    let claim = cert["claim"].as_str().unwrap();
    assert!(
        claim.starts_with("about the learned lifted model only")
            && claim.contains("not about the true plant"),
        "{claim}"
    );
    // X is the data's range, said on stderr; the riccati default became free
    assert!(
        stderr.contains("warning: x_lb, x_ub not given: X is taken from the data's range"),
        "{stderr}"
    );
    assert!(stderr.contains("note: clf_origin free"), "{stderr}");
    assert!(
        stderr.contains("target: the lifted-model certificate only"),
        "{stderr}"
    );
    assert!(
        stdout.contains("closed-loop certificate      not available"),
        "{stdout}"
    );
    let model: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.join("model.json")).unwrap()).unwrap();
    let lb: Vec<f64> = serde_json::from_value(model["system"]["x_lb"].clone()).unwrap();
    let ub: Vec<f64> = serde_json::from_value(model["system"]["x_ub"].clone()).unwrap();
    assert!(lb
        .iter()
        .zip(&ub)
        .all(|(l, u)| *l <= 0.0 && 0.0 <= *u && l < u));

    // the report: no closed-loop runs, the held-out evidence instead
    let report = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for needle in [
        "X is not given by the spec",
        "A data-only system",
        "no\\_closed\\_loop: no closed-loop certificate",
        "## What the held-out data show",
        "### Held-out prediction error by region",
        "| 0 ≤ ρ ≤ 0.25 |",
        "| 0.75 < ρ ≤ 1 |",
        "-step NRMSE |",
        "### Decrease of W = V∘Φ along held-out logged transitions",
        "| W(x_(k+1)) < W(x_k), measured |",
        "| correlation of predicted and measured ΔW |",
        "| mean abs error of the predicted ΔW |",
        "## Closed loop on the true plant\n\nNot available: the spec gives no plant",
        // the lifted-model certificate is the only one, and named so
        "## Lifted-model certificate\n",
    ] {
        assert!(
            report.contains(needle),
            "report.md lacks {needle:?}:\n{report}"
        );
    }
    assert!(
        !report.contains("## Closed-loop certificate"),
        "a data-only report has no closed-loop certificate:\n{report}"
    );
    // a run that is not proved says why, on its last lines and in the report
    if code != Some(0) {
        assert!(
            stdout.contains("why this run is not proved (docs/diagnosis.md):\n  where: "),
            "{stdout}"
        );
        assert!(
            report.contains("## Why this run is not proved") && report.contains("- where: "),
            "{report}"
        );
        assert!(report.contains("- try: "), "{report}");
    }
    assert!(!dir.join("closed_loop_states.png").exists());
    assert!(dir.join("controller/Cargo.toml").exists());

    // emit: without --law the lifted Lin–Sontag law (no plant to apply the
    // formula to); a plant law is refused, naming the data-only spec
    let model = dir.join("model.json");
    let krate = tmp.path().join("crate");
    let o = koopcert(&["emit", p(&model), "--out", p(&krate)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(
        text(&o.stdout).contains("(lin-sontag law,"),
        "{}",
        text(&o.stdout)
    );
    let o = koopcert(&[
        "emit",
        p(&model),
        "--out",
        p(&krate),
        "--law",
        "plant-lin-sontag",
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        text(&o.stderr).contains("which the spec does not give (data-only spec)"),
        "{}",
        text(&o.stderr)
    );

    // the independent checker says why there is no closed-loop section
    let o = koopcert(&["check", p(&dir.join("cert"))]);
    assert!(
        text(&o.stdout)
            .contains("closed-loop section            absent: no closed-loop certificate"),
        "{}",
        text(&o.stdout)
    );
}

#[test]
fn a_data_only_spec_without_data_and_plant_commands_are_refused_plainly() {
    let tmp = tempfile::tempdir().unwrap();
    let spec = tmp.path().join("nodata.toml");
    std::fs::write(&spec, SPEC.replace("data = \"logs/pendulum.csv\"\n", "")).unwrap();
    let out = tmp.path().join("out");
    for cmd in ["run", "train"] {
        let o = koopcert(&[cmd, p(&spec), "--out", p(&out)]);
        assert_eq!(o.status.code(), Some(1), "{cmd}");
        let e = text(&o.stderr);
        assert!(
            e.contains("nodata.toml: line 1, column 1: field `f`: missing, and no data are given")
                && e.contains("--data FILE"),
            "{cmd}: {e}"
        );
    }
    // an unreadable data file names the spec, line and field
    std::fs::write(&spec, SPEC).unwrap();
    let o = koopcert(&["check-spec", p(&spec)]);
    assert_eq!(o.status.code(), Some(1));
    let e = text(&o.stderr);
    assert!(
        e.contains("nodata.toml: line 5, column 8: field `data`: cannot read the data file 'logs/pendulum.csv'"),
        "{e}"
    );
    // commands that need the plant say so
    std::fs::write(&spec, SPEC.replace("data = \"logs/pendulum.csv\"\n", "")).unwrap();
    let csv = tmp.path().join("d.csv");
    for args in [
        vec!["data", p(&spec), "--out", p(&csv)],
        vec![
            "simulate",
            p(&spec),
            "--x0",
            "0.1,0",
            "--steps",
            "3",
            "--out",
            p(&csv),
        ],
    ] {
        let o = koopcert(&args);
        assert_eq!(o.status.code(), Some(1), "{args:?}");
        let e = text(&o.stderr);
        assert!(
            e.contains("needs the plant's dynamics f and g") && e.contains("data-only system"),
            "{args:?}: {e}"
        );
    }
    assert!(!csv.exists());
}
