//! The spec parser uses the shared name rules (`symbolic::names`): hostile
//! system, state and input names are refused with the field named, on one
//! line; and every built-in spec's summary agrees with its own text under the
//! model loaders' check (`koopcert_io::model::check_spec`).

use frontend::spec::{builtin, builtin_names, SystemSpec};

const MINI: &str = r#"name = "mini"
states = ["p", "q"]
inputs = ["u"]
T = 0.01
f = ["q", "-sin(p)"]
g = [["0", "1"]]
x_lb = [-1, -1]
x_ub = [1, 1]
u_lb = [-3]
u_ub = [2]
"#;

fn quoted(s: &str) -> String {
    toml::Value::String(s.to_string()).to_string()
}

#[test]
fn hostile_names_are_refused_naming_the_field() {
    SystemSpec::from_toml_str(MINI, "mini.toml").unwrap();
    let hostile = [
        "evil\"\nbuild = \"build.rs".to_string(),
        "a\"b".into(),
        "a\nb".into(),
        "[dependencies]".into(),
        "a`b".into(),
        "a;b".into(),
        "a)b".into(),
        "a\0b".into(),
        "x".repeat(65),
        "θ".into(),
        "a b".into(),
        String::new(),
    ];
    for h in &hostile {
        for (field, src) in [
            ("`name`", MINI.replace("\"mini\"", &quoted(h))),
            (
                "`states[0]`",
                MINI.replace("[\"p\", ", &format!("[{}, ", quoted(h))),
            ),
            (
                "`inputs[0]`",
                MINI.replace("[\"u\"]", &format!("[{}]", quoted(h))),
            ),
        ] {
            let msg = SystemSpec::from_toml_str(&src, "x.toml")
                .expect_err(field)
                .to_string();
            assert!(msg.contains(&format!("field {field}")), "{msg}");
            assert!(!msg.contains('\n'), "{msg:?}");
        }
    }
    // dashes are fine in a system name, not in a state name
    SystemSpec::from_toml_str(&MINI.replace("\"mini\"", "\"mini-2\""), "x.toml").unwrap();
    let msg = SystemSpec::from_toml_str(&MINI.replace("\"p\"", "\"p-1\""), "x.toml")
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("field `states[0]`: 'p-1' is not a valid name"),
        "{msg}"
    );
}

#[test]
fn builtin_summaries_agree_with_their_spec_text() {
    for name in builtin_names() {
        let s = builtin(name).unwrap();
        koopcert_io::model::check_spec(&s.summary()).unwrap();
        s.summary().validate_names().unwrap();
    }
    let mini = SystemSpec::from_toml_str(MINI, "mini.toml")
        .unwrap()
        .summary();
    koopcert_io::model::check_spec(&mini).unwrap();
    let mut other = mini.clone();
    other.name = "maxi".into();
    let msg = koopcert_io::model::check_spec(&other)
        .unwrap_err()
        .to_string();
    assert!(
        msg.starts_with("system.name: 'maxi' but system.spec_toml has 'mini'"),
        "{msg}"
    );
}
