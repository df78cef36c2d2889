//! The load-time checks of a spec (`frontend/src/spec/checks.rs`, rules in
//! `docs/spec-format.md` "Load-time checks"): one example per error, with
//! the message's origin, line, column, field and the value it shows.

use frontend::spec::{builtin, builtin_names, SystemSpec};

/// A two-state spec with `dynamics` (the `f`, `g` and any extra top-level
/// lines) first, so the expressions sit on lines 1 and 2.
fn spec_src(dynamics: &str) -> String {
    format!(
        "{dynamics}\nname = \"t\"\nstates = [\"p\", \"q\"]\ninputs = [\"u\"]\nT = 0.01\n\
         x_lb = [-1, -1]\nx_ub = [1, 1]\nu_lb = [-2]\nu_ub = [2]\n\n[params]\na = 2.0\n"
    )
}

fn err_of(dynamics: &str) -> String {
    match SystemSpec::from_toml_str(&spec_src(dynamics), "examples/x.toml") {
        Ok(_) => panic!("accepted: {dynamics}"),
        Err(e) => e.to_string(),
    }
}

fn warnings_of(dynamics: &str) -> Vec<String> {
    SystemSpec::from_toml_str(&spec_src(dynamics), "examples/x.toml")
        .unwrap_or_else(|e| panic!("refused: {e}"))
        .warnings
        .iter()
        .map(|w| w.to_string())
        .collect()
}

/// 1-based (line, column) of the first occurrence of `needle` in `src`.
fn pos_of(src: &str, needle: &str) -> String {
    let off = src.find(needle).expect("needle present");
    let before = &src[..off];
    let line = before.matches('\n').count() + 1;
    let col = off - before.rfind('\n').map_or(0, |p| p + 1) + 1;
    format!("examples/x.toml: line {line}, column {col}: ")
}

fn assert_has(msg: &str, parts: &[&str]) {
    assert!(!msg.contains('\n'), "one line: {msg}");
    for p in parts {
        assert!(msg.contains(p), "missing {p:?} in: {msg}");
    }
}

#[test]
fn builtins_pass_without_warnings() {
    for name in builtin_names() {
        let s = builtin(name).expect("built-in loads");
        assert!(s.warnings.is_empty(), "{name}: {:?}", s.warnings);
    }
}

#[test]
fn division_by_constant_zero_is_refused() {
    let d = "f = [\"a/0\", \"-p\"]\ng = [[\"0\", \"1\"]]";
    let msg = err_of(d);
    assert_has(
        &msg,
        &[
            &pos_of(&spec_src(d), "a/0"),
            "field `f[0]`: division by zero: the denominator `0.0` is 0 everywhere on X",
            "enclosure [0, 0]",
        ],
    );
}

#[test]
fn division_by_zero_at_the_origin_is_refused() {
    let d = "f = [\"q\", \"-p\"]\ng = [[\"0\", \"1/p\"]]";
    let msg = err_of(d);
    assert_has(
        &msg,
        &[
            &pos_of(&spec_src(d), "1/p"),
            "field `g[0][1]`: division by zero: the denominator `p` is 0 at x = (p = 0, q = 0)",
        ],
    );
}

#[test]
fn denominator_changing_sign_in_x_is_refused() {
    let d = "f = [\"q\", \"-p/(p - 0.3)\"]\ng = [[\"0\", \"1\"]]";
    let msg = err_of(d);
    assert_has(
        &msg,
        &[
            &pos_of(&spec_src(d), "-p/(p - 0.3)"),
            "field `f[1]`: division by zero: the denominator `p - 0.3` is continuous on X",
            "positive at x = (p = 1",
            "negative at x = (p = 0",
        ],
    );
}

#[test]
fn sqrt_of_a_negative_is_refused() {
    let d = "f = [\"q\", \"sqrt(p)\"]\ng = [[\"0\", \"1\"]]";
    let msg = err_of(d);
    assert_has(
        &msg,
        &[
            &pos_of(&spec_src(d), "sqrt(p)"),
            "field `f[1]`: sqrt of a negative number: its argument `p` is -1 at x = (p = -1",
        ],
    );
}

#[test]
fn overflow_at_a_point_of_x_is_refused() {
    let d = "f = [\"q\", \"exp(1000*p) - 1\"]\ng = [[\"0\", \"1\"]]";
    let msg = err_of(d);
    assert_has(
        &msg,
        &[
            &pos_of(&spec_src(d), "exp(1000"),
            "field `f[1]`: evaluates to inf at x = (p = 1, q = -1) in X",
        ],
    );
}

#[test]
fn non_equilibrium_origin_is_refused() {
    // the example: one state, f = ["a + 1"]
    let src = "name = \"t\"\nstates = [\"a\"]\ninputs = [\"u\"]\nT = 0.01\nf = [\"a + 1\"]\n\
               g = [[\"1\"]]\nx_lb = [-1]\nx_ub = [1]\nu_lb = [-1]\nu_ub = [1]\n";
    let msg = SystemSpec::from_toml_str(src, "examples/x.toml")
        .unwrap_err()
        .to_string();
    assert_has(
        &msg,
        &[
            "examples/x.toml: line 5, column 7: field `f[0]`: f[0] = 1 at the origin",
            "the origin must be an equilibrium, f(0) = 0",
        ],
    );
    // a parameter offset in the second state
    let d = "f = [\"q\", \"-p + a\"]\ng = [[\"0\", \"1\"]]";
    assert_has(
        &err_of(d),
        &[
            &pos_of(&spec_src(d), "-p + a"),
            "field `f[1]`: f[1] = 2 at the origin (dq/dt at x = 0, u = 0",
        ],
    );
}

#[test]
fn rounding_size_offset_at_the_origin_is_a_warning() {
    let w = warnings_of("f = [\"q\", \"-p + sin(3.141592653589793)\"]\ng = [[\"0\", \"1\"]]");
    assert_eq!(w.len(), 1, "{w:?}");
    assert_has(
        &w[0],
        &[
            "examples/x.toml: line 1, column 12: warning: field `f[1]`",
            "f[1] = 1.2246467991473532e-16 at the origin",
        ],
    );
}

#[test]
fn input_acting_on_nothing_is_refused() {
    let d = "f = [\"q\", \"-p\"]\ng = [[\"0\", \"0 * p\"]]";
    let msg = err_of(d);
    assert_has(
        &msg,
        &[
            &pos_of(&spec_src(d), "[\"0\", \"0 * p\"]"),
            "field `g[0]`: input 'u' acts on nothing: every entry of its column g[0] is 0 on X",
        ],
    );
}

#[test]
fn frozen_state_is_refused() {
    let d = "f = [\"0\", \"-q\"]\ng = [[\"0\", \"1\"]]";
    let msg = err_of(d);
    assert_has(
        &msg,
        &[
            "examples/x.toml: line 1, column 7: field `f[0]`",
            "state 'p' never changes: f[0] and every g[i][0] are 0 on X",
        ],
    );
}

#[test]
fn state_no_input_reaches_is_a_warning() {
    let d = "f = [\"-p\", \"-q\"]\ng = [[\"0\", \"1\"]]";
    let w = warnings_of(d);
    assert_eq!(w.len(), 1, "{w:?}");
    assert_has(
        &w[0],
        &[
            &pos_of(&spec_src(d), "\"p\", \"q\"]"),
            "warning: field `states[0]`: no input can influence state 'p'",
        ],
    );
    assert!(
        !w[0].contains("appears in no expression"),
        "p occurs in f[0]: {}",
        w[0]
    );
    // a cart-like position that appears nowhere but is driven through its velocity
    assert!(warnings_of("f = [\"q\", \"0\"]\ng = [[\"0\", \"1\"]]").is_empty());
}

#[test]
fn u_bar_beyond_u_is_refused() {
    let d = "f = [\"q\", \"-p\"]\ng = [[\"0\", \"1\"]]\nu_bar = 3";
    let msg = err_of(d);
    assert_has(
        &msg,
        &[
            "examples/x.toml: line 3, column 9: field `u_bar`",
            "ū = 3 is larger than every ‖u‖₂ with u in U (at most 2)",
        ],
    );
}

#[test]
fn u_bar_ball_outside_u_is_a_warning() {
    let src = spec_src("f = [\"q\", \"-p\"]\ng = [[\"0\", \"1\"]]\nu_bar = 1.5")
        .replace("u_lb = [-2]", "u_lb = [-1]");
    let s = SystemSpec::from_toml_str(&src, "examples/x.toml").unwrap();
    assert_eq!(s.warnings.len(), 1, "{:?}", s.warnings);
    assert_has(
        &s.warnings[0].to_string(),
        &[
            "examples/x.toml: line 3, column 9: warning: field `u_bar`",
            "‖u‖₂ ≤ ū = 1.5 lie outside U = [-1, 2]",
            "the ball fits for ū ≤ 1",
        ],
    );
}

#[test]
fn box_without_origin_is_refused() {
    let src = spec_src("f = [\"q\", \"-p\"]\ng = [[\"0\", \"1\"]]")
        .replace("x_lb = [-1, -1]", "x_lb = [0.5, -1]");
    let msg = SystemSpec::from_toml_str(&src, "examples/x.toml")
        .unwrap_err()
        .to_string();
    assert_has(
        &msg,
        &[
            &pos_of(&src, "[1, 1]"),
            "field `x_ub[0]`: the box X must contain the origin, found [0.5, 1] for state 0",
        ],
    );
}

#[test]
fn loose_intervals_are_not_refused() {
    // the enclosure of 2 + cos(p) excludes 0 outright; that of p^2 - 2p + 2
    // over [-1, 1] is [-1, 5] but bisection shows it positive
    assert!(warnings_of("f = [\"q\", \"-p/(2 + cos(p))\"]\ng = [[\"0\", \"1\"]]").is_empty());
    assert!(
        warnings_of("f = [\"q\", \"-p/(p^2 - 2*p + 2)\"]\ng = [[\"0\", \"1/(q^2 + 1)\"]]")
            .is_empty()
    );
    // (p - q)^2 + 0.001 written expanded stays unproved near p = q: a warning, not an error
    let d = "f = [\"q\", \"-p/(p^2 - 2*p*q + q^2 + 0.001)\"]\ng = [[\"0\", \"1\"]]";
    let w = warnings_of(d);
    assert_eq!(w.len(), 1, "{w:?}");
    assert_has(
        &w[0],
        &[
            &pos_of(&spec_src(d), "-p/("),
            "warning: field `f[1]`: interval arithmetic could not keep the denominator",
            "away from 0 on X",
        ],
    );
}

/// A spec over `x_lb`, `x_ub` with an optional `r` line.
fn box_spec(x_lb: &str, x_ub: &str, r: Option<&str>) -> String {
    format!(
        "name = \"t\"\nstates = [\"p\", \"q\"]\ninputs = [\"u\"]\nT = 0.01\n\
         f = [\"q\", \"p\"]\ng = [[\"0\", \"1\"]]\nx_lb = {x_lb}\nx_ub = {x_ub}\n\
         u_lb = [-2]\nu_ub = [2]\n{}",
        r.map_or(String::new(), |r| format!("r = {r}\n"))
    )
}

#[test]
fn the_default_r_is_a_tenth_of_the_smallest_half_width_when_below_0_1() {
    let r_of = |lb: &str, ub: &str| {
        let s = SystemSpec::from_toml_str(&box_spec(lb, ub, None), "examples/x.toml").unwrap();
        assert!(s.r_defaulted);
        assert!(s.warnings.is_empty(), "{:?}", s.warnings);
        s.r
    };
    // the unit box and larger ones keep 0.1
    assert_eq!(r_of("[-1, -1]", "[1, 1]"), 0.1);
    assert_eq!(r_of("[-10, -10]", "[10, 10]"), 0.1);
    // a gap of ±3 mm written in metres: 0.1 would swallow the whole box
    // (one significant digit, so that it prints as written)
    assert_eq!(r_of("[-0.003, -0.1]", "[0.003, 0.1]"), 0.0003);
    // an asymmetric side counts by its width (here 0.5: a tenth of the
    // half-width is 0.025, rounded down to 0.02)
    assert_eq!(r_of("[-0.1, -1]", "[0.4, 1]"), 0.02);
    assert_eq!(r_of("[-0.7, -1]", "[0.7, 1]"), 0.07);
    // a given r is kept as it is
    let s =
        SystemSpec::from_toml_str(&box_spec("[-1, -1]", "[1, 1]", Some("0.3")), "x.toml").unwrap();
    assert!(!s.r_defaulted);
    assert_eq!(s.r, 0.3);
}

#[test]
fn a_ball_that_reaches_the_boundary_of_x_is_a_warning() {
    let src = box_spec("[-0.003, -0.1]", "[0.003, 0.1]", Some("0.1"));
    let s = SystemSpec::from_toml_str(&src, "examples/x.toml").unwrap();
    assert_eq!(s.warnings.len(), 1, "{:?}", s.warnings);
    let w = s.warnings[0].to_string();
    assert!(w.starts_with(&pos_of(&src, "0.1\n")), "{w}");
    assert_has(
        &w,
        &[
            "warning: field `r`",
            "r = 0.1 reaches the boundary of X along state 'p' (X = [-0.003, 0.003])",
            "give an r below 0.003",
        ],
    );
    // just inside: no warning; r = 0 excludes nothing
    for r in ["0.0029", "0"] {
        let src = box_spec("[-0.003, -0.1]", "[0.003, 0.1]", Some(r));
        let s = SystemSpec::from_toml_str(&src, "examples/x.toml").unwrap();
        assert!(s.warnings.is_empty(), "r = {r}: {:?}", s.warnings);
    }
}

#[test]
fn the_default_horizon_is_4000_sample_times() {
    // T = 0.01 in box_spec
    let s = SystemSpec::from_toml_str(&box_spec("[-1, -1]", "[1, 1]", None), "x.toml").unwrap();
    assert_eq!(s.closed_loop_horizon, 40.0);
    let given = box_spec("[-1, -1]", "[1, 1]", None) + "closed_loop_horizon = 3.5\n";
    let s = SystemSpec::from_toml_str(&given, "x.toml").unwrap();
    assert_eq!(s.closed_loop_horizon, 3.5);
    for name in ["pendulum", "hcw", "cartpole"] {
        assert_eq!(builtin(name).unwrap().closed_loop_horizon, 20.0, "{name}");
    }
}

#[test]
fn log_of_a_number_at_most_0_is_refused() {
    // a non-integer power is exp(p log a): its base must be > 0 on X
    let d = "f = [\"q\", \"(0.5 + p)^0.3 - 0.5^0.3\"]\ng = [[\"0\", \"1\"]]";
    let msg = err_of(d);
    assert_has(
        &msg,
        &[
            &pos_of(&spec_src(d), "(0.5 + p)^0.3"),
            "field `f[1]`: log of a number ≤ 0",
            "its argument `0.5 + p` is -0.5 at x = (p = -1",
        ],
    );
    // log written out, ≤ 0 everywhere on X
    let msg = err_of("f = [\"q\", \"log(-2 - p^2) * p\"]\ng = [[\"0\", \"1\"]]");
    assert_has(&msg, &["log of a number ≤ 0", "≤ 0 everywhere on X"]);
}

#[test]
fn atan_log_and_real_powers_on_their_domain_pass() {
    // every argument provably in its domain on X = [-1, 1]^2: no warning
    let d = "f = [\"q\", \"-atan(3*p) + log(2 + cos(p)) - log(3) - (1.5 + q)^2.5 + 1.5^2.5\"]\n\
             g = [[\"0\", \"1 / (1.1 + p)^0.7\"]]";
    assert!(warnings_of(d).is_empty(), "{:?}", warnings_of(d));
    // bisection is needed where the enclosure of the base over X reaches 0
    let loose = "f = [\"q\", \"-p\"]\ng = [[\"0\", \"(p^2 - 2*p + 2)^1.5\"]]";
    assert!(warnings_of(loose).is_empty(), "{:?}", warnings_of(loose));
}

#[test]
fn a_linearisation_that_is_not_stabilisable_switches_the_preset_origin_term() {
    // A = 0, B = e_p: the mode along q (λ = 0) is not reached linearly
    let d = "f = [\"q^2\", \"p * q\"]\ng = [[\"1\", \"0\"]]";
    let spec = SystemSpec::from_toml_str(&spec_src(d), "examples/x.toml").unwrap();
    assert_eq!(spec.network.clf_origin, frontend::spec::ClfOrigin::Free);
    assert!(
        spec.settings_notes
            .iter()
            .any(|n| n.contains("linearisation at 0 is not stabilisable")),
        "{:?}",
        spec.settings_notes
    );
    let w: Vec<String> = spec.warnings.iter().map(|w| w.to_string()).collect();
    assert_eq!(w.len(), 1, "{w:?}");
    assert_has(
        &w[0],
        &[
            "warning: field `f`",
            "eigenvalues 0.0000, 0.0000",
            "is not stabilisable",
            "Brockett",
        ],
    );
    // an explicit "riccati" is refused at the key
    let src = spec_src(d) + "\n[network]\nclf_origin = \"riccati\"\n";
    let msg = match SystemSpec::from_toml_str(&src, "examples/x.toml") {
        Ok(_) => panic!("accepted"),
        Err(e) => e.to_string(),
    };
    assert_has(
        &msg,
        &[
            &pos_of(&src, "\"riccati\"\n"),
            "field `network.clf_origin`",
            "needs a stabilisable linearisation",
            "use \"free\"",
        ],
    );
    // a stabilisable one (q reached through the coupling q' = p) keeps the Riccati term
    let ok = "f = [\"q^2\", \"p\"]\ng = [[\"1\", \"0\"]]";
    let spec = SystemSpec::from_toml_str(&spec_src(ok), "examples/x.toml").unwrap();
    assert_eq!(spec.network.clf_origin, frontend::spec::ClfOrigin::Riccati);
    assert!(spec.warnings.is_empty(), "{:?}", spec.warnings);
}
