//! The loaders of model.json and certificate.json refuse hostile names
//! (quotes, newlines, `[`, backticks, `;`, `)`, NUL, very long, non-ASCII)
//! and summaries that disagree with their spec, naming the field; the
//! certificate writer keeps its JSON keys and a one-line claim whatever the
//! model's name; the checker reports a certificate whose system or states
//! are not the model's.

mod common;

use std::collections::BTreeSet;
use std::path::Path;

use common::{eye, linear_model, lyapunov};
use symbolic::model::Model;
use verify::certificate::{read_certificate, write_certificate_dir, CERT_FILE};
use verify::check::check_certificate;
use verify::{prove, Certificate, Conditions, ProverConfig, Region, VerifyError};

fn hostile() -> Vec<String> {
    vec![
        "evil\"\nbuild = \"build.rs".into(),
        "a\"b".into(),
        "a\nb".into(),
        "[dependencies]".into(),
        "a`b".into(),
        "a;b".into(),
        "a)b".into(),
        "a\0b".into(),
        "x".repeat(1000),
        "θ".into(),
        "a\u{202e}b".into(),
        String::new(),
    ]
}

fn model() -> Model {
    let a = vec![vec![0.3, 1.0], vec![-1.0, 0.3]];
    let p = lyapunov(&[vec![-0.7, 1.0], vec![-1.0, -0.7]], &eye(2));
    linear_model(&a, &p, &eye(2), 1.0, 0.1)
}

fn certificate(m: &Model) -> (Vec<u8>, Certificate) {
    let bytes = serde_json::to_vec_pretty(&koopcert_io::model::ModelFile::from(m)).unwrap();
    let cfg = ProverConfig::default();
    let c = Conditions::build(m, true);
    let res = prove(&c, &Region::from_model(m), &cfg, None);
    assert_eq!(res.verdict.name(), "proved");
    let cert = Certificate::new(m, &bytes, &c, &res, &cfg);
    (bytes, cert)
}

/// The one model loader, its error as the verify crate reports it.
fn load_model(p: &Path) -> Result<(symbolic::model::Model, Vec<u8>), VerifyError> {
    Ok(koopcert_io::load_model(p)?)
}

fn field_error(e: &VerifyError) -> String {
    match e {
        VerifyError::Field { field, .. } => field.clone(),
        VerifyError::Shape { source, .. }
        | VerifyError::File(koopcert_io::IoError::Shape { source, .. }) => source.to_string(),
        other => panic!("unexpected error {other}"),
    }
}

fn write_json(dir: &Path, name: &str, v: &impl serde::Serialize) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, serde_json::to_vec(v).unwrap()).unwrap();
    p
}

#[test]
fn model_loader_refuses_hostile_names_naming_the_field() {
    let tmp = tempfile::tempdir().unwrap();
    let good = write_json(
        tmp.path(),
        "good.json",
        &koopcert_io::model::ModelFile::from(&model()),
    );
    load_model(&good).unwrap();
    for h in hostile() {
        for field in ["system.name", "system.states[0]", "system.inputs[0]"] {
            let mut m = model();
            match field {
                "system.name" => m.system.name = h.clone(),
                "system.states[0]" => m.system.states[0] = h.clone(),
                _ => m.system.inputs[0] = h.clone(),
            }
            let p = write_json(
                tmp.path(),
                "bad.json",
                &koopcert_io::model::ModelFile::from(&m),
            );
            let e = load_model(&p).expect_err(field);
            let msg = e.to_string();
            assert!(msg.contains("bad.json"), "{msg}");
            assert!(
                field_error(&e).starts_with(field),
                "{msg} should name {field}"
            );
            assert!(!msg.contains('\n'), "{msg:?}");
        }
    }
}

#[test]
fn model_loader_refuses_a_summary_that_disagrees_with_its_spec() {
    let tmp = tempfile::tempdir().unwrap();
    let mut m = model();
    m.system.spec_toml = "name = \"linear\"\nstates = [\"x1\", \"x2\"]\ninputs = [\"u\"]\n\
                          T = 0.01\nx_lb = [-1, -1]\nx_ub = [1, 1]\n"
        .into();
    load_model(&write_json(
        tmp.path(),
        "m.json",
        &koopcert_io::model::ModelFile::from(&m),
    ))
    .unwrap();
    m.system.name = "pendulum".into();
    let e = load_model(&write_json(
        tmp.path(),
        "m.json",
        &koopcert_io::model::ModelFile::from(&m),
    ))
    .unwrap_err();
    assert!(field_error(&e).starts_with("system.name"), "{e}");
    m.system.name = "linear".into();
    m.system.states[1] = "x3".into();
    let e = load_model(&write_json(
        tmp.path(),
        "m.json",
        &koopcert_io::model::ModelFile::from(&m),
    ))
    .unwrap_err();
    assert!(field_error(&e).starts_with("system.states"), "{e}");
}

#[test]
fn certificate_writer_keeps_keys_and_a_one_line_claim_and_the_loader_refuses_names() {
    let (bytes, honest) = certificate(&model());
    let keys = |c: &Certificate| -> BTreeSet<String> {
        let v = serde_json::to_value(c).unwrap();
        v.as_object().unwrap().keys().cloned().collect()
    };
    let tmp = tempfile::tempdir().unwrap();
    write_certificate_dir(tmp.path(), &honest, &bytes).unwrap();
    assert_eq!(read_certificate(tmp.path()).unwrap(), honest);
    let cfg = ProverConfig::default();
    let c = Conditions::build(&model(), true);
    let res = prove(&c, &Region::from_model(&model()), &cfg, None);
    for h in hostile() {
        // a model built in code, past the loader: the writer still writes JSON
        let mut m = model();
        m.system.name = h.clone();
        let cert = Certificate::new(&m, &bytes, &c, &res, &cfg);
        assert_eq!(cert.system, h);
        assert_eq!(keys(&cert), keys(&honest));
        assert_eq!(cert.claim, honest.claim, "the claim holds no outside text");
        assert_eq!(cert.claim.lines().count(), 1);
        let dir = tempfile::tempdir().unwrap();
        write_certificate_dir(dir.path(), &cert, &bytes).unwrap();
        let back: serde_json::Value =
            serde_json::from_slice(&std::fs::read(dir.path().join(CERT_FILE)).unwrap()).unwrap();
        assert_eq!(back["system"].as_str(), Some(h.as_str()));
        // ... and the loader refuses it, naming the field
        let e = read_certificate(dir.path()).unwrap_err();
        assert_eq!(field_error(&e), "system", "{e}");
        // hostile state names likewise
        let mut cert = honest.clone();
        cert.states[1] = h.clone();
        write_certificate_dir(dir.path(), &cert, &bytes).unwrap();
        let e = read_certificate(dir.path()).unwrap_err();
        assert_eq!(field_error(&e), "states[1]", "{e}");
    }
    for path in ["../model.json", "/etc/passwd", "sub/model.json", "..", ""] {
        let mut cert = honest.clone();
        cert.model_file = path.into();
        write_certificate_dir(tmp.path(), &cert, &bytes).unwrap();
        let e = read_certificate(tmp.path()).unwrap_err();
        assert_eq!(field_error(&e), "model_file", "{path}: {e}");
    }
}

#[test]
fn checker_reports_a_certificate_for_another_system() {
    let m = model();
    let (bytes, cert) = certificate(&m);
    assert!(check_certificate(&cert, &m, &bytes).confirmed);
    let mut other = cert.clone();
    other.system = "pendulum".into();
    let rep = check_certificate(&other, &m, &bytes);
    assert!(!rep.confirmed);
    assert!(
        rep.problems.iter().any(|p| p.contains("system or states")),
        "{:?}",
        rep.problems
    );
    let mut other = cert;
    other.states.swap(0, 1);
    assert!(!check_certificate(&other, &m, &bytes).confirmed);
}
