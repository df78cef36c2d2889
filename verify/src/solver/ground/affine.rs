//! The affine section: each node's affine form follows from its operands'
//! forms, by the node's [`LemmaStep`].

use symbolic::op::LemmaStep;
use symbolic::smt::short_lit as lit;
use symbolic::{Id, Interval};

use super::interval::{anchored, linear, uses};
use super::terms::{abs_term, add, is_zero, mul, neg, sub, sum, Aff, ZERO};
use super::writer::Writer;
use super::Arith;
use crate::solver::lemmas::{form_finite, Fact, FactFn, LemmaError, LinearStep, TANH_CLAMP};

/// One affine step's deviation `value − L_k = A0 + Σ_j D_j ε_j + noise + w`:
/// `A0`, the `D_j`, the noise bounds (`|noise| ≤ Σ extra`) and `w ∈ [wl, wh]` if any.
pub(super) type Step = (String, Vec<String>, Vec<String>, Option<(String, String)>);

/// The affine-form steps of every node reachable from `targets`.
pub(super) fn affine_section(
    w: &mut Writer,
    targets: &[Id],
    bx: &[Interval],
    forms: &[Option<crate::affine::NodeForm>],
    arith: Arith,
) -> Result<Vec<String>, LemmaError> {
    let g = w.g;
    let nv = bx.len();
    let mut conj = Vec::new();
    let form_of = |id: Id| -> Result<&crate::affine::NodeForm, LemmaError> {
        match forms[id.index()].as_ref() {
            Some(f) if !f.fallback && form_finite(&f.form) && f.form.len() == nv + 2 => Ok(f),
            _ => Err(LemmaError::AffineFallback {
                node: id.0,
                op: g.node(id).op.name(),
            }),
        }
    };
    // ε_i = (x_i − m_i)/r_i ∈ [−1, 1] on the box
    let mut var_form = Vec::with_capacity(nv);
    for b in bx {
        let (m, r) = crate::affine::centre_radius(*b);
        conj.push(format!(
            "(<= (- {m} {r}) {}) (<= {} (+ {m} {r}))",
            lit(b.lo),
            lit(b.hi),
            m = lit(m),
            r = lit(r)
        ));
        var_form.push((m, r));
    }
    // Σ|g_j| + e
    let radius = |a: &Aff| -> String {
        let mut t: Vec<String> = a.g.iter().map(|x| abs_term(x)).collect();
        t.push(a.e.clone());
        sum(&t)
    };
    let order = g.reachable(targets);
    let anchor = anchored(g, &order, targets);
    let used = uses(g, &order);
    for id in order {
        let n = g.node(id);
        let rule = n.op.lemma_step();
        match rule {
            LemmaStep::Constant => continue,
            LemmaStep::Variable(i) => {
                let i = i as usize;
                if i >= nv {
                    return Err(LemmaError::Unsupported {
                        node: id.0,
                        op: "variable",
                    });
                }
                let (m, r) = var_form[i];
                let mut gs = vec![ZERO.to_string(); nv];
                let c = w.def(format!("c{}", id.0), m);
                gs[i] = w.def(format!("g{}_{i}", id.0), r);
                w.aff[id.index()] = Some(Aff {
                    c,
                    g: gs,
                    e: ZERO.into(),
                });
                continue;
            }
            LemmaStep::Add
            | LemmaStep::Sub
            | LemmaStep::Neg
            | LemmaStep::Mul
            | LemmaStep::Square
            | LemmaStep::Abs
            | LemmaStep::Tanh
            | LemmaStep::Unsupported => {}
        }
        let fk = form_of(id)?;
        let a = w.aff_terms(n.args[0], nv)?;
        let same = n.op.arity() >= 2 && n.args[0] == n.args[1];
        let b = if n.op.arity() >= 2 {
            w.aff_terms(n.args[1], nv)?
        } else {
            a.clone()
        };
        if !anchor[id.index()] {
            if let Some(lin) = linear(g, id) {
                // exact form of a linear step (no literal, no check):
                // (L_a + h_a) ± (L_b + h_b) = (L_a ± L_b) + (h_a ± h_b), |h_a ± h_b| ≤ e_a + e_b;
                // κ(L_a + h_a) = κL_a + κh_a, |κh_a| ≤ |κ|e_a
                let (c, gs, e) = match lin {
                    LinearStep::Add => (
                        add(&a.c, &b.c),
                        (0..nv).map(|j| add(&a.g[j], &b.g[j])).collect::<Vec<_>>(),
                        add(&a.e, &b.e),
                    ),
                    LinearStep::Sub => (
                        sub(&a.c, &b.c),
                        (0..nv).map(|j| sub(&a.g[j], &b.g[j])).collect(),
                        add(&a.e, &b.e),
                    ),
                    LinearStep::Neg => (
                        neg(&a.c),
                        (0..nv).map(|j| neg(&a.g[j])).collect(),
                        a.e.clone(),
                    ),
                    LinearStep::Scale(ci) => {
                        let (kf, x) = if ci == 0 { (&a, &b) } else { (&b, &a) };
                        let kt = kf.c.clone();
                        (
                            mul(&kt, &x.c),
                            (0..nv).map(|j| mul(&kt, &x.g[j])).collect(),
                            mul(&abs_term(&kt), &x.e),
                        )
                    }
                };
                // used once (by a linear step, which uses each term once): inline
                let k = if used[id.index()] == 1 {
                    Aff { c, g: gs, e }
                } else {
                    Aff {
                        c: w.def_term(format!("c{}", id.0), c),
                        g: gs
                            .into_iter()
                            .enumerate()
                            .map(|(j, t)| w.def_term(format!("g{}_{j}", id.0), t))
                            .collect(),
                        e: w.def_term(format!("e{}", id.0), e),
                    }
                };
                w.aff[id.index()] = Some(k);
                continue;
            }
        }
        let k = Aff {
            c: w.def(format!("c{}", id.0), fk.form[0]),
            g: (0..nv)
                .map(|j| w.def(format!("g{}_{j}", id.0), fk.form[1 + j]))
                .collect(),
            e: w.def(format!("e{}", id.0), fk.form[nv + 1]),
        };
        // value − L_k = A0 + Σ_j D_j ε_j + (noise terms, |·| ≤ extra) + w, w ∈ [wl, wh]
        // a product of a node with itself is its square
        let rule = if same && rule == LemmaStep::Mul {
            LemmaStep::Square
        } else {
            rule
        };
        let (a0, d, extra, wrange): Step = match rule {
            LemmaStep::Add | LemmaStep::Sub => {
                let op = |x: &str, y: &str| {
                    if rule == LemmaStep::Add {
                        add(x, y)
                    } else {
                        sub(x, y)
                    }
                };
                (
                    sub(&op(&a.c, &b.c), &k.c),
                    (0..nv)
                        .map(|j| sub(&op(&a.g[j], &b.g[j]), &k.g[j]))
                        .collect(),
                    vec![a.e.clone(), b.e.clone()],
                    None,
                )
            }
            LemmaStep::Neg => (
                sub(&format!("(- {})", a.c), &k.c),
                (0..nv)
                    .map(|j| {
                        let na = if is_zero(&a.g[j]) {
                            ZERO.to_string()
                        } else {
                            format!("(- {})", a.g[j])
                        };
                        sub(&na, &k.g[j])
                    })
                    .collect(),
                vec![a.e.clone()],
                None,
            ),
            LemmaStep::Square => {
                // y² = c² + 2c·p + p², p = Σ g ε + h, p² ∈ [0, r²]
                let ra = radius(&a);
                let wh = mul(&ra, &ra);
                (
                    sub(&mul(&a.c, &a.c), &k.c),
                    (0..nv)
                        .map(|j| sub(&mul(&mul("2.0", &a.c), &a.g[j]), &k.g[j]))
                        .collect(),
                    vec![mul(&mul("2.0", &abs_term(&a.c)), &a.e)],
                    (!is_zero(&wh)).then(|| (ZERO.to_string(), wh)),
                )
            }
            LemmaStep::Mul => {
                // y_a y_b = c_a c_b + c_a q + c_b p + p q, |p q| ≤ r_a r_b
                let (ra, rb) = (radius(&a), radius(&b));
                let m = mul(&ra, &rb);
                (
                    sub(&mul(&a.c, &b.c), &k.c),
                    (0..nv)
                        .map(|j| sub(&add(&mul(&a.c, &b.g[j]), &mul(&b.c, &a.g[j])), &k.g[j]))
                        .collect(),
                    vec![mul(&abs_term(&a.c), &b.e), mul(&abs_term(&b.c), &a.e)],
                    (!is_zero(&m)).then(|| (format!("(- {m})"), m)),
                )
            }
            LemmaStep::Abs => {
                // only with the child's range on one side of 0 (else the form fell back)
                let fa = form_of(n.args[0])?;
                let rng = crate::affine::form_range(&fa.form);
                let ra = radius(&a);
                let (sign, neg) = if rng.lo > 0.0 {
                    (format!("(< 0.0 {})", sub(&a.c, &ra)), false)
                } else if rng.hi < 0.0 {
                    (format!("(< {} 0.0)", add(&a.c, &ra)), true)
                } else {
                    return Err(LemmaError::AffineFallback {
                        node: id.0,
                        op: "abs",
                    });
                };
                conj.push(sign);
                let s = |t: &str| {
                    if neg && !is_zero(t) {
                        format!("(- {t})")
                    } else {
                        t.to_string()
                    }
                };
                (
                    sub(&s(&a.c), &k.c),
                    (0..nv).map(|j| sub(&s(&a.g[j]), &k.g[j])).collect(),
                    vec![a.e.clone()],
                    None,
                )
            }
            LemmaStep::Tanh => {
                let fa = form_of(n.args[0])?;
                let st = arith.tanh_step(&fa.form);
                let ca = fa.form[0];
                let ok = [
                    st.range.lo,
                    st.range.hi,
                    st.t.lo,
                    st.t.hi,
                    st.fc.lo,
                    st.fc.hi,
                    st.alpha,
                    st.delta,
                ]
                .iter()
                .all(|v| v.is_finite());
                if !ok || ca.abs() > TANH_CLAMP {
                    return Err(LemmaError::Unsupported {
                        node: id.0,
                        op: "tanh (affine)",
                    });
                }
                let ra = w.def_term(format!("r{}", id.0), radius(&a));
                // (range) the argument's values lie in R
                conj.push(format!(
                    "(<= {} {}) (<= {} {})",
                    lit(st.range.lo),
                    sub(&a.c, &ra),
                    add(&a.c, &ra),
                    lit(st.range.hi)
                ));
                // (D) 1 − u² ∈ [α − δ, α + δ] for u = tanh(s), s ∈ R, u ∈ [tl, th]
                let tl = if st.range.lo < -TANH_CLAMP {
                    "(- 1.0)".to_string()
                } else {
                    w.fact(Fact {
                        op: FactFn::Tanh,
                        p: st.range.lo,
                        q: st.t.lo,
                        lower: true,
                    });
                    lit(st.t.lo)
                };
                let th = if st.range.hi > TANH_CLAMP {
                    "1.0".to_string()
                } else {
                    w.fact(Fact {
                        op: FactFn::Tanh,
                        p: st.range.hi,
                        q: st.t.hi,
                        lower: false,
                    });
                    lit(st.t.hi)
                };
                let (al, de) = (lit(st.alpha), lit(st.delta));
                let min_sq = if !(st.range.lo < -TANH_CLAMP) && st.t.lo >= 0.0 {
                    format!("(<= 0.0 {tl}) (<= (- 1.0 (* {tl} {tl})) (+ {al} {de}))")
                } else if !(st.range.hi > TANH_CLAMP) && st.t.hi <= 0.0 {
                    format!("(<= {th} 0.0) (<= (- 1.0 (* {th} {th})) (+ {al} {de}))")
                } else {
                    format!("(<= 1.0 (+ {al} {de}))")
                };
                conj.push(format!(
                        "(<= (- {al} {de}) (- 1.0 (* {tl} {tl}))) (<= (- {al} {de}) (- 1.0 (* {th} {th}))) {min_sq}"
                    ));
                // tanh(c_a) ∈ fc (facts at the centre)
                for (q, lower) in [(st.fc.lo, true), (st.fc.hi, false)] {
                    w.fact(Fact {
                        op: FactFn::Tanh,
                        p: ca,
                        q,
                        lower,
                    });
                }
                // (MVT) tanh(y) − L_k ∈ [fc.lo − c_k, fc.hi − c_k] + Σ (α g_a − g_k) ε
                //        + α h_a + θ p, |θ| ≤ δ, |p| ≤ r_a
                let d: Vec<String> = (0..nv).map(|j| sub(&mul(&al, &a.g[j]), &k.g[j])).collect();
                let mut t: Vec<String> = d.iter().map(|x| abs_term(x)).collect();
                t.push(mul(&lit(st.alpha.abs()), &a.e));
                t.push(mul(&de, &ra));
                let s = w.def_term(format!("s{}", id.0), sum(&t));
                conj.push(format!(
                    "(<= {} {}) (<= (- {}) {})",
                    add(&sub(&lit(st.fc.hi), &k.c), &s),
                    k.e,
                    k.e,
                    sub(&sub(&lit(st.fc.lo), &k.c), &s)
                ));
                w.aff[id.index()] = Some(k);
                continue;
            }
            // leaves were handled above
            LemmaStep::Constant | LemmaStep::Variable(_) | LemmaStep::Unsupported => {
                return Err(LemmaError::Unsupported {
                    node: id.0,
                    op: n.op.name(),
                });
            }
        };
        let mut t: Vec<String> = d.iter().map(|x| abs_term(x)).collect();
        t.extend(extra);
        match wrange {
            None => {
                // |A0| + Σ|D_j| + extra ≤ e_k
                t.push(abs_term(&a0));
                conj.push(format!("(<= {} {})", sum(&t), k.e));
            }
            Some((wl, wh)) => {
                // A0 + S + wh ≤ e_k and −e_k ≤ A0 − S + wl
                let s = w.def_term(format!("s{}", id.0), sum(&t));
                let a0 = w.def_term(format!("d{}", id.0), a0);
                conj.push(format!(
                    "(<= {} {}) (<= (- {}) {})",
                    sum(&[a0.clone(), s.clone(), wh]),
                    k.e,
                    k.e,
                    add(&sub(&a0, &s), &wl)
                ));
            }
        }
        w.aff[id.index()] = Some(k);
    }
    Ok(conj)
}
