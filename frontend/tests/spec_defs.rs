//! `[defs]`: named state-dependent expressions of the dynamics (a mass
//! matrix entry, a denominator), checked against the same spec written with
//! every name expanded by hand, and the errors a physicist can make with
//! them, each naming the file's line and the field.

use frontend::sim::Plant;
use frontend::spec::SystemSpec;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A two-link arm in a vertical plane (point masses at the link ends), held
/// at q = (π/6, π/3) by the torques gravity needs there.
const ARM_HEAD: &str = r#"
name = "arm"
states = ["q1", "q2", "dq1", "dq2"]
inputs = ["tau1", "tau2"]
T = 0.005
x_eq = ["q1_0", "q2_0", "0", "0"]
u_eq = ["(m1 + m2) * grav * l1 * cos(q1_0) + m2 * grav * l2 * cos(q1_0 + q2_0)", "m2 * grav * l2 * cos(q1_0 + q2_0)"]
x_lb = ["q1_0 - 0.5", "q2_0 - 0.5", "-2", "-2"]
x_ub = ["q1_0 + 0.5", "q2_0 + 0.5", "2", "2"]
u_lb = [-20.0, -20.0]
u_ub = [20.0, 20.0]
"#;

const ARM_PARAMS: &str = r#"
[params]
m1 = 1.0
m2 = 0.7
l1 = 0.5
l2 = 0.4
grav = 9.81
q1_0 = "pi / 6"
q2_0 = "pi / 3"
"#;

/// f and g over the names of [`ARM_DEFS`] (listed there in an order where
/// some refer to later ones).
const ARM_DYNAMICS: &str = r#"
f = [
    "dq1",
    "dq2",
    "(M22 * (-c1 - G1) - M12 * (-c2 - G2)) / det",
    "(-M12 * (-c1 - G1) + M11 * (-c2 - G2)) / det",
]
g = [
    ["0", "0", "M22 / det", "-M12 / det"],
    ["0", "0", "-M12 / det", "M11 / det"],
]
"#;

const ARM_DEFS: &str = r#"
[defs]
det = "M11 * M22 - M12^2"
M11 = "(m1 + m2) * l1^2 + m2 * l2^2 + 2 * m2 * l1 * l2 * cos(q2)"
M12 = "m2 * l2^2 + m2 * l1 * l2 * cos(q2)"
M22 = "m2 * l2^2"
c1 = "-h * (2 * dq1 * dq2 + dq2^2)"
c2 = "h * dq1^2"
h = "m2 * l1 * l2 * sin(q2)"
G1 = "(m1 + m2) * grav * l1 * cos(q1) + G2"
G2 = "m2 * grav * l2 * cos(q1 + q2)"
"#;

/// The same dynamics with every name of [`ARM_DEFS`] substituted by hand,
/// innermost first.
fn expanded_dynamics() -> String {
    let h = "(m2 * l1 * l2 * sin(q2))";
    let m11 = "((m1 + m2) * l1^2 + m2 * l2^2 + 2 * m2 * l1 * l2 * cos(q2))";
    let m12 = "(m2 * l2^2 + m2 * l1 * l2 * cos(q2))";
    let m22 = "(m2 * l2^2)";
    let g2 = "(m2 * grav * l2 * cos(q1 + q2))";
    let g1 = format!("((m1 + m2) * grav * l1 * cos(q1) + {g2})");
    let c1 = format!("(-{h} * (2 * dq1 * dq2 + dq2^2))");
    let c2 = format!("({h} * dq1^2)");
    let det = format!("({m11} * {m22} - {m12}^2)");
    ARM_DYNAMICS
        .replace("det", &det)
        .replace("M11", m11)
        .replace("M12", m12)
        .replace("M22", m22)
        .replace("c1", &c1)
        .replace("c2", &c2)
        .replace("G1", &g1)
        .replace("G2", g2)
}

fn arm_with_defs() -> String {
    format!("{ARM_HEAD}{ARM_DYNAMICS}{ARM_PARAMS}{ARM_DEFS}")
}

fn err_of(src: &str) -> String {
    match SystemSpec::from_toml_str(src, "examples/arm.toml") {
        Ok(_) => panic!("the spec must be refused"),
        Err(e) => e.to_string(),
    }
}

/// 1-based line of the first occurrence of `needle` in `src`.
fn line_of(src: &str, needle: &str) -> usize {
    src[..src.find(needle).expect("needle")].lines().count() + 1
}

#[test]
fn defs_give_the_dynamics_written_out_by_hand() {
    let with = SystemSpec::from_toml_str(&arm_with_defs(), "examples/arm.toml").expect("valid");
    let by_hand = SystemSpec::from_toml_str(
        &format!("{ARM_HEAD}{}{ARM_PARAMS}", expanded_dynamics()),
        "examples/arm.toml",
    )
    .expect("valid");
    assert_eq!(with.u_bar, by_hand.u_bar);
    assert_eq!(with.x_lb, by_hand.x_lb);
    let (pa, pb) = (
        Plant::new(with.plant.as_ref().unwrap()),
        Plant::new(by_hand.plant.as_ref().unwrap()),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for _ in 0..500 {
        let x: Vec<f64> = (0..4)
            .map(|i| rng.random_range(with.x_lb[i]..with.x_ub[i]))
            .collect();
        let u: Vec<f64> = (0..2).map(|_| rng.random_range(-5.0..5.0)).collect();
        let (a, b) = (pa.deriv(&x, &u), pb.deriv(&x, &u));
        for (ai, bi) in a.iter().zip(&b) {
            assert!(
                (ai - bi).abs() <= 1e-12 * (1.0 + bi.abs()),
                "{a:?} vs {b:?}"
            );
        }
    }
    // the operating point is an equilibrium of both (checked at load), and
    // a name shared by f and g is one node of the graph, not a copy per use
    let shared = with.plant.as_ref().unwrap().graph.len();
    let copied = by_hand.plant.as_ref().unwrap().graph.len();
    assert!(shared <= copied, "{shared} nodes against {copied}");
}

#[test]
fn defs_errors_name_the_line_and_the_entry() {
    let good = arm_with_defs();
    // circular
    let src = good.replace("M22 = \"m2 * l2^2\"", "M22 = \"det / M11\"");
    let msg = err_of(&src);
    assert!(msg.contains("circular definition"), "{msg}");
    assert!(msg.contains("field `defs."), "{msg}");
    // an unknown symbol inside an entry
    let src = good.replace(
        "h = \"m2 * l1 * l2 * sin(q2)\"",
        "h = \"m3 * l1 * l2 * sin(q2)\"",
    );
    let msg = err_of(&src);
    let line = line_of(&src, "h = \"m3");
    assert!(
        msg.contains(&format!("line {line}")) && msg.contains("field `defs.h`"),
        "{msg}"
    );
    assert!(msg.contains("unknown symbol 'm3'"), "{msg}");
    // an input in an entry: the system is control-affine
    let src = good.replace("M22 = \"m2 * l2^2\"", "M22 = \"m2 * l2^2 * tau1\"");
    let msg = err_of(&src);
    assert!(
        msg.contains("field `defs.M22`") && msg.contains("input 'tau1' may not appear"),
        "{msg}"
    );
    // a name taken by a state or a parameter
    for (taken, what) in [("q1", "state or input"), ("grav", "parameter")] {
        let src = format!("{good}{taken} = \"1\"\n");
        let msg = err_of(&src);
        assert!(
            msg.contains(&format!("field `defs.{taken}`")) && msg.contains(what),
            "{msg}"
        );
    }
    // a top-level key written below [defs] (TOML puts it in the table)
    let src = format!("{ARM_HEAD}{ARM_DYNAMICS}{ARM_DEFS}x_eq2 = 1\n{ARM_PARAMS}")
        .replacen("x_eq = [\"q1_0\", \"q2_0\", \"0\", \"0\"]\n", "", 1)
        .replace("x_eq2 = 1\n", "x_eq = [\"q1_0\", \"q2_0\", \"0\", \"0\"]\n");
    let msg = err_of(&src);
    let line = line_of(&src, "x_eq = [");
    assert!(
        msg.contains(&format!("line {line}"))
            && msg.contains("field `defs.x_eq`")
            && msg.contains("move [defs] and its entries after the top-level keys"),
        "{msg}"
    );
    // the same below [params]; a number under a top-level name stays a parameter
    let src = format!("{ARM_HEAD}{ARM_PARAMS}{ARM_DYNAMICS}{ARM_DEFS}");
    let msg = err_of(&src);
    assert!(
        msg.contains("field `params.f`") && msg.contains("move [params]"),
        "{msg}"
    );
    let with_g_param = good.replace("grav = 9.81", "g = 9.81").replace("grav", "g");
    SystemSpec::from_toml_str(&with_g_param, "examples/arm.toml")
        .expect("a parameter named g is a parameter");
    // not a table
    let msg = err_of(&format!("defs = 3\n{}", good.replace(ARM_DEFS, "")));
    assert!(
        msg.contains("field `defs`") && msg.contains("table"),
        "{msg}"
    );
}

#[test]
fn defs_need_f_and_g() {
    let src = r#"
name = "logged"
states = ["a", "b"]
inputs = ["u"]
T = 0.1
x_lb = [-1.0, -1.0]
x_ub = [1.0, 1.0]
u_lb = [-1.0]
u_ub = [1.0]

[defs]
s = "a + b"
"#;
    let msg = err_of(src);
    assert!(
        msg.contains("field `defs`") && msg.contains("need f and g"),
        "{msg}"
    );
}
