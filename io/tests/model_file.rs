//! The model file format (`koopcert_io::model`): every committed
//! `model.json` loads and saves back to the same bytes; the file-level
//! checks (format tag, the summary's agreement with its `spec_toml`) name the
//! field; serde errors keep the file, line and column.

use std::path::{Path, PathBuf};

use koopcert_io::model::{check_spec, validate, ModelFile, MODEL_FORMAT};
use koopcert_io::{load_model, model_bytes, parse_model, IoError};
use symbolic::model::{Model, SystemSummary};
use test_support::{synthetic_model, SyntheticSpec};

/// The workspace root (io/ is one level down).
fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// Every committed `model.json` (`git ls-files`; without git, the
/// fixtures folder's).
fn committed_models() -> Vec<PathBuf> {
    let out = std::process::Command::new("git")
        .arg("-C")
        .arg(root())
        .args(["ls-files", "-z"])
        .output();
    match out {
        Ok(o) if o.status.success() => o
            .stdout
            .split(|&b| b == 0)
            .map(|p| String::from_utf8_lossy(p).into_owned())
            .filter(|p| p == "model.json" || p.ends_with("/model.json"))
            .map(|p| root().join(p))
            .collect(),
        _ => vec![root().join("verify/benches/fixtures/pendulum/model.json")],
    }
}

#[test]
fn every_committed_model_loads_and_saves_to_the_same_bytes() {
    let models = committed_models();
    assert!(!models.is_empty(), "no committed model.json found");
    let dir = tempfile::tempdir().unwrap();
    for path in models {
        let (model, bytes) = load_model(&path).unwrap();
        assert_eq!(
            model_bytes(&model).unwrap(),
            bytes,
            "{}: re-serialised bytes differ",
            path.display()
        );
        let copy = dir.path().join("model.json");
        let written = koopcert_io::save_model(&copy, &model).unwrap();
        assert_eq!(written, bytes, "{}", path.display());
        assert_eq!(std::fs::read(&copy).unwrap(), bytes, "{}", path.display());
        // the conversions are inverse to each other on a valid file
        let file: ModelFile = serde_json::from_slice(&bytes).unwrap();
        let back = Model::try_from(file.clone()).unwrap();
        assert_eq!(back, model, "{}", path.display());
        assert_eq!(ModelFile::from(&back), file, "{}", path.display());
    }
}

/// The pendulum-like model of `symbolic/tests/names.rs` (states `theta`,
/// `omega`, input `u`, X = [-1, 1]², ū = 2, r = 0.1, T = 0.005).
fn model() -> Model {
    let mut m = synthetic_model(&SyntheticSpec {
        name: "pendulum".into(),
        n_state: 2,
        n_input: 1,
        n_lifted: 4,
        hidden: vec![4],
        clf_rows: 1,
        half_width: 1.0,
        t: 0.005,
        seed: 3,
        input_affine: false,
    });
    m.system.states = vec!["theta".into(), "omega".into()];
    m.system.inputs = vec!["u".into()];
    m.system.u_bar = 2.0;
    m.system.r = 0.1;
    m
}

const SPEC: &str = r#"
name = "pendulum"
states = ["theta", "omega"]
inputs = ["u"]
T = 0.005
f = ["omega", "-sin(theta)"]
g = [["0", "1"]]
x_lb = [-1.0, -1]
x_ub = [1.0, 1.0]
u_lb = [-2.0]
u_ub = [2.0]
u_bar = 2.0
r = 0.1
"#;

/// Moved from `symbolic/tests/names.rs` with the spec check.
#[test]
fn summary_must_agree_with_its_spec() {
    let mut m = model();
    m.system.spec_toml = SPEC.into();
    assert_eq!(validate(&m), Ok(()));
    let check = |f: &dyn Fn(&mut SystemSummary), field: &str| {
        let mut bad = m.clone();
        f(&mut bad.system);
        let msg = validate(&bad).expect_err(field).to_string();
        assert!(
            msg.starts_with(field) && msg.contains("system.spec_toml has"),
            "{msg:?} should name {field}"
        );
        // the error is check_spec's
        assert_eq!(check_spec(&bad.system).unwrap_err().to_string(), msg);
    };
    check(&|s| s.name = "cartpole".into(), "system.name");
    check(&|s| s.states.swap(0, 1), "system.states");
    check(&|s| s.inputs[0] = "v".into(), "system.inputs");
    check(&|s| s.t = 0.01, "system.t");
    check(&|s| s.x_lb[1] = -2.0, "system.x_lb");
    check(&|s| s.x_ub[0] = 2.0, "system.x_ub");
    check(&|s| s.u_bar = 1.0, "system.u_bar");
    check(&|s| s.r = 0.2, "system.r");
    // the spec's own name is the one the spec parser would refuse
    check(
        &|s| s.spec_toml = SPEC.replace("\"pendulum\"", "\"evil\\\"\""),
        "system.name",
    );
    let mut bad = m.clone();
    bad.system.spec_toml = "name = [".into();
    let msg = validate(&bad).unwrap_err().to_string();
    assert!(msg.starts_with("system.spec_toml: not a spec"), "{msg}");
}

/// Moved from `symbolic/tests/tape_nn.rs` with the format tag.
#[test]
fn a_wrong_format_tag_names_the_field() {
    let mut file = ModelFile::from(&model());
    assert_eq!(file.format, MODEL_FORMAT);
    file.format = "other/0".into();
    let msg = Model::try_from(file.clone()).unwrap_err().to_string();
    assert!(
        msg.starts_with("format") && msg.contains("koopcert-model/1"),
        "{msg}"
    );
    let bytes = serde_json::to_vec_pretty(&file).unwrap();
    let e = parse_model(Path::new("m.json"), &bytes).unwrap_err();
    assert!(matches!(e, IoError::Shape { .. }), "{e}");
    assert!(
        e.to_string().starts_with("m.json: format: 'other/0'"),
        "{e}"
    );
}

#[test]
fn serde_errors_deep_in_the_file_keep_line_and_column() {
    let text = String::from_utf8(model_bytes(&model()).unwrap()).unwrap();
    let line = text
        .lines()
        .position(|l| l.contains("\"activation\": \"tanh\""))
        .unwrap()
        + 1;
    let bad = text.replacen("\"activation\": \"tanh\"", "\"activation\": \"relu\"", 1);
    let e = parse_model(Path::new("m.json"), bad.as_bytes()).unwrap_err();
    assert!(
        matches!(e, IoError::Json { line: l, .. } if l == line),
        "{e}"
    );
    let msg = e.to_string();
    assert!(
        msg.starts_with(&format!("m.json:{line}:"))
            && msg.contains("unknown variant `relu`, expected `tanh` or `linear`"),
        "{msg}"
    );
    let bad = text.replacen("\"kind\": \"quadratic\"", "\"kind\": \"cubic\"", 1);
    let msg = parse_model(Path::new("m.json"), bad.as_bytes())
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("m.json:") && msg.contains("unknown variant `cubic`"),
        "{msg}"
    );
}

/// With an operating point the summary's X is the spec's X less `x_eq`
/// (the spec parser's deviations); an `x_eq` with expressions is left to the
/// spec parser.
#[test]
fn summary_x_is_the_spec_x_less_its_operating_point() {
    let mut m = model();
    m.system.spec_toml = SPEC
        .replace("x_lb = [-1.0, -1]", "x_lb = [2.0, -1]")
        .replace("x_ub = [1.0, 1.0]", "x_ub = [4.0, 1.0]")
        .replace("u_bar = 2.0", "u_bar = 2.0\nx_eq = [3.0, 0]");
    m.system.x_lb = vec![-1.0, -1.0];
    m.system.x_ub = vec![1.0, 1.0];
    assert_eq!(check_spec(&m.system), Ok(()));
    let mut unshifted = m.clone();
    unshifted.system.x_lb = vec![2.0, -1.0];
    let msg = check_spec(&unshifted.system).unwrap_err().to_string();
    assert!(msg.starts_with("system.x_lb"), "{msg}");
    let mut expr = unshifted.clone();
    expr.system.spec_toml = expr
        .system
        .spec_toml
        .replace("x_eq = [3.0, 0]", "x_eq = [\"pi\", 0]");
    assert_eq!(check_spec(&expr.system), Ok(()));
}

/// The spec parser takes constant expressions over `[params]` for `x_lb`,
/// `x_ub` and `u_bar` (and `u_lb`, `u_ub`, which the summary does not
/// copy): such a bound is the spec parser's to evaluate and is not
/// compared, while the bounds written as numbers still are. A run whose spec
/// wrote `x_lb = ["delta0 - 0.8", -0.01]` once failed here when it read its
/// own model back.
#[test]
fn bounds_written_as_expressions_are_left_to_the_spec_parser() {
    let mut m = model();
    m.system.spec_toml = SPEC
        .replace("x_lb = [-1.0, -1]", "x_lb = [\"-w\", -1]")
        .replace("u_lb = [-2.0]", "u_lb = [\"-2 * w\"]")
        .replace("u_bar = 2.0", "u_bar = \"2 * w\"")
        + "[params]\nw = 1.0\n";
    assert!(m.system.spec_toml.contains("x_lb = [\"-w\", -1]"));
    assert_eq!(check_spec(&m.system), Ok(()));
    // an expression hides only its own entry's list from the comparison:
    // x_ub is still numbers and still compared
    let mut bad = m.clone();
    bad.system.x_ub[0] = 2.0;
    let msg = check_spec(&bad.system).unwrap_err().to_string();
    assert!(msg.starts_with("system.x_ub"), "{msg}");
    // and a wrong type is still an error naming the field
    let mut bad = m.clone();
    bad.system.spec_toml = bad
        .system
        .spec_toml
        .replace("x_lb = [\"-w\", -1]", "x_lb = 3");
    let msg = check_spec(&bad.system).unwrap_err().to_string();
    assert!(msg.starts_with("system.spec_toml: not a spec"), "{msg}");
}
