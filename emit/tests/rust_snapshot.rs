//! The text of a generated `lib.rs` for a tiny fixed model (insta snapshot),
//! and byte-identical output of two emissions.

use emit::rust::{generate, EmitOptions};
use test_support::{synthetic_model, SyntheticSpec};

fn tiny() -> SyntheticSpec {
    SyntheticSpec {
        name: "tiny".into(),
        n_state: 2,
        n_input: 1,
        n_lifted: 2,
        hidden: vec![2],
        clf_rows: 1,
        half_width: 1.0,
        t: 0.01,
        seed: 1,
        input_affine: false,
    }
}

#[test]
fn tiny_model_lib_rs_snapshot() {
    let model = synthetic_model(&tiny());
    let opts = EmitOptions {
        source_name: "tiny.json".into(),
        ..Default::default()
    };
    let krate = generate(&model, &opts).unwrap();
    insta::assert_snapshot!("tiny_lib_rs", krate.file("src/lib.rs").unwrap());
    insta::assert_snapshot!("tiny_cargo_toml", krate.file("Cargo.toml").unwrap());
}

#[test]
fn two_emissions_are_byte_identical() {
    for saturate in [false, true] {
        let opts = EmitOptions {
            saturate,
            source_name: "m.json".into(),
            operating_point: None,
            law_scale: None,
            certificate_summary: Some("verdict: proved".into()),
        };
        let spec = test_support::benchmark_sized_specs().remove(0);
        let a = generate(&synthetic_model(&spec), &opts).unwrap();
        let b = generate(&synthetic_model(&spec), &opts).unwrap();
        assert_eq!(a, b);
        let da = tempfile::tempdir().unwrap();
        let db = tempfile::tempdir().unwrap();
        a.write_to(da.path()).unwrap();
        b.write_to(db.path()).unwrap();
        for (rel, _) in &a.files {
            let x = std::fs::read(da.path().join(rel)).unwrap();
            let y = std::fs::read(db.path().join(rel)).unwrap();
            assert_eq!(x, y, "{}", rel.display());
        }
    }
}

#[test]
fn runtime_copy_is_verbatim_and_readme_has_the_certificate() {
    let opts = EmitOptions {
        saturate: true,
        source_name: "m.json".into(),
        operating_point: None,
        law_scale: None,
        certificate_summary: Some("- verdict: **proved**".into()),
    };
    let krate = generate(&synthetic_model(&tiny()), &opts).unwrap();
    let rt = krate.file("src/runtime.rs").unwrap();
    assert!(rt.ends_with(runtime::HELPERS_SOURCE));
    let readme = krate.file("README.md").unwrap();
    assert!(readme.contains("- verdict: **proved**") && readme.contains("Lin–Sontag"));
    assert!(krate
        .file("src/lib.rs")
        .unwrap()
        .contains("runtime::lin_sontag(a, &b, U_BAR)"));
    let unverified = generate(&synthetic_model(&tiny()), &EmitOptions::default()).unwrap();
    assert!(unverified
        .file("README.md")
        .unwrap()
        .contains("**not verified**"));
}
