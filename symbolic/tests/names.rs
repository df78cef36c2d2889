//! The name rules (`symbolic::names`) and their use in model validation
//! (`Model::validate`): hostile names (quotes, newlines, `[`, backticks, `;`,
//! `)`, NUL, very long, non-ASCII) are refused with the field named (a
//! summary that disagrees with its `spec_toml` is a model-file check, in
//! `io/tests/model_file.rs`); and a deterministic proptest over arbitrary
//! strings shows that whatever the rules accept is made of `[A-Za-z0-9_-]`
//! only.

mod common;

use common::*;
use proptest::prelude::*;
use proptest::test_runner::RngSeed;
use symbolic::model::{Model, SystemSummary};
use symbolic::names::{check_identifier, check_system_name, NameError, MAX_NAME_LEN};
use symbolic::nn::ShapeError;

/// Names that an attacker would try, one per trick.
fn hostile() -> Vec<String> {
    vec![
        "evil\"\nbuild = \"build.rs".into(),
        "a\"b".into(),
        "a\nb".into(),
        "a\r".into(),
        "[dependencies]".into(),
        "a`b".into(),
        "a;b".into(),
        "a)b".into(),
        "a\0b".into(),
        "x".repeat(MAX_NAME_LEN + 1),
        "θ".into(),
        "naïve".into(),
        "a\u{202e}b".into(),
        "a b".into(),
        "a*/b".into(),
        "<!--".into(),
        String::new(),
    ]
}

fn model() -> Model {
    let mut r = rng(3);
    let (n, m, nz) = (2, 1, 4);
    Model {
        system: SystemSummary {
            name: "pendulum".into(),
            states: vec!["theta".into(), "omega".into()],
            inputs: vec!["u".into()],
            t: 0.005,
            x_lb: vec![-1.0, -1.0],
            x_ub: vec![1.0, 1.0],
            u_bar: 2.0,
            r: 0.1,
            spec_toml: String::new(),
        },
        encoder: random_encoder(&mut r, n, nz, 4, 1, true),
        decoder: random_mlp(&mut r, &[nz, 8, n], true, false),
        clf: random_quadratic_clf(&mut r, nz, 4, 1),
        lifted: random_lifted(&mut r, nz, m, 0.005),
        seed: 3,
        metrics: Default::default(),
        history: vec![],
    }
}

#[test]
fn identifiers_and_slugs() {
    for ok in ["x", "_x1", "theta_dot", "X"] {
        assert_eq!(check_identifier(ok), Ok(()), "{ok}");
    }
    for ok in ["pendulum", "pendulum-like", "3body", "hcw_2"] {
        assert_eq!(check_system_name(ok), Ok(()), "{ok}");
    }
    for bad in ["1x", "x-y", "", "a.b"] {
        assert!(
            matches!(check_identifier(bad), Err(NameError::NotIdentifier { .. })),
            "{bad}"
        );
    }
    assert!(matches!(
        check_identifier("tanh"),
        Err(NameError::FunctionName { .. })
    ));
    assert!(matches!(
        check_system_name("-x"),
        Err(NameError::NotSlug { .. })
    ));
    assert_eq!(check_system_name(""), Err(NameError::Empty));
    assert!(matches!(
        check_system_name(&"a".repeat(MAX_NAME_LEN + 1)),
        Err(NameError::TooLong { len: 65, .. })
    ));
    assert_eq!(check_system_name(&"a".repeat(MAX_NAME_LEN)), Ok(()));
    for h in hostile() {
        assert!(check_identifier(&h).is_err(), "{h:?}");
        assert!(check_system_name(&h).is_err(), "{h:?}");
    }
    // the message shows the name escaped, on one line
    let msg = check_system_name("evil\"\nbuild").unwrap_err().to_string();
    assert!(!msg.contains('\n') && msg.contains("\\n"), "{msg}");
}

#[test]
fn model_validation_refuses_hostile_names_naming_the_field() {
    assert_eq!(model().validate(), Ok(()));
    for h in hostile() {
        for (field, set) in [
            (
                "system.name",
                (|m: &mut Model, h: &str| m.system.name = h.into()) as fn(&mut Model, &str),
            ),
            ("system.states[1]", |m, h| m.system.states[1] = h.into()),
            ("system.inputs[0]", |m, h| m.system.inputs[0] = h.into()),
        ] {
            let mut m = model();
            set(&mut m, &h);
            let err = m.validate().expect_err(field);
            assert!(matches!(err, ShapeError::Name { .. }), "{err:?}");
            let msg = err.to_string();
            assert!(msg.starts_with(field), "{msg:?} should name {field}");
            assert!(!msg.contains('\n'), "{msg:?}");
        }
    }
    let mut m = model();
    m.system.inputs[0] = "theta".into();
    let msg = m.validate().unwrap_err().to_string();
    assert!(
        msg.starts_with("system.inputs[0]") && msg.contains("used twice"),
        "{msg}"
    );
}

// the summary's agreement with its `spec_toml` is a model-file check:
// `io/tests/model_file.rs`

/// What the rules may accept: `[A-Za-z0-9_-]`, nothing else.
fn safe_charset(s: &str) -> bool {
    s.chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
}

fn names() -> impl Strategy<Value = String> {
    prop_oneof![
        any::<String>(),
        "[a-z_\\-\"\n\\[\\]`;)\0 θ]{0,12}",
        "[a-z][a-z0-9_\\-]{0,70}",
        prop::sample::select(hostile()),
    ]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, rng_seed: RngSeed::Fixed(1802465137), ..ProptestConfig::default() })]

    #[test]
    fn accepted_names_are_safe_slugs(s in names()) {
        if check_identifier(&s).is_ok() {
            prop_assert!(safe_charset(&s) && !s.contains('-') && s.len() <= MAX_NAME_LEN);
            prop_assert!(!s.starts_with(|c: char| c.is_ascii_digit()));
        }
        if check_system_name(&s).is_ok() {
            prop_assert!(safe_charset(&s) && !s.is_empty() && s.len() <= MAX_NAME_LEN);
            prop_assert!(!s.starts_with(['-', '_']));
        }
        // a model holding the name validates only if the rules accept it
        let mut m = model();
        m.system.name = s.clone();
        prop_assert_eq!(m.validate().is_ok(), check_system_name(&s).is_ok());
        let mut m = model();
        m.system.states[0] = s.clone();
        prop_assert_eq!(m.validate().is_ok(), check_identifier(&s).is_ok() && s != "omega" && s != "u");
    }
}
