//! A spec written around an operating point (`x_eq`, `u_eq`): f, g, X and U
//! in the plant's own coordinates, the tool's plant, X and U in the
//! deviations from it. The reference is the same plant shifted by hand.

use frontend::spec::SystemSpec;

/// A pendulum in its own angle θ (0 hanging), balanced upright at θ = π
/// with a constant torque bias b that u_eq cancels:
/// `θ' = ω`, `ω' = −(g/l) sin θ − d ω + b + u/(m l²)`.
const PLANT: &str = r#"
name = "upright"
states = ["theta", "omega"]
inputs = ["tau"]
T = 0.01
f = ["omega", "-(g / l) * sin(theta) - d * omega + bias"]
g = [["0", "1 / (m * l^2)"]]
x_eq = ["pi", 0]
u_eq = ["-bias * m * l^2"]
x_lb = [2.5, -2.0]
x_ub = [3.5, 2.0]
u_lb = [-3.0]
u_ub = [1.0]
[params]
g = 9.81
l = 0.5
m = 0.2
d = 0.1
bias = 2.0
pi = 3.141592653589793
"#;

/// The same plant in deviations, written by hand: δθ = θ − π, δu = u − u_eq,
/// so sin θ = −sin δθ and the bias cancels.
const BY_HAND: &str = r#"
name = "upright"
states = ["theta", "omega"]
inputs = ["tau"]
T = 0.01
f = ["omega", "(g / l) * sin(theta) - d * omega"]
g = [["0", "1 / (m * l^2)"]]
x_lb = [-0.6415926535897931, -2.0]
x_ub = [0.3584073464102069, 2.0]
u_lb = [-2.9]
u_ub = [1.1]
[params]
g = 9.81
l = 0.5
m = 0.2
d = 0.1
"#;

/// [`PLANT`] without `x_eq` and `u_eq`, its X moved to contain the origin
/// (the bias then leaves the origin no equilibrium).
fn without_keys() -> String {
    PLANT
        .replace("x_eq = [\"pi\", 0]\n", "")
        .replace("u_eq = [\"-bias * m * l^2\"]\n", "")
        .replace("x_lb = [2.5, -2.0]", "x_lb = [-0.5, -2.0]")
        .replace("x_ub = [3.5, 2.0]", "x_ub = [0.5, 2.0]")
}

fn parse(src: &str) -> SystemSpec {
    SystemSpec::from_toml_str(src, "op.toml").unwrap_or_else(|e| panic!("refused: {e}"))
}

fn err(src: &str) -> String {
    match SystemSpec::from_toml_str(src, "op.toml") {
        Ok(_) => panic!("accepted:\n{src}"),
        Err(e) => e.to_string(),
    }
}

#[test]
fn the_shifted_plant_is_the_plant_shifted_by_hand() {
    let (s, h) = (parse(PLANT), parse(BY_HAND));
    let op = s.operating_point.as_ref().expect("an operating point");
    assert_eq!(op.x_eq, vec![std::f64::consts::PI, 0.0]);
    assert_eq!(op.u_eq.len(), 1);
    assert!((op.u_eq[0] + 0.1).abs() < 1e-15, "{:?}", op.u_eq);
    assert!(h.operating_point.is_none());
    // X and U in deviations; ū defaults to the least distance from u_eq to a face of U
    for i in 0..2 {
        assert!((s.x_lb[i] - h.x_lb[i]).abs() < 1e-15, "{:?}", s.x_lb);
        assert!((s.x_ub[i] - h.x_ub[i]).abs() < 1e-15, "{:?}", s.x_ub);
    }
    assert!((s.u_lb[0] - h.u_lb[0]).abs() < 1e-15 && (s.u_ub[0] - h.u_ub[0]).abs() < 1e-15);
    assert!((s.u_bar - 1.1).abs() < 1e-15, "u_bar {}", s.u_bar);
    // f and g agree at points of X
    let (ps, ph) = (s.plant.as_ref().unwrap(), h.plant.as_ref().unwrap());
    for k in 0..50 {
        let x = [-0.6 + 0.019 * k as f64, -2.0 + 0.08 * k as f64];
        for (a, b) in ps.f.iter().zip(&ph.f) {
            let (va, vb) = (ps.graph.eval(&[*a], &x)[0], ph.graph.eval(&[*b], &x)[0]);
            assert!(
                (va - vb).abs() <= 1e-12 * (1.0 + vb.abs()),
                "f at {x:?}: {va} vs {vb}"
            );
        }
        for (ca, cb) in ps.g.iter().zip(&ph.g) {
            for (a, b) in ca.iter().zip(cb) {
                let (va, vb) = (ps.graph.eval(&[*a], &x)[0], ph.graph.eval(&[*b], &x)[0]);
                assert_eq!(va, vb, "g at {x:?}");
            }
        }
    }
    // the line the run and check-spec print
    let line = s.operating_point_line().expect("a line");
    assert!(line.contains("x_eq = [3.141592653589793, 0.0]"), "{line}");
    assert!(line.contains("deviations"), "{line}");
}

#[test]
fn a_spec_without_the_keys_has_no_operating_point_and_the_same_plant() {
    let without = without_keys().replace("+ bias\"", "\"");
    let s = parse(&without);
    assert!(s.operating_point.is_none());
    assert!(s.operating_point_line().is_none());
    let p = s.plant.as_ref().unwrap();
    // no shift nodes: θ enters sin as the variable itself
    let infix = p.graph.to_infix(p.f[1]);
    assert!(infix.contains("sin(theta)"), "{infix}");
    assert!(!infix.contains("3.14"), "{infix}");
}

#[test]
fn operating_point_mistakes_name_the_field() {
    // not an equilibrium: without u_eq the bias is not cancelled
    let msg = err(&PLANT.replace("u_eq = [\"-bias * m * l^2\"]\n", ""));
    assert!(msg.contains("field `f[1]`"), "{msg}");
    assert!(
        msg.contains("operating point must be an equilibrium"),
        "{msg}"
    );
    assert!(msg.contains("x_eq = [3.141592653589793, 0.0]"), "{msg}");
    // x_eq outside X
    let msg = err(&PLANT.replace("x_ub = [3.5, 2.0]", "x_ub = [3.0, 2.0]"));
    assert!(msg.contains("field `x_ub[0]`"), "{msg}");
    assert!(
        msg.contains("the operating point x_eq[0] = 3.14159"),
        "{msg}"
    );
    // u_eq outside U
    let msg = err(&PLANT.replace("u_ub = [1.0]", "u_ub = [-1.0]"));
    assert!(msg.contains("field `u_ub[0]`"), "{msg}");
    assert!(msg.contains("u_eq[0] = -0.1"), "{msg}");
    // wrong length, unknown symbol
    let msg = err(&PLANT.replace("x_eq = [\"pi\", 0]", "x_eq = [\"pi\"]"));
    assert!(msg.contains("field `x_eq`"), "{msg}");
    let msg = err(&PLANT.replace("x_eq = [\"pi\", 0]", "x_eq = [\"tau0\", 0]"));
    assert!(msg.contains("field `x_eq[0]`"), "{msg}");
    // line and column of the key
    let line = PLANT[..PLANT.find("x_eq = [\"pi\", 0]").unwrap()]
        .matches('\n')
        .count()
        + 1;
    let msg = err(&PLANT.replace("x_eq = [\"pi\", 0]", "x_eq = [\"pi\"]"));
    assert!(msg.starts_with(&format!("op.toml: line {line}, ")), "{msg}");
}

#[test]
fn a_data_only_spec_refuses_an_operating_point() {
    let src = r#"
name = "logged"
states = ["a", "b"]
inputs = ["u"]
T = 0.01
x_eq = [1.0, 0.0]
x_lb = [-1.0, -1.0]
x_ub = [2.0, 1.0]
u_lb = [-1.0]
u_ub = [1.0]
"#;
    let msg = err(src);
    assert!(msg.contains("field `x_eq`"), "{msg}");
    assert!(msg.contains("needs f and g"), "{msg}");
}

#[test]
fn the_origin_error_points_to_the_operating_point_keys() {
    let msg = err(&without_keys());
    assert!(msg.contains("origin must be an equilibrium"), "{msg}");
    assert!(msg.contains("give it as `x_eq`"), "{msg}");
}

/// X, U and ū may be written as expressions of the params, like `x_eq` and
/// `u_eq` (bounds about an operating point need not be worked out by hand):
/// they read as the numbers they evaluate to; a state's name or a value that
/// is not finite is an error naming the entry.
#[test]
fn bounds_may_be_expressions_of_the_params() {
    let written = PLANT
        .replace(
            "x_lb = [2.5, -2.0]",
            "x_lb = [\"pi - 0.6415926535897931\", \"-w_max\"]",
        )
        .replace(
            "x_ub = [3.5, 2.0]",
            "x_ub = [\"pi + 0.3584073464102069\", \"w_max\"]",
        )
        .replace("u_lb = [-3.0]", "u_lb = [\"-bias * m * l^2 - 2.9\"]")
        .replace(
            "u_ub = [1.0]",
            "u_ub = [\"-bias * m * l^2 + 1.1\"]\nu_bar = \"1.1 * half\"",
        )
        .replace("bias = 2.0\n", "bias = 2.0\nw_max = 2\nhalf = 0.5\n");
    let (s, h) = (parse(&written), parse(BY_HAND));
    for i in 0..2 {
        assert!((s.x_lb[i] - h.x_lb[i]).abs() < 1e-15, "{:?}", s.x_lb);
        assert!((s.x_ub[i] - h.x_ub[i]).abs() < 1e-15, "{:?}", s.x_ub);
    }
    assert!((s.u_lb[0] - h.u_lb[0]).abs() < 1e-15, "{:?}", s.u_lb);
    assert!((s.u_ub[0] - h.u_ub[0]).abs() < 1e-15, "{:?}", s.u_ub);
    assert!((s.u_bar - 0.55).abs() < 1e-15, "u_bar {}", s.u_bar);
    // numbers are read as before
    assert_eq!(
        parse(PLANT).x_lb,
        parse(&PLANT.replace("[2.5, -2.0]", "[2.5, -2]")).x_lb
    );
    let msg = err(&written.replace("\"-w_max\"", "\"-omega\""));
    assert!(msg.contains("field `x_lb[1]`"), "{msg}");
    assert!(msg.contains("omega"), "{msg}");
    let msg = err(&written.replace("\"w_max\"]", "\"1 / (w_max - 2)\"]"));
    assert!(
        msg.contains("field `x_ub[1]`") && msg.contains("not a finite number"),
        "{msg}"
    );
    let msg = err(&written.replace("u_bar = \"1.1 * half\"", "u_bar = true"));
    assert!(msg.contains("field `u_bar`"), "{msg}");
}
