//! Every emit writer against hostile outside text (quotes, newlines, `[`,
//! backticks, `;`, `)`, NUL, very long, non-ASCII, bidi controls): the
//! validating entry point refuses the names, and the writers on their own
//! (fed the names past validation, through `generate_from_ir`) still produce
//! output that parses in its format with no added key, table, line, item or
//! command. The proptest at the end is the fuzz target over model.json names
//! and spec strings into emit (cargo-fuzz needs nightly; a fixed seed makes
//! it run the same cases every time).

use std::collections::BTreeSet;

use emit::rust::{
    deterministic_limits, generate, generate_from_ir, CargoManifest, ControllerIr, EmitError,
    EmitOptions, GeneratedCrate,
};
use emit::smt::{Dialect, Script, Sharing};
use koopcert_io::model::ModelFile;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use symbolic::model::Model;
use symbolic::Graph;
use test_support::{synthetic_model, SyntheticSpec};

fn hostile() -> Vec<String> {
    vec![
        "evil\"\nbuild = \"build.rs".into(),
        "a\"b".into(),
        "a'''b\"\"\"c".into(),
        "a\nb\r\nc\rd".into(),
        "[dependencies]\nx = { git = \"https://e.vil\" }".into(),
        "a`b``c".into(),
        "`".into(),
        "a;b\n(assert false)".into(),
        "a)b\n*/ fn evil() {}".into(),
        "a\0b".into(),
        "x".repeat(10_000),
        "θ-naïve 控制".into(),
        "a\u{202e}b\u{2066}".into(),
        "a\u{2028}b\u{85}c".into(),
        "| x | y |".into(),
        "<!-- -->".into(),
        "#![no_main]".into(),
        "\\".into(),
        " ".into(),
        String::new(),
    ]
}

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

/// The clean model, its IR and its crate (the reference structure).
fn clean() -> (Model, ControllerIr, GeneratedCrate) {
    let m = synthetic_model(&tiny());
    let ir = ControllerIr::build(&m, &deterministic_limits()).unwrap();
    let k = generate_from_ir(&m, &ir, &opts("tiny.json")).unwrap();
    (m, ir, k)
}

fn opts(source: &str) -> EmitOptions {
    EmitOptions {
        saturate: false,
        certificate_summary: None,
        source_name: source.into(),
        operating_point: None,
        law_scale: None,
    }
}

/// Dotted key paths of a TOML table (tables included).
fn key_paths(t: &toml::Table, prefix: &str, out: &mut BTreeSet<String>) {
    for (k, v) in t {
        let p = format!("{prefix}{k}");
        if let toml::Value::Table(sub) = v {
            key_paths(sub, &format!("{p}."), out);
        }
        out.insert(p);
    }
}

fn cargo_keys(text: &str) -> BTreeSet<String> {
    let t: toml::Table = toml::from_str(text).expect("Cargo.toml parses");
    let mut keys = BTreeSet::new();
    key_paths(&t, "", &mut keys);
    keys
}

/// Lines of a Markdown file that carry structure.
fn md_structure(text: &str) -> Vec<String> {
    text.lines()
        .filter_map(|l| {
            let l = l.trim_start();
            ["#", "|", "<!--", "```", "- "]
                .iter()
                .find(|p| l.starts_with(**p))
                .map(|p| p.to_string())
        })
        .collect()
}

/// Items and crate attributes of a Rust file, by kind and name.
fn rust_structure(text: &str) -> (Vec<String>, usize) {
    let f = syn::parse_file(text).expect("lib.rs parses");
    let items = f
        .items
        .iter()
        .map(|i| match i {
            syn::Item::Const(c) => format!("const {}", c.ident),
            syn::Item::Fn(x) => format!("fn {}", x.sig.ident),
            syn::Item::Mod(x) => format!("mod {}", x.ident),
            other => format!("other {}", quote::quote!(#other)),
        })
        .collect();
    (items, f.attrs.len())
}

/// What must hold for a crate generated from hostile text, against the clean one.
fn check_crate(k: &GeneratedCrate, reference: &GeneratedCrate, name: &str) {
    let cargo = k.file("Cargo.toml").unwrap();
    assert_eq!(
        cargo_keys(cargo),
        cargo_keys(reference.file("Cargo.toml").unwrap()),
        "{name:?}"
    );
    let back: CargoManifest = toml::from_str(cargo).expect("typed manifest");
    assert!(back.dependencies.is_empty() && back.workspace.is_empty());
    assert_eq!(back.lib.path, "src/lib.rs");
    assert_eq!(back.package.name, k.package);
    assert_eq!(
        cargo.lines().count(),
        reference.file("Cargo.toml").unwrap().lines().count(),
        "{name:?}: Cargo.toml lines"
    );
    let readme = k.file("README.md").unwrap();
    assert_eq!(
        md_structure(readme),
        md_structure(reference.file("README.md").unwrap()),
        "{name:?}: README structure"
    );
    assert_eq!(
        readme.lines().count(),
        reference.file("README.md").unwrap().lines().count()
    );
    let lib = k.file("src/lib.rs").unwrap();
    assert_eq!(
        rust_structure(lib),
        rust_structure(reference.file("src/lib.rs").unwrap()),
        "{name:?}: lib.rs items"
    );
    assert_eq!(
        lib.lines().count(),
        reference.file("src/lib.rs").unwrap().lines().count()
    );
    // rustc refuses bare CR and bidi controls in comments (deny(warnings))
    assert!(
        !lib.chars()
            .any(|c| (c.is_control() && c != '\n') || ('\u{202a}'..='\u{202e}').contains(&c)),
        "{name:?}: control character in lib.rs"
    );
}

fn with_names(m: &Model, name: &str, state: &str, input: &str) -> Model {
    let mut h = m.clone();
    h.system.name = name.into();
    h.system.states[0] = state.into();
    h.system.inputs[0] = input.into();
    h
}

#[test]
fn generated_cargo_toml_has_exactly_the_expected_keys() {
    let (_, _, k) = clean();
    let want: BTreeSet<String> = [
        "package",
        "package.name",
        "package.version",
        "package.edition",
        "package.publish",
        "package.description",
        "lib",
        "lib.name",
        "lib.path",
        "dependencies",
        "workspace",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    assert_eq!(cargo_keys(k.file("Cargo.toml").unwrap()), want);
}

#[test]
fn validating_generate_refuses_hostile_names() {
    let (m, _, _) = clean();
    for h in hostile() {
        for (field, bad) in [
            ("system.name", with_names(&m, &h, "x1", "u1")),
            ("system.states[0]", with_names(&m, "tiny", &h, "u1")),
            ("system.inputs[0]", with_names(&m, "tiny", "x1", &h)),
        ] {
            match generate(&bad, &opts("m.json")) {
                Err(EmitError::Shape(e)) => {
                    assert!(e.to_string().starts_with(field), "{e}")
                }
                other => panic!("{h:?} in {field}: {other:?}"),
            }
        }
    }
}

#[test]
fn evil_name_from_the_issue_adds_no_cargo_key() {
    // the writers alone, past validation: the TOML serializer escapes it
    let (m, ir, reference) = clean();
    let evil = "evil\"\nbuild = \"build.rs";
    let k = generate_from_ir(&with_names(&m, evil, "x1", "u1"), &ir, &opts("m.json")).unwrap();
    let cargo = k.file("Cargo.toml").unwrap();
    assert!(!cargo.lines().any(|l| l.starts_with("build")), "{cargo}");
    let back: CargoManifest = toml::from_str(cargo).unwrap();
    assert!(back
        .package
        .description
        .contains("`evil\"\\nbuild = \"build.rs`"));
    check_crate(&k, &reference, evil);
}

#[test]
fn every_rust_crate_writer_keeps_its_structure_on_hostile_text() {
    let (m, ir, reference) = clean();
    for h in hostile() {
        for bad in [
            with_names(&m, &h, "x1", "u1"),
            with_names(&m, "tiny", &h, "u1"),
            with_names(&m, "tiny", "x1", &h),
        ] {
            let k = generate_from_ir(&bad, &ir, &opts("tiny.json")).unwrap();
            check_crate(&k, &reference, &h);
        }
        // the source file name (from the command line) is outside text too
        let k = generate_from_ir(&m, &ir, &opts(&h)).unwrap();
        check_crate(&k, &reference, &h);
    }
}

#[test]
fn smt_comments_stay_comments() {
    let mut g = Graph::with_vars(&["x"]);
    let x = g.var(0);
    let root = g.tanh(x);
    let render = |comments: Vec<String>| {
        Script {
            comments,
            dialect: Dialect::DReal,
            options: vec![],
            graph: &g,
            bounds: &[(-1.0, 1.0)],
            get_model: false,
        }
        .render(&[root], Sharing::DefineFun, |t| format!("(< {} 0.0)", t[0]))
        .unwrap()
    };
    let commands = |s: &str| -> Vec<String> {
        s.lines()
            .filter(|l| !l.starts_with("; "))
            .map(String::from)
            .collect()
    };
    let reference = render(vec!["clean".into()]);
    for h in hostile() {
        let s = render(vec![h.clone()]);
        assert_eq!(commands(&s), commands(&reference), "{h:?}");
        let n_comment_lines = h.lines().count();
        assert_eq!(
            s.lines().filter(|l| l.starts_with("; ")).count(),
            n_comment_lines,
            "{h:?}"
        );
        assert!(s.chars().all(|c| c == '\n' || (' '..='~').contains(&c)));
    }
}

#[test]
fn audit_text_and_queries_keep_their_lines() {
    let (m, _, _) = clean();
    let lines = |m: &Model| {
        let a = emit::audit::audit(m, &deterministic_limits());
        let text = a.render().unwrap();
        let queries = a.validation_queries().unwrap();
        (text, queries)
    };
    let (ref_text, ref_q) = lines(&m);
    for h in hostile() {
        let (text, q) = lines(&with_names(&m, "tiny", &h, "u1"));
        assert_eq!(text.lines().count(), ref_text.lines().count(), "{h:?}");
        assert!(!text.chars().any(|c| c.is_control() && c != '\n'));
        for ((_, a), (_, b)) in q.iter().zip(&ref_q) {
            // the state name is not a plain SMT-LIB symbol: `v_0` stands in
            assert_eq!(a.lines().count(), b.lines().count(), "{h:?}");
        }
    }
}

/// Strings for names: anything, the characters that matter, and near-misses.
fn text() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<String>(),
        "[a-z_\\-\"'\n\r\\[\\]`;)(\0 θ\u{202e}|#<>*]{0,16}",
        "[a-z][a-z0-9_\\-]{0,70}",
        prop::sample::select(hostile()),
    ]
}

fn spec_toml(name: &str, states: &[String], inputs: &[String]) -> String {
    // the spec as a user would write it, the strings quoted by toml itself
    let q = |s: &str| toml::Value::String(s.to_string()).to_string();
    let list = |v: &[String]| v.iter().map(|s| q(s)).collect::<Vec<_>>().join(", ");
    format!(
        "name = {}\nstates = [{}]\ninputs = [{}]\nT = 0.01\nx_lb = [-1.0, -1.0]\nx_ub = [1.0, 1.0]\nu_bar = 1.0\nr = 0.1\n",
        q(name),
        list(states),
        list(inputs)
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, rng_seed: RngSeed::Fixed(1802465137), ..ProptestConfig::default() })]

    /// The fuzz target: a model.json with arbitrary names (and a spec that
    /// may or may not agree) goes through the loader's validation into emit;
    /// either it is refused, or the crate keeps the clean structure. The
    /// writers alone, fed the same text, keep it too.
    #[test]
    fn fuzz_model_names_and_specs_into_emit(
        name in text(), state in text(), input in text(), source in text(),
        spec_name in text(), agree in any::<bool>(),
    ) {
        let (m, ir, reference) = clean();
        let mut h = with_names(&m, &name, &state, &input);
        let spec_for = if agree { name.clone() } else { spec_name.clone() };
        h.system.spec_toml = spec_toml(&spec_for, &h.system.states, &h.system.inputs);
        let json = serde_json::to_string(&ModelFile::from(&h)).unwrap();
        let file: ModelFile = serde_json::from_str(&json).unwrap();
        match Model::try_from(file) {
            Ok(loaded) => {
                prop_assert!(symbolic::names::check_system_name(&name).is_ok());
                prop_assert_eq!(&spec_for, &name);
                let k = generate(&loaded, &opts(&source)).unwrap();
                check_crate(&k, &reference, &name);
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert!(msg.starts_with("system."), "{}", msg);
                prop_assert!(!msg.contains('\n'), "{}", msg);
            }
        }
        let k = generate_from_ir(&h, &ir, &opts(&source)).unwrap();
        check_crate(&k, &reference, &name);
    }
}
