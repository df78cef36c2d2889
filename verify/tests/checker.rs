//! The independent checker accepts an honest certificate and rejects
//! tampered ones: missing, shrunk, duplicated or relabelled leaves, a changed
//! model file, and leaves that belong to another model.

mod common;

use common::{eye, linear_model, lyapunov};
use symbolic::model::Model;
use verify::certificate::{read_certificate, write_certificate_dir};
use verify::check::{check_certificate, check_dir};
use verify::hash::sha256_hex;
use verify::prover::LeafStatus;
use verify::{prove, Certificate, Conditions, ProverConfig, Region};

fn proved() -> (Model, Vec<u8>, Certificate) {
    let a = vec![vec![0.3, 1.0], vec![-1.0, 0.3]];
    let p = lyapunov(&[vec![-0.7, 1.0], vec![-1.0, -0.7]], &eye(2));
    let m = linear_model(&a, &p, &eye(2), 1.0, 0.1);
    let bytes = serde_json::to_vec_pretty(&koopcert_io::model::ModelFile::from(&m)).unwrap();
    let cfg = ProverConfig::default();
    let c = Conditions::build(&m, true);
    let res = prove(&c, &Region::from_model(&m), &cfg, None);
    assert_eq!(res.verdict.name(), "proved");
    (
        m.clone(),
        bytes.clone(),
        Certificate::new(&m, &bytes, &c, &res, &cfg),
    )
}

fn first_proved(cert: &Certificate) -> usize {
    cert.leaves
        .iter()
        .position(|l| matches!(l.status, LeafStatus::Proved(_)))
        .unwrap()
}

#[test]
fn honest_certificate_folder_is_confirmed() {
    let (_, bytes, cert) = proved();
    let dir = tempfile::tempdir().unwrap();
    write_certificate_dir(dir.path(), &cert, &bytes).unwrap();
    assert_eq!(
        read_certificate(dir.path()).unwrap(),
        cert,
        "JSON round trip is exact"
    );
    let rep = check_dir(dir.path()).unwrap().report;
    assert!(rep.confirmed, "{:?}", rep.problems);
    assert_eq!(rep.leaves, cert.leaves.len());
}

#[test]
fn missing_shrunk_duplicated_or_relabelled_leaves_are_rejected() {
    let (m, bytes, cert) = proved();
    let k = first_proved(&cert);

    let mut c = cert.clone();
    c.leaves.remove(k);
    let rep = check_certificate(&c, &m, &bytes);
    assert!(
        !rep.confirmed && rep.problems.iter().any(|p| p.starts_with("cover")),
        "{:?}",
        rep.problems
    );

    let mut c = cert.clone();
    c.leaves[k].hi[0] = (c.leaves[k].lo[0] + c.leaves[k].hi[0]) / 2.0;
    assert!(!check_certificate(&c, &m, &bytes).confirmed);

    let mut c = cert.clone();
    let dup = c.leaves[k].clone();
    c.leaves.push(dup);
    assert!(!check_certificate(&c, &m, &bytes).confirmed);

    let mut c = cert.clone();
    let far = c
        .leaves
        .iter()
        .position(|l| {
            matches!(l.status, LeafStatus::Proved(_)) && l.lo.iter().any(|v| v.abs() > 0.5)
        })
        .unwrap();
    c.leaves[far].status = LeafStatus::Excluded;
    let rep = check_certificate(&c, &m, &bytes);
    assert!(
        rep.problems
            .iter()
            .any(|p| p.contains("not inside the ball")),
        "{:?}",
        rep.problems
    );
}

#[test]
fn changed_model_or_foreign_leaves_are_rejected() {
    let (m, bytes, cert) = proved();
    // a different weight: the hash no longer matches
    let mut m2 = m.clone();
    m2.lifted.k_d[0][0] += 3.0 * m.lifted.t; // A[0][0] += 3: A − ūI unstable, decrease fails
    let bytes2 = serde_json::to_vec_pretty(&koopcert_io::model::ModelFile::from(&m2)).unwrap();
    let rep = check_certificate(&cert, &m2, &bytes2);
    assert!(rep.problems.iter().any(|p| p.contains("hash")));
    // even with the hash forged, the leaves do not re-prove for the other model
    let mut forged = cert.clone();
    forged.model_sha256 = sha256_hex(&bytes2);
    let rep = check_certificate(&forged, &m2, &bytes2);
    assert!(!rep.confirmed);
    assert!(
        rep.problems
            .iter()
            .any(|p| p.contains("could not be re-proved")),
        "{:?}",
        rep.problems
    );
    // and an honest certificate still passes
    assert!(check_certificate(&cert, &m, &bytes).confirmed);
}
