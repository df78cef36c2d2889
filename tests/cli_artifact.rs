//! The compiled artifact end to end: the proved conditions and the shipped
//! controller's expressions come from the artifact whose hash certificate.json
//! records, `koopcert check` fails when the crate's expressions or the
//! recorded hash are altered, and the artifact's bytes do not depend on the
//! build (two builds, thread counts).

use std::path::{Path, PathBuf};
use std::process::Command;

use symbolic::artifact::CompiledArtifact;
use symbolic::plant::ControlLaw;

fn koopcert() -> Command {
    Command::new(env!("CARGO_BIN_EXE_koopcert"))
}

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("verify/benches/fixtures/pendulum/model.json")
}

fn run(cmd: &mut Command) -> (bool, String) {
    let out = cmd.output().expect("koopcert runs");
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    (out.status.success(), text)
}

/// The model's artifact as `koopcert verify` builds it by default for a spec
/// with f and g (Lin–Sontag on the plant's ∇W·f, ∇W·G, what `run` ships).
fn artifact(model: &symbolic::model::Model) -> CompiledArtifact {
    let spec = frontend::closed_loop::spec_of_model(model).unwrap();
    CompiledArtifact::build(model, spec.plant.as_ref(), ControlLaw::PlantLinSontag).unwrap()
}

#[test]
fn shipped_and_proved_expressions_come_from_the_hashed_artifact() {
    let tmp = tempfile::tempdir().unwrap();
    let cert_dir = tmp.path().join("cert");
    let crate_dir = tmp.path().join("controller");
    let (ok, text) = run(koopcert()
        .arg("verify")
        .arg(fixture())
        .arg("--out")
        .arg(&cert_dir));
    assert!(ok, "{text}");
    let (ok, text) = run(koopcert()
        .arg("emit")
        .arg(fixture())
        .args(["--law", "plant-lin-sontag"])
        .arg("--out")
        .arg(&crate_dir));
    assert!(ok, "{text}");

    let cert = verify::certificate::read_certificate(&cert_dir).unwrap();
    assert_eq!(
        cert.closed_loop.as_ref().map(|c| c.law),
        Some(ControlLaw::PlantLinSontag),
        "verify's default law with f and g"
    );
    let (model, _) = koopcert_io::load_model(&cert_dir.join(&cert.model_file)).unwrap();
    let art = artifact(&model);
    let recorded = cert
        .artifact_sha256
        .clone()
        .expect("the certificate records the artifact");
    assert_eq!(recorded, art.sha256());
    assert_eq!(art.sha256(), symbolic::hash::sha256_hex(art.bytes()));

    // the shipped expressions: the crate prints the artifact's controller, byte for byte
    let lib = std::fs::read_to_string(crate_dir.join("src/lib.rs")).unwrap();
    let expressions = emit::rust::expression_source(&art.controller).unwrap();
    assert!(lib.contains(&expressions));
    assert!(lib.contains(&format!(
        "pub const ARTIFACT_SHA256: &str = \"{recorded}\";"
    )));

    // the proved conditions: the prover's conditions are the artifact's, node for node,
    // and they are the shipped Φ, V, a, b composed
    let proved = verify::Conditions::build(&model, true);
    assert_eq!(proved.graph.nodes(), art.conditions.graph.nodes());
    assert_eq!(proved.roots, art.conditions.roots.to_vec());
    assert_eq!(cert.simplify.len(), 1);
    assert_eq!(
        cert.simplify[0].nodes_after,
        art.conditions.graph.count_nodes(&art.conditions.roots)
    );
    let x = [0.3, -0.2];
    let tapes = symbolic::controller::ControllerTapes::new(&art.controller, true);
    let e = tapes.eval(&x);
    let vals = proved.values(&x);
    assert_eq!(
        vals[0], -e.v,
        "−V of the conditions is −clf(x) of the crate"
    );
    assert_eq!(
        vals[1], e.a,
        "a of the conditions is decrease_terms(lift(x)).0"
    );

    // check confirms the folder and the crate
    let (ok, text) = run(koopcert()
        .arg("check")
        .arg(&cert_dir)
        .arg("--controller")
        .arg(&crate_dir));
    assert!(ok, "{text}");
    assert!(text.contains("prints the artifact"), "{text}");

    // an altered expression in the crate: check fails
    let altered = tmp.path().join("altered");
    std::fs::create_dir_all(altered.join("src")).unwrap();
    let body_at = lib.find("pub fn lift(").unwrap();
    let digit = body_at
        + lib[body_at..]
            .find(|c: char| c.is_ascii_digit() && c != '0')
            .unwrap();
    let mut bytes = lib.clone().into_bytes();
    bytes[digit] = if bytes[digit] == b'9' {
        b'8'
    } else {
        bytes[digit] + 1
    };
    std::fs::write(altered.join("src/lib.rs"), &bytes).unwrap();
    let (ok, text) = run(koopcert()
        .arg("check")
        .arg(&cert_dir)
        .arg("--controller")
        .arg(&altered));
    assert!(!ok, "an altered crate passed: {text}");
    assert!(text.contains("NOT the certified controller"), "{text}");

    // an altered artifact hash (the proved conditions named by the certificate): check fails
    let path = cert_dir.join("certificate.json");
    let json = std::fs::read_to_string(&path).unwrap();
    let flipped = if recorded.starts_with('0') { "1" } else { "0" };
    let tampered = json.replace(&recorded, &format!("{flipped}{}", &recorded[1..]));
    assert_ne!(tampered, json);
    std::fs::write(&path, tampered).unwrap();
    let (ok, text) = run(koopcert().arg("check").arg(&cert_dir));
    assert!(!ok, "a tampered hash passed: {text}");
    assert!(text.contains("artifact hash"), "{text}");
}

#[test]
fn artifact_bytes_are_deterministic_across_builds_and_threads() {
    let (model, _) = koopcert_io::load_model(&fixture()).unwrap();
    let a = artifact(&model);
    let b = artifact(&model);
    assert_eq!(a.bytes(), b.bytes());
    assert_eq!(a.sha256(), b.sha256());
    // built inside thread pools of different sizes (egg itself is single-threaded)
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let c = pool.install(|| artifact(&model));
        assert_eq!(a.bytes(), c.bytes(), "{threads} threads");
    }
    // the lifted-only artifact differs (no closed-loop section) but is deterministic too
    let l1 = CompiledArtifact::build(&model, None, ControlLaw::LinSontag).unwrap();
    let l2 = CompiledArtifact::build(&model, None, ControlLaw::Sontag).unwrap();
    assert_eq!(
        l1.bytes(),
        l2.bytes(),
        "without a plant the law does not enter"
    );
    assert_ne!(l1.sha256(), a.sha256());
}
