//! End-to-end tests of `koopcert verify`, `koopcert check` and `koopcert run`.

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;

use symbolic::model::{Model, SystemSummary};
use symbolic::nn::{Activation, Clf, Dense, Encoder, LiftedModel, Mlp};

fn koopcert() -> Command {
    Command::new(env!("CARGO_BIN_EXE_koopcert"))
}

fn linear(weight: Vec<Vec<f64>>, bias: Vec<f64>) -> Mlp {
    Mlp {
        layers: vec![Dense {
            weight,
            bias,
            activation: Activation::Linear,
        }],
    }
}

/// ẋ = A x with A = [[0, 1], [−2, −1]]; V = xᵀPx with `p = [p11, p12, p22]` via
/// γ = 0.1 and L = chol(P − γI).
fn model(p: [f64; 3]) -> Model {
    let t = 0.01;
    let a = [[0.0, 1.0], [-2.0, -1.0]];
    let gamma = 0.1;
    let l11 = (p[0] - gamma).sqrt();
    let l12 = p[1] / l11;
    let l22 = (p[2] - gamma - l12 * l12).sqrt();
    let k_d = (0..2)
        .map(|i| {
            (0..2)
                .map(|j| if i == j { 1.0 } else { 0.0 } + t * a[i][j])
                .collect()
        })
        .collect();
    Model {
        system: SystemSummary {
            name: "linear2".into(),
            states: vec!["x1".into(), "x2".into()],
            inputs: vec!["u".into()],
            t,
            x_lb: vec![-1.0, -1.0],
            x_ub: vec![1.0, 1.0],
            u_bar: 1.0,
            r: 0.1,
            spec_toml: String::new(),
        },
        encoder: Encoder {
            net: linear(vec![vec![1.0, 0.0], vec![0.0, 1.0]], vec![0.0; 2]),
            input_scale: vec![1.0, 1.0],
        },
        decoder: linear(vec![vec![1.0, 0.0], vec![0.0, 1.0]], vec![0.0; 2]),
        clf: Clf::Quadratic {
            origin: None,
            gamma,
            n_w: 2,
            net: linear(vec![vec![0.0; 2]; 4], vec![l11, l12, 0.0, l22]),
        },
        lifted: LiftedModel {
            c: Vec::new(),
            k_d,
            b: vec![vec![vec![0.0; 2]; 2]],
            t,
        },
        seed: 0,
        metrics: BTreeMap::new(),
        history: Vec::new(),
    }
}

/// The solution of AᵀP + PA = −I for A = [[0, 1], [−2, −1]]: P = [[1.75, 0.25], [0.25, 0.75]].
fn good() -> Model {
    model([1.75, 0.25, 0.75])
}

fn write(dir: &Path, name: &str, m: &Model) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(
        &p,
        serde_json::to_vec_pretty(&koopcert_io::model::ModelFile::from(m)).unwrap(),
    )
    .unwrap();
    p
}

fn cert_json(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("certificate.json")).unwrap()).unwrap()
}

#[test]
fn verify_proves_and_check_confirms() {
    // the hand-solved P really solves AᵀP + PA = −I
    let a = [[0.0, 1.0], [-2.0, -1.0]];
    let p = [[1.75, 0.25], [0.25, 0.75]];
    for i in 0..2 {
        for j in 0..2 {
            let r: f64 = (0..2).map(|k| a[k][i] * p[k][j] + p[i][k] * a[k][j]).sum();
            assert!(
                (r + if i == j { 1.0 } else { 0.0 }).abs() < 1e-12,
                "({i},{j}): {r}"
            );
        }
    }
    let tmp = tempfile::tempdir().unwrap();
    let mp = write(tmp.path(), "model.json", &good());
    let cert = tmp.path().join("cert");
    let out = koopcert()
        .arg("verify")
        .arg(&mp)
        .arg("--out")
        .arg(&cert)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("proved"));
    let j = cert_json(&cert);
    assert_eq!(j["verdict"], "proved");
    assert_eq!(j["solver"]["name"], "builtin");
    assert!(j["leaves"].as_array().unwrap().len() > 4);
    assert!(j["margins"]["v_lower_min"].as_f64().unwrap() > 0.0);
    assert_eq!(
        std::fs::read(cert.join("model.json")).unwrap(),
        std::fs::read(&mp).unwrap()
    );

    let out = koopcert().arg("check").arg(&cert).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("confirmed"));

    // tamper: drop one leaf -> not confirmed
    let mut j = cert_json(&cert);
    j["leaves"].as_array_mut().unwrap().remove(3);
    std::fs::write(
        cert.join("certificate.json"),
        serde_json::to_vec(&j).unwrap(),
    )
    .unwrap();
    let out = koopcert().arg("check").arg(&cert).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("NOT confirmed"));
}

#[test]
fn wrong_p_gives_counterexample_exit_2_and_check_confirms_it() {
    // P = I is not a Lyapunov matrix for this A (a = 2xᵀAx = −2x2² − 2 x1 x2 + ..., indefinite)
    let tmp = tempfile::tempdir().unwrap();
    let mp = write(tmp.path(), "bad.json", &model([1.0, 0.0, 1.0]));
    let cert = tmp.path().join("cert");
    let out = koopcert()
        .arg("verify")
        .arg(&mp)
        .arg("--out")
        .arg(&cert)
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    let j = cert_json(&cert);
    assert_eq!(j["verdict"], "counterexample");
    assert!(!j["counterexamples"].as_array().unwrap().is_empty());
    let out = koopcert().arg("check").arg(&cert).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
}

#[test]
fn budget_gives_unknown_exit_3_and_bad_files_are_named() {
    let tmp = tempfile::tempdir().unwrap();
    let mp = write(tmp.path(), "model.json", &good());
    let cert = tmp.path().join("cert");
    let out = koopcert()
        .args(["verify"])
        .arg(&mp)
        .arg("--out")
        .arg(&cert)
        .args(["--max-boxes", "3"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(3));
    assert_eq!(cert_json(&cert)["verdict"], "unknown");

    let broken = tmp.path().join("broken.json");
    std::fs::write(
        &broken,
        b"{\"format\": \"koopcert-model/1\", \"system\": 3}",
    )
    .unwrap();
    let out = koopcert()
        .arg("verify")
        .arg(&broken)
        .arg("--out")
        .arg(&cert)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("broken.json") && err.contains("1:"), "{err}");
}

#[test]
fn run_writes_data_model_and_certificate() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("out");
    let out = koopcert()
        .args([
            "run",
            "pendulum",
            "--epochs",
            "1",
            "--max-rounds",
            "1",
            "--max-boxes",
            "2000",
            "--seed",
            "3",
            "--samples",
            "20",
            "--out",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let code = out.status.code();
    assert!(
        matches!(code, Some(0) | Some(2) | Some(3)),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(dir.join("data.csv").exists() && dir.join("model.json").exists());
    let j = cert_json(&dir.join("cert"));
    let expected = match code {
        Some(0) => "proved",
        Some(2) => "counterexample",
        _ => "unknown",
    };
    // the exit status follows the headline: the closed-loop certificate on the plant
    assert_eq!(j["closed_loop"]["verdict"], expected);
    assert!(["proved", "counterexample", "unknown"].contains(&j["verdict"].as_str().unwrap()));
    // the default law with f and g: Lin–Sontag on the plant's ∇W·f, ∇W·G
    assert_eq!(j["closed_loop"]["law"], "plant-lin-sontag");
    assert!(String::from_utf8_lossy(&out.stderr).contains("round  0"));
    assert!(String::from_utf8_lossy(&out.stderr).contains("closed loop:"));
    let out = koopcert()
        .arg("check")
        .arg(dir.join("cert"))
        .output()
        .unwrap();
    assert_eq!(out.status.success(), expected != "unknown");
}

/// `verify --solver dreal` with a fake dReal replaying the real dReal
/// 4.21.06.2 transcripts (`verify/tests/fixtures/dreal/`): the unsat answer
/// is a proof; the delta-sat box of the transcript (x1 ≈ 0.5497, x2 ≈ −0.0005)
/// is a re-checked counterexample for P = I (a = −2 x2 (x1 + x2) > 0 there)
/// and unknown for the correct P. δ lies below the proved margins and is recorded.
#[test]
fn verify_with_fake_dreal_proves_rechecks_and_records_delta() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let fake = root.join("tests/fake_solvers/dreal_replay.sh");
    let transcripts = root.join("verify/tests/fixtures/dreal/dreal-4.21.06.2");
    let tmp = tempfile::tempdir().unwrap();
    let run = |m: &Model, name: &str, transcript: &str| {
        let mp = write(tmp.path(), &format!("{name}.json"), m);
        let cert = tmp.path().join(format!("cert_{name}_{transcript}"));
        let out = koopcert()
            .arg("verify")
            .arg(&mp)
            .arg("--out")
            .arg(&cert)
            .args(["--solver", "dreal"])
            .env("KOOPCERT_DREAL", &fake)
            .env(
                "KOOPCERT_FAKE_DREAL_TRANSCRIPT",
                transcripts.join(transcript),
            )
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
        eprintln!("{stdout}{}", String::from_utf8_lossy(&out.stderr));
        let rec: serde_json::Value =
            serde_json::from_slice(&std::fs::read(cert.join("smt/falsify_dreal.json")).unwrap())
                .unwrap();
        (out.status.code(), stdout, rec, cert)
    };

    let (code, stdout, rec, cert) = run(&good(), "good", "unsat");
    assert_eq!(code, Some(0));
    assert!(
        stdout.contains("dReal v4.21.06.2 (Release Build)"),
        "{stdout}"
    );
    assert!(
        stdout.contains("proved: unsat on the over-approximating"),
        "{stdout}"
    );
    assert_eq!(rec["verdict"]["verdict"], "proved");
    assert_eq!(rec["solver"], "dReal v4.21.06.2 (Release Build)");
    let delta = rec["delta"]["delta"].as_f64().unwrap();
    let margin = cert_json(&cert)["margins"]["v_lower_min"].as_f64().unwrap();
    assert!(
        delta <= margin / 10.0 && delta >= 1e-12,
        "δ {delta}, min V {margin}"
    );
    assert_eq!(rec["delta"]["below_margin"], true);
    let q = std::fs::read_to_string(cert.join("smt/falsify_dreal.smt2")).unwrap();
    assert!(!q.contains("(let "));
    assert!(
        q.contains(&format!("; delta = {delta:e}")),
        "δ in the query's comments"
    );

    let (code, stdout, rec, _) = run(&good(), "good", "sat");
    assert_eq!(code, Some(0), "the built-in proof stands");
    assert_eq!(rec["verdict"]["verdict"], "unknown", "{stdout}");
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("dReal verdict") && l.contains("unknown")),
        "{stdout}"
    );

    let (code, stdout, rec, _) = run(&model([1.0, 0.0, 1.0]), "bad", "sat");
    assert_eq!(code, Some(2));
    assert_eq!(rec["verdict"]["verdict"], "counterexample", "{stdout}");
    let x: Vec<f64> = serde_json::from_value(rec["verdict"]["x"].clone()).unwrap();
    assert!(
        (x[0] - 0.5497).abs() < 1e-3 && x[1] < 0.0 && x[1] > -1e-3,
        "{x:?}"
    );
    assert_eq!(rec["verdict"]["decrease_fails"], true);
    // no proof: δ falls back to the default and says why
    assert_eq!(rec["delta"]["below_margin"], false);
}

/// Run `c` and assert that it succeeded (its stderr in the message).
fn succeeds(mut c: Command) -> std::process::Output {
    let out = c.output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// `bench-verify` runs both binaries on the model and reports the figures of
/// their certificates: with this binary as its own baseline, both rows carry
/// the boxes, level and ROA of a direct `koopcert verify` of the model, one
/// wall and CPU time per repetition, and the table says they agree.
#[test]
fn bench_verify_reports_the_certificates_figures_for_both_binaries() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let model = root.join("verify/benches/fixtures/pendulum/model.json");
    let dir = tempfile::tempdir().unwrap();
    let cert = dir.path().join("direct");
    let mut verify = koopcert();
    verify.arg("verify").arg(&model).arg("--out").arg(&cert);
    succeeds(verify);
    let direct: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(cert.join("certificate.json")).unwrap())
            .unwrap();
    let json = dir.path().join("bench.json");
    let mut bench = koopcert();
    bench
        .arg("bench-verify")
        .arg(&model)
        .arg("--baseline")
        .arg(env!("CARGO_BIN_EXE_koopcert"))
        .args(["--repeats", "2", "--dir"])
        .arg(dir.path().join("bench"))
        .arg("--json")
        .arg(&json);
    let out = succeeds(bench);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("same boxes and level in both"), "{stdout}");
    let bench: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = bench["measured"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    let cl = &direct["closed_loop"];
    assert!(cl["boxes"].as_u64().unwrap() > 0);
    for (row, label) in rows.iter().zip(["baseline", "this"]) {
        assert_eq!(row["label"], label);
        assert_eq!(row["wall_s"].as_array().unwrap().len(), 2);
        assert!(row["cpu_s"][0].as_f64().unwrap() > 0.0);
        for f in row["figures"].as_array().unwrap() {
            assert_eq!(f["lifted_boxes"], direct["boxes"]);
            assert_eq!(f["closed_loop_boxes"], cl["boxes"]);
            assert_eq!(f["level"], cl["c"]);
            assert_eq!(f["certified_roa_percent"], cl["certified_roa_percent"]);
            assert_eq!(f["sampled_roa_percent"], cl["sampled_roa_percent"]);
        }
    }
}
