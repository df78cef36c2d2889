//! End-point facts `f(p) ≥ q` / `f(p) ≤ q` about tanh and exp as ground
//! conjuncts (Taylor facts E1-E4).

use symbolic::smt::short_lit as lit;

use crate::solver::lemmas::{Fact, FactFn};

/// Smallest `n` with `R_n(z) = z^{n+1}/(n+1)! < rel` (an f64 estimate, capped at 800).
pub(super) fn degree_for(z: f64, rel: f64) -> usize {
    let mut r = 1.0f64;
    for n in 0..800usize {
        r *= z / (n as f64 + 1.0);
        if r < rel || r == 0.0 {
            return n;
        }
    }
    800
}

/// Grid of the reduction point: `x0` is `|x|` rounded down to a multiple of 2^-10.
pub(super) const REDUCTION_GRID: f64 = 1024.0;

/// The conjunct proving one end-point fact `f(p) ≥ q` or `f(p) ≤ q`.
///
/// With `x = 2p` (tanh) or `x = p` (exp), `|x| = x0 + y` split exactly into
/// a short dyadic `x0` (a multiple of 2^-10, so its powers stay small) and a
/// small rest `0 ≤ y < 2^-10`; the split is part of the conjunct. Then
/// `G = exp(|x|) = exp(x0)·exp(y)` (E4) with each factor in `[T, T/(1 − R)]`
/// (E1, E2; `R < 1` is part of the conjunct), `exp(x) = G` or `1/G` (E3), and
/// `tanh(p) = 1 − 2/(exp(2p) + 1)` is increasing in `exp(2p)` (T1).
pub(super) fn fact_conjunct(f: &Fact, taylor: &mut usize) -> String {
    let (x, tol) = f.plan();
    let ax = x.abs();
    let x0 = (ax * REDUCTION_GRID).floor() / REDUCTION_GRID;
    let y = ax - x0;
    let rel = tol / (4.0 * ax.exp());
    let mut parts = Vec::new();
    // the factors' Taylor terms (T, R) for z = x0 and z = y (skipped when z = 0)
    let mut factors = Vec::new();
    for z in [x0, y] {
        if z == 0.0 {
            continue;
        }
        let n = degree_for(z, rel);
        *taylor = (*taylor).max(n + 1);
        let zl = lit(z);
        let t = format!("(tt{n} {zl})");
        let r = format!("(tq{} {zl})", n + 1);
        parts.push(format!("(< {r} 1.0)"));
        factors.push((t, r));
    }
    if x0 != 0.0 && y != 0.0 {
        parts.push(format!("(= (+ {} {}) {})", lit(x0), lit(y), lit(ax)));
    }
    // the point itself: |x| = 2|p| (tanh) or |p| (exp), checked too
    let two = match f.op {
        FactFn::Tanh => "2.0",
        FactFn::Exp => "1.0",
    };
    let ap = if f.p < 0.0 {
        format!("(- {})", lit(f.p))
    } else {
        lit(f.p)
    };
    parts.push(format!("(= {} (* {two} {ap}))", lit(ax)));
    let prod = |ts: Vec<String>| -> String {
        match ts.len() {
            0 => "1.0".into(),
            1 => ts[0].clone(),
            _ => format!("(* {})", ts.join(" ")),
        }
    };
    // G ∈ [lo_g, hi_g]; 1/G ∈ [1/hi_g, 1/lo_g]
    let lo_g = || prod(factors.iter().map(|(t, _)| t.clone()).collect());
    let hi_g = || {
        prod(
            factors
                .iter()
                .map(|(t, r)| format!("(/ {t} (- 1.0 {r}))"))
                .collect(),
        )
    };
    let inv_hi_g = || {
        prod(
            factors
                .iter()
                .map(|(t, r)| format!("(/ (- 1.0 {r}) {t})"))
                .collect(),
        )
    };
    let e = match (x >= 0.0, f.lower) {
        (true, true) => lo_g(),
        (true, false) => hi_g(),
        (false, true) => inv_hi_g(),
        (false, false) => format!("(/ 1.0 {})", lo_g()),
    };
    let value = match f.op {
        FactFn::Tanh => format!("(- 1.0 (/ 2.0 (+ {e} 1.0)))"),
        FactFn::Exp => e,
    };
    let q = lit(f.q);
    parts.push(if f.lower {
        format!("(<= {q} {value})")
    } else {
        format!("(<= {value} {q})")
    });
    format!("(and {})", parts.join(" "))
}
