//! Data-only specs (no f and g): what loads, what is refused and how the
//! message reads, where the data come from, X from the data's range, and the
//! plant-free defaults (`clf_origin`).

use std::path::Path;

use frontend::data::{Dataset, Trajectory};
use frontend::spec::{ClfOrigin, DataSource, SpecError, SystemSpec};

/// A two-state data-only spec: `extra` first (so its lines are 1, 2, …).
fn src(extra: &str) -> String {
    format!(
        "{extra}\nname = \"logged\"\nstates = [\"p\", \"q\"]\ninputs = [\"u\"]\nT = 0.01\n\
         u_lb = [-2]\nu_ub = [2]\n"
    )
}

fn parse(text: &str) -> Result<SystemSpec, SpecError> {
    SystemSpec::from_toml_str(text, "examples/x.toml")
}

fn err(text: &str) -> String {
    match parse(text) {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => e.to_string(),
    }
}

/// `origin: line L, column C: ` of the first occurrence of `needle`.
fn pos_of(text: &str, needle: &str) -> String {
    let off = text.find(needle).expect("needle present");
    let before = &text[..off];
    let line = before.matches('\n').count() + 1;
    let col = off - before.rfind('\n').map_or(0, |p| p + 1) + 1;
    format!("examples/x.toml: line {line}, column {col}: ")
}

fn has(msg: &str, parts: &[&str]) {
    assert!(!msg.contains('\n'), "one line: {msg}");
    for p in parts {
        assert!(msg.contains(p), "missing {p:?} in: {msg}");
    }
}

#[test]
fn a_spec_without_f_and_g_loads_as_data_only() {
    let s = parse(&src("data = \"logs.csv\"")).unwrap();
    assert!(!s.has_plant() && s.plant.is_none());
    assert!(s.x_from_data && s.x_lb.is_empty() && s.x_ub.is_empty());
    assert_eq!(s.f_infix(), None);
    let key = s.data.as_ref().unwrap();
    assert_eq!(
        (key.written.as_str(), key.line, key.column),
        ("logs.csv", 1, 8)
    );
    // from_toml_str touches no file: the path stays as written
    assert_eq!(key.path, Path::new("logs.csv"));
    assert_eq!(
        s.data_source(None).unwrap(),
        DataSource::SpecKey("logs.csv".into())
    );
    // --data wins over the key
    assert_eq!(
        s.data_source(Some(Path::new("other.csv"))).unwrap(),
        DataSource::Cli("other.csv".into())
    );
    // everything that needs the plant says so, naming what needed it
    let e = s.require_plant("the closed-loop certificate").unwrap_err();
    has(
        &e.to_string(),
        &[
            "examples/x.toml: the closed-loop certificate needs the plant's dynamics f and g",
            "data-only system",
        ],
    );
    let e = frontend::data::generate(&s, 2, 3, 0)
        .unwrap_err()
        .to_string();
    assert!(e.contains("generating data needs the plant"), "{e}");
}

#[test]
fn no_f_g_and_no_data_is_refused_when_the_data_are_needed() {
    // it parses (the data may still come from --data) ...
    let s = parse(&src("")).unwrap();
    assert_eq!(
        s.data_source(Some(Path::new("logs.csv"))).unwrap(),
        DataSource::Cli("logs.csv".into())
    );
    // ... but without --data it is refused, saying both ways to give data
    let msg = s.data_source(None).unwrap_err().to_string();
    has(
        &msg,
        &[
            "examples/x.toml: line 1, column 1: field `f`: missing, and no data are given",
            "data-only",
            "data = \"file.csv\"",
            "--data FILE",
        ],
    );
    // a spec with a plant generates its data
    let p = parse(&src(
        "f = [\"q\", \"-p\"]\ng = [[\"0\", \"1\"]]\nx_lb = [-1, -1]\nx_ub = [1, 1]",
    ))
    .unwrap();
    assert!(p.has_plant() && !p.x_from_data);
    assert_eq!(p.data_source(None).unwrap(), DataSource::Generate);
}

#[test]
fn f_without_g_and_g_without_f_are_refused() {
    let t = src("f = [\"q\", \"-p\"]");
    has(
        &err(&t),
        &[
            &pos_of(&t, "[\"q\""),
            "field `g`: missing: f is given, so g is needed too",
            "or neither for a data-only system",
        ],
    );
    let t = src("g = [[\"0\", \"1\"]]");
    has(
        &err(&t),
        &[
            &pos_of(&t, "[[\"0\""),
            "field `f`: missing: g is given, so f is needed too",
        ],
    );
}

#[test]
fn explicit_riccati_on_a_data_only_spec_is_refused_and_the_default_becomes_free() {
    let t = src("") + "[network]\nclf_origin = \"riccati\"\n";
    has(
        &err(&t),
        &[
            &pos_of(&t, "\"riccati\""),
            "field `network.clf_origin`: \"riccati\" needs the plant's f and g",
            "data-only",
            "use \"free\"",
        ],
    );
    // the koopcert preset's default is riccati: a data-only spec gets free and is told so
    let s = parse(&src("")).unwrap();
    assert_eq!(s.network.clf_origin, ClfOrigin::Free);
    assert_eq!(s.settings_notes.len(), 1, "{:?}", s.settings_notes);
    let report = s.settings_report();
    assert!(report.contains("clf_origin free"), "{report}");
    assert!(
        report.contains("note: clf_origin free, not the koopcert preset's \"riccati\""),
        "{report}"
    );
    // an explicit free is fine and needs no note
    let s = parse(&(src("") + "[network]\nclf_origin = \"free\"\n")).unwrap();
    assert_eq!(s.network.clf_origin, ClfOrigin::Free);
    assert!(s.settings_notes.is_empty());
    // with f and g the preset keeps riccati
    let p = parse(&src(
        "f = [\"q\", \"-p\"]\ng = [[\"0\", \"1\"]]\nx_lb = [-1, -1]\nx_ub = [1, 1]",
    ))
    .unwrap();
    assert_eq!(p.network.clf_origin, ClfOrigin::Riccati);
    assert!(p.settings_notes.is_empty());
}

#[test]
fn x_may_be_left_out_only_by_a_data_only_spec_and_only_whole() {
    let t = src("f = [\"q\", \"-p\"]\ng = [[\"0\", \"1\"]]");
    has(
        &err(&t),
        &[
            "line 1, column 1: field `x_lb`: missing",
            "only a data-only spec may leave X out",
        ],
    );
    let t = src("x_lb = [-1, -1]");
    has(
        &err(&t),
        &[
            &pos_of(&t, "[-1, -1]"),
            "field `x_ub`: missing: x_lb is given, so x_ub is needed too",
        ],
    );
    // a data-only spec that gives X keeps it
    let s = parse(&src("x_lb = [-1, -1]\nx_ub = [1, 2]")).unwrap();
    assert!(!s.x_from_data);
    assert_eq!(s.x_ub, vec![1.0, 2.0]);
}

fn data(states: &[[f64; 2]]) -> Dataset {
    Dataset {
        n: 2,
        m: 1,
        trajectories: vec![Trajectory {
            states: states.iter().map(|x| x.to_vec()).collect(),
            inputs: vec![vec![0.0]; states.len() - 1],
        }],
    }
}

#[test]
fn x_from_the_data_is_the_range_enlarged_to_contain_zero() {
    let mut s = parse(&src("data = \"logs.csv\"")).unwrap();
    // p in [0.5, 2] → [0, 2]; q in [-1, -0.5] → [-1, 0]
    let d = data(&[[0.5, -1.0], [2.0, -0.5], [1.0, -0.75]]);
    let warning = s.box_from_data(&d).unwrap().expect("a warning");
    assert_eq!(s.x_lb, vec![0.0, -1.0]);
    assert_eq!(s.x_ub, vec![2.0, 0.0]);
    assert!(
        warning.contains("examples/x.toml: warning: x_lb, x_ub not given")
            && warning.contains("X = [0, 2] × [-1, 0]")
            && warning.contains("3 logged states"),
        "{warning}"
    );
    // done once; a spec that gives X is left alone
    assert_eq!(s.box_from_data(&d).unwrap(), None);
    let mut given = parse(&src("x_lb = [-1, -1]\nx_ub = [1, 1]")).unwrap();
    assert_eq!(given.box_from_data(&d).unwrap(), None);
    assert_eq!(given.x_lb, vec![-1.0, -1.0]);
    // a straddling range is kept as it is
    let mut s = parse(&src("")).unwrap();
    s.box_from_data(&data(&[[-0.5, 3.0], [0.25, -2.0]]))
        .unwrap();
    assert_eq!((s.x_lb, s.x_ub), (vec![-0.5, -2.0], vec![0.25, 3.0]));
    // without an r key, r follows the data's box (a tenth of its smallest
    // half-width, at most 0.1); a given r is kept
    let mut s = parse(&src("")).unwrap();
    assert!(s.r_defaulted);
    s.box_from_data(&data(&[[-0.002, 3.0], [0.002, -2.0]]))
        .unwrap();
    assert_eq!(s.r, 0.0002);
    let mut s = parse(&src("r = 0.05")).unwrap();
    s.box_from_data(&data(&[[-0.002, 3.0], [0.002, -2.0]]))
        .unwrap();
    assert_eq!(s.r, 0.05);
    // a state that is 0 throughout leaves an empty side: refused
    let mut s = parse(&src("")).unwrap();
    let e = s
        .box_from_data(&data(&[[0.0, 1.0], [0.0, -1.0]]))
        .unwrap_err()
        .to_string();
    has(&e, &["field `x_lb`", "state 'p' is 0 throughout the data"]);
}

#[test]
fn the_data_key_is_resolved_against_the_spec_folder_and_must_be_readable() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("specs");
    std::fs::create_dir(&dir).unwrap();
    std::fs::write(dir.join("logs.csv"), "traj,x1,x2,u1\n0,0,0,0\n0,1,1,0\n").unwrap();
    let spec = dir.join("plant.toml");
    std::fs::write(&spec, src("data = \"logs.csv\"")).unwrap();
    let s = SystemSpec::from_file(&spec).unwrap();
    assert_eq!(s.data.as_ref().unwrap().path, dir.join("logs.csv"));
    assert_eq!(
        s.data_source(None).unwrap(),
        DataSource::SpecKey(dir.join("logs.csv"))
    );
    let s = frontend::spec::load(spec.to_str().unwrap()).unwrap();
    assert_eq!(s.data.as_ref().unwrap().path, dir.join("logs.csv"));

    // missing file: the spec file, line, column and field, and the resolved path
    let text = src("# logged on the bench\ndata = \"nope.csv\"");
    std::fs::write(&spec, &text).unwrap();
    let e = SystemSpec::from_file(&spec).unwrap_err().to_string();
    has(
        &e,
        &[
            &format!("{}: line 2, column 8: field `data`", spec.display()),
            "cannot read the data file 'nope.csv'",
            &dir.join("nope.csv").display().to_string(),
        ],
    );
    let e = frontend::spec::load(spec.to_str().unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("line 2, column 8: field `data`"), "{e}");
    // a folder is not a data file
    std::fs::write(&spec, src("data = \".\"")).unwrap();
    let e = SystemSpec::from_file(&spec).unwrap_err().to_string();
    assert!(
        e.contains("field `data`") && e.contains("not a regular file"),
        "{e}"
    );
    // wrong type and empty path
    assert!(err(&src("data = 3")).contains("field `data`: expected a string"));
    assert!(err(&src("data = \" \"")).contains("field `data`: empty path"));
}

#[test]
fn a_data_only_summary_passes_the_model_files_spec_check() {
    let text = src("data = \"logs.csv\"");
    let mut s = parse(&text).unwrap();
    s.box_from_data(&data(&[[-1.0, 0.5], [2.0, -0.5]])).unwrap();
    let summary = s.summary();
    // the recorded spec gives no X: the data's X is not compared
    koopcert_io::model::check_spec(&summary).unwrap();
    assert_eq!(summary.x_lb, vec![-1.0, -0.5]);
}
