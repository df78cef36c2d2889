//! Ground terms: exact-zero-aware sums, differences and products of SMT
//! terms, and a node's affine form as terms.

/// The terms of a node's affine form: names, literals, or `0.0`.
#[derive(Clone, Debug)]
pub(super) struct Aff {
    pub(super) c: String,
    pub(super) g: Vec<String>,
    pub(super) e: String,
}

pub(super) const ZERO: &str = "0.0";

pub(super) fn is_zero(t: &str) -> bool {
    t == ZERO
}

/// `(+ a b)` with exact-zero operands dropped.
pub(super) fn add(a: &str, b: &str) -> String {
    match (is_zero(a), is_zero(b)) {
        (true, _) => b.to_string(),
        (_, true) => a.to_string(),
        _ => format!("(+ {a} {b})"),
    }
}

/// `(- a b)` with exact-zero operands dropped.
pub(super) fn sub(a: &str, b: &str) -> String {
    match (is_zero(a), is_zero(b)) {
        (true, true) => ZERO.to_string(),
        (_, true) => a.to_string(),
        (true, _) => format!("(- {b})"),
        _ => format!("(- {a} {b})"),
    }
}

/// `(- a)` (`0.0` stays `0.0`).
pub(super) fn neg(a: &str) -> String {
    if is_zero(a) {
        ZERO.to_string()
    } else {
        format!("(- {a})")
    }
}

/// `(* a b)`, `0.0` if either operand is an exact zero.
pub(super) fn mul(a: &str, b: &str) -> String {
    if is_zero(a) || is_zero(b) {
        ZERO.to_string()
    } else {
        format!("(* {a} {b})")
    }
}

/// `(+ t_1 … t_k)` of the non-zero terms.
pub(super) fn sum(terms: &[String]) -> String {
    let t: Vec<&String> = terms.iter().filter(|t| !is_zero(t)).collect();
    match t.len() {
        0 => ZERO.to_string(),
        1 => t[0].clone(),
        _ => {
            let parts: Vec<&str> = t.iter().map(|s| s.as_str()).collect();
            format!("(+ {})", parts.join(" "))
        }
    }
}

/// `(ab t)`, or `t` itself for a literal that is not negative.
pub(super) fn abs_term(t: &str) -> String {
    if is_zero(t) {
        ZERO.to_string()
    } else {
        format!("(ab {t})")
    }
}
