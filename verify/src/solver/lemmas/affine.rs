//! The affine node lemmas: one query per node, "children within their
//! affine forms ⇒ node within its form", by the node's [`LemmaStep`].

use std::fmt::Write as _;

use symbolic::op::LemmaStep;
use symbolic::smt::lit;
use symbolic::{Graph, Id, Interval, Op};

use super::facts::{Fact, FactFn, FactMap};
use super::{bounds_on, LemmaError, TANH_CLAMP};

/// `c + Σ g_i ε_i` over the noise symbols `eps0 …` (exact literals; zero terms left out).
pub(crate) fn lin_term(form: &[f64]) -> String {
    let n = form.len() - 2;
    let mut parts = vec![lit(form[0])];
    for i in 0..n {
        let gi = form[1 + i];
        if gi != 0.0 {
            parts.push(format!("(* {} eps{i})", lit(gi)));
        }
    }
    if parts.len() == 1 {
        parts.pop().unwrap_or_default()
    } else {
        format!("(+ {})", parts.join(" "))
    }
}

/// A step that is linear in its operands, so both lemma writers state it
/// exactly (see [`LemmaStep`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum LinearStep {
    /// `a + b`.
    Add,
    /// `a - b`.
    Sub,
    /// `-a`.
    Neg,
    /// `κ·x`: a product whose operand at this position is a constant.
    Scale(usize),
}

impl LinearStep {
    /// The linear step of an op with this [`LemmaStep`], if it is one: a
    /// product only where `scale` gives its constant operand's position.
    pub(crate) fn of(step: LemmaStep, scale: impl FnOnce() -> Option<usize>) -> Option<Self> {
        match step {
            LemmaStep::Add => Some(LinearStep::Add),
            LemmaStep::Sub => Some(LinearStep::Sub),
            LemmaStep::Neg => Some(LinearStep::Neg),
            LemmaStep::Mul => scale().map(LinearStep::Scale),
            LemmaStep::Constant
            | LemmaStep::Variable(_)
            | LemmaStep::Square
            | LemmaStep::Abs
            | LemmaStep::Tanh
            | LemmaStep::Unsupported => None,
        }
    }
}

/// The node's linear step, if it is linear in its operands: `+ − neg`, or
/// `×` with a constant operand (so its lemma is a linear query).
pub(crate) fn linear_node(g: &Graph, op: Op, a: Id, b: Id) -> Option<LinearStep> {
    let is_const = |i: Id| g.node(i).op.const_value().is_some();
    LinearStep::of(op.lemma_step(), || {
        (a != b && (is_const(a) || is_const(b))).then(|| if is_const(a) { 0 } else { 1 })
    })
}

/// The noise hypothesis `h ∈ [−e, e]` of a child form (appended to `out`),
/// or `None` if `e = 0`.
pub(crate) fn child_noise(form: &[f64], h: &str, out: &mut String) -> Option<String> {
    let e = form[form.len() - 1];
    if e == 0.0 {
        return None;
    }
    let _ = writeln!(
        out,
        "(assert (<= (- {e}) {h}))\n(assert (<= {h} {e}))",
        e = lit(e)
    );
    Some(h.to_string())
}

pub(crate) fn form_finite(f: &[f64]) -> bool {
    f.iter().all(|v| v.is_finite())
}

/// The affine node lemmas for every node reachable from `targets` (forms
/// by node id in `forms`), appended to `lemmas`; end-point facts go to
/// `facts`. Returns the number of checks written.
#[allow(clippy::needless_late_init, clippy::needless_range_loop)]
pub(crate) fn affine_section(
    g: &Graph,
    targets: &[Id],
    bx: &[Interval],
    forms: &[Option<crate::affine::NodeForm>],
    facts: &mut FactMap,
    lemmas: &mut String,
) -> Result<usize, LemmaError> {
    let mut checks = 0usize;
    let form_of = |id: Id| -> Result<&crate::affine::NodeForm, LemmaError> {
        match forms[id.index()].as_ref() {
            Some(f) if !f.fallback && form_finite(&f.form) => Ok(f),
            _ => Err(LemmaError::AffineFallback {
                node: id.0,
                op: g.node(id).op.name(),
            }),
        }
    };
    // a child as a term: const/var forms are exact (e = 0); others get a noise h ∈ [−e, e]
    let child = |c: Id, h: &str, out: &mut String| -> Result<String, LemmaError> {
        let f = form_of(c)?;
        let e = f.form[f.form.len() - 1];
        let l = lin_term(&f.form);
        if e == 0.0 {
            return Ok(l);
        }
        let _ = writeln!(
            out,
            "(assert (<= (- {e}) {h}))\n(assert (<= {h} {e}))",
            e = lit(e)
        );
        Ok(format!("(+ {l} {h})"))
    };
    // the noise symbols: x_i = m_i + r_i eps_i covers the box
    for (i, b) in bx.iter().enumerate() {
        let (m, r) = crate::affine::centre_radius(*b);
        let _ = writeln!(lemmas, "; eps{i} = (x{i} - m)/r lies in [-1, 1] on the box");
        let _ = writeln!(
            lemmas,
            "(push 1)\n(assert (not (and (<= (- {m} {r}) {lo}) (<= {hi} (+ {m} {r})))))\n(check-sat)\n(pop 1)",
            m = lit(m),
            r = lit(r),
            lo = lit(b.lo),
            hi = lit(b.hi)
        );
        checks += 1;
    }
    for id in g.reachable(targets) {
        let n = g.node(id);
        let fk = form_of(id)?;
        let mut hyp = String::new();
        let expr: String;
        let rule = n.op.lemma_step();
        if let Some(lin) = linear_node(g, n.op, n.args[0], n.args[1]) {
            // linear: write the difference op(children) − L_k with its
            // coefficients per symbol as ground terms (z3 folds them: a linear query)
            let fa = form_of(n.args[0])?;
            let fb = if n.op.arity() >= 2 {
                Some(form_of(n.args[1])?)
            } else {
                None
            };
            let w = fk.form.len();
            let ha = child_noise(&fa.form, "h0", &mut hyp);
            let hb = match (fb, n.args[1] == n.args[0]) {
                (Some(f), false) => child_noise(&f.form, "h1", &mut hyp),
                (Some(_), true) => ha.clone(),
                _ => None,
            };
            let coef = |j: usize| -> String {
                let a = lit(fa.form[j]);
                let b = fb.map(|f| lit(f.form[j]));
                match (lin, b) {
                    (LinearStep::Add, Some(b)) => format!("(+ {a} {b})"),
                    (LinearStep::Sub, Some(b)) => format!("(- {a} {b})"),
                    (LinearStep::Neg, _) => format!("(- {a})"),
                    // Mul with a constant operand: c_a c_b, and c_a g_b + c_b g_a per ε
                    (LinearStep::Scale(_), Some(b)) if j == 0 => format!("(* {a} {b})"),
                    (LinearStep::Scale(_), Some(_)) => {
                        let (f, h) = (fa, fb.unwrap_or(fa));
                        format!(
                            "(+ (* {} {}) (* {} {}))",
                            lit(f.form[0]),
                            lit(h.form[j]),
                            lit(h.form[0]),
                            lit(f.form[j])
                        )
                    }
                    // a binary step always has its second operand's form
                    (LinearStep::Add | LinearStep::Sub | LinearStep::Scale(_), None) => a,
                }
            };
            let mut parts = vec![format!("(- {} {})", coef(0), lit(fk.form[0]))];
            for j in 1..w - 1 {
                let gk = fk.form[j];
                let (ga, gb) = (fa.form[j], fb.map_or(0.0, |f| f.form[j]));
                if ga == 0.0 && gb == 0.0 && gk == 0.0 {
                    continue;
                }
                if matches!(lin, LinearStep::Scale(_)) && ga == 0.0 && gb == 0.0 {
                    parts.push(format!("(* (- {}) eps{})", lit(gk), j - 1));
                    continue;
                }
                parts.push(format!("(* (- {} {}) eps{})", coef(j), lit(gk), j - 1));
            }
            // noise symbols: +h (Add, or first of Sub), −h, or scaled by the constant
            let ca = lit(fa.form[0]);
            let cb = fb.map(|f| lit(f.form[0]));
            if let Some(h) = &ha {
                parts.push(match (lin, &cb) {
                    (LinearStep::Neg, _) => format!("(- {h})"),
                    (LinearStep::Scale(_), Some(cb)) => format!("(* {cb} {h})"),
                    (LinearStep::Add | LinearStep::Sub, _) | (LinearStep::Scale(_), None) => {
                        h.clone()
                    }
                });
            }
            if let Some(h) = &hb {
                if n.args[1] != n.args[0] {
                    parts.push(match lin {
                        LinearStep::Sub => format!("(- {h})"),
                        LinearStep::Scale(_) => format!("(* {ca} {h})"),
                        LinearStep::Add | LinearStep::Neg => h.clone(),
                    });
                } else if lin == LinearStep::Add {
                    parts.push(h.clone());
                } else if lin == LinearStep::Sub {
                    parts.push(format!("(- {h})"));
                }
            }
            let dk = format!("(+ {})", parts.join(" "));
            let ek = lit(fk.form[w - 1]);
            let _ = writeln!(
                lemmas,
                "; node {} ({}) affine, linear: |value - L| <= {:e}",
                id.0,
                n.op.name(),
                fk.form[w - 1]
            );
            lemmas.push_str("(push 1)\n");
            lemmas.push_str(&hyp);
            let _ = writeln!(
                lemmas,
                "(assert (not (and (<= {dk} {ek}) (<= (- {ek}) {dk}))))\n(check-sat)\n(pop 1)"
            );
            checks += 1;
            continue;
        }
        match rule {
            LemmaStep::Constant | LemmaStep::Variable(_) => continue,
            // (`+ − neg` are linear and written above; these are their general lemmas)
            LemmaStep::Mul | LemmaStep::Square => {
                // y_a y_b = (c_a + p)(c_b + q) = c_a c_b + c_a q + c_b p + w with
                // w = p q; (R) |p| ≤ r_a, |q| ≤ r_b (linear checks) and (N) the
                // product bound on w (a two-variable check) make the lemma linear.
                let same = rule == LemmaStep::Square || n.args[0] == n.args[1];
                let fa = form_of(n.args[0])?;
                let fb = if same { fa } else { form_of(n.args[1])? };
                let w = fk.form.len();
                let ha = child_noise(&fa.form, "h0", &mut hyp);
                let hb = if same {
                    ha.clone()
                } else {
                    child_noise(&fb.form, "h1", &mut hyp)
                };
                // p = L_a − c_a + h_a as a linear term
                let dev = |f: &[f64], h: &Option<String>| -> String {
                    let mut parts = vec!["0.0".to_string()];
                    for j in 1..w - 1 {
                        if f[j] != 0.0 {
                            parts.push(format!("(* {} eps{})", lit(f[j]), j - 1));
                        }
                    }
                    if let Some(h) = h {
                        parts.push(h.clone());
                    }
                    format!("(+ {})", parts.join(" "))
                };
                // Σ|g| + e rounded up in the prover's order (start at e), so the
                // product bound matches the one in the prover's error term
                let rad = |f: &[f64]| -> f64 {
                    f[1..w - 1]
                        .iter()
                        .fold(f[w - 1], |r, v| (r + v.abs()).next_up())
                };
                let (pa, pb) = (dev(&fa.form, &ha), dev(&fb.form, &hb));
                let (ra, rb) = (rad(&fa.form), rad(&fb.form));
                let (ca, cb) = (lit(fa.form[0]), lit(fb.form[0]));
                // (R) checks, under the noise hypotheses
                for (pterm, r) in [(&pa, ra), (&pb, rb)]
                    .into_iter()
                    .take(if same { 1 } else { 2 })
                {
                    let _ = writeln!(lemmas, "; node {} (R): |deviation| <= {r:e}", id.0);
                    lemmas.push_str("(push 1)\n");
                    lemmas.push_str(&hyp);
                    let _ = writeln!(
                        lemmas,
                        "(assert (not (and (<= {pterm} {r}) (<= (- {r}) {pterm}))))\n(check-sat)\n(pop 1)",
                        r = lit(r)
                    );
                    checks += 1;
                }
                // (N) the product bound
                let (wl, wh) = if same {
                    (0.0, (ra * ra).next_up())
                } else {
                    let m = (ra * rb).next_up();
                    (-m, m)
                };
                let _ = writeln!(
                    lemmas,
                    "; node {} (N): product of deviations in [{wl:e}, {wh:e}]",
                    id.0
                );
                lemmas.push_str("(push 1)\n");
                let _ = writeln!(
                    lemmas,
                    "(assert (<= (- {ra}) c0))\n(assert (<= c0 {ra}))\n(assert (<= (- {rb}) c1))\n(assert (<= c1 {rb}))",
                    ra = lit(ra),
                    rb = lit(rb)
                );
                let q = if same { "c0" } else { "c1" };
                let _ = writeln!(
                    lemmas,
                    "(assert (not (and (<= {wl} (* c0 {q})) (<= (* c0 {q}) {wh}))))\n(check-sat)\n(pop 1)",
                    wl = lit(wl),
                    wh = lit(wh)
                );
                checks += 1;
                let _ = writeln!(
                    hyp,
                    "(assert (<= {} w))\n(assert (<= w {}))",
                    lit(wl),
                    lit(wh)
                );
                expr = format!("(+ (* {ca} {cb}) (* {ca} {pb}) (* {cb} {pa}) w)");
            }
            LemmaStep::Add | LemmaStep::Sub => {
                let a = child(n.args[0], "h0", &mut hyp)?;
                let b = if n.args[1] == n.args[0] {
                    a.clone()
                } else {
                    child(n.args[1], "h1", &mut hyp)?
                };
                expr = format!("({} {a} {b})", n.op.smt_name().unwrap_or("?"));
            }
            LemmaStep::Neg => {
                let a = child(n.args[0], "h0", &mut hyp)?;
                expr = format!("(- {a})");
            }
            LemmaStep::Abs => {
                let a = child(n.args[0], "h0", &mut hyp)?;
                expr = format!("(ite (>= {a} 0.0) {a} (- {a}))");
            }
            LemmaStep::Tanh => {
                let fa = form_of(n.args[0])?;
                let st = crate::affine::tanh_step(&fa.form);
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
                let a = child(n.args[0], "h0", &mut hyp)?;
                // (D) the derivative enclosure over R, as its own check
                let mut d = String::new();
                let _ = writeln!(
                    d,
                    "; node {} tanh: (D) 1 - tanh(s)^2 in alpha +- delta for s in [{}, {}]",
                    id.0, st.range.lo, st.range.hi
                );
                d.push_str("(push 1)\n");
                d.push_str(&bounds_on("s", st.range));
                d.push_str("(assert (< (- 1.0) (f_tanh s)))\n(assert (< (f_tanh s) 1.0))\n");
                if !(st.range.lo < -TANH_CLAMP) {
                    let fact = Fact {
                        op: FactFn::Tanh,
                        p: st.range.lo,
                        q: st.t.lo,
                        lower: true,
                    };
                    d.push_str(&fact.axiom());
                    let l = lit(st.range.lo);
                    let _ = writeln!(d, "(assert (=> (<= {l} s) (<= (f_tanh {l}) (f_tanh s))))");
                    facts.insert(fact.key(), fact);
                }
                if !(st.range.hi > TANH_CLAMP) {
                    let fact = Fact {
                        op: FactFn::Tanh,
                        p: st.range.hi,
                        q: st.t.hi,
                        lower: false,
                    };
                    d.push_str(&fact.axiom());
                    let h = lit(st.range.hi);
                    let _ = writeln!(d, "(assert (=> (<= s {h}) (<= (f_tanh s) (f_tanh {h}))))");
                    facts.insert(fact.key(), fact);
                }
                let (al, de) = (lit(st.alpha), lit(st.delta));
                let _ = writeln!(
                    d,
                    "(assert (not (and (<= (- {al} {de}) (- 1.0 (* (f_tanh s) (f_tanh s)))) (<= (- 1.0 (* (f_tanh s) (f_tanh s))) (+ {al} {de})))))\n(check-sat)\n(pop 1)"
                );
                lemmas.push_str(&d);
                checks += 1;
                // the centre value tanh(c_a) ∈ fc, and the mean-value instance (MVT)
                let cl = lit(ca);
                for (q, lower) in [(st.fc.lo, true), (st.fc.hi, false)] {
                    let fact = Fact {
                        op: FactFn::Tanh,
                        p: ca,
                        q,
                        lower,
                    };
                    hyp.push_str(&fact.axiom());
                    facts.insert(fact.key(), fact);
                }
                let dy = format!("(- {a} {cl})");
                let ady = format!("(ite (>= {dy} 0.0) {dy} (- {dy}))");
                let t = format!("(- (f_tanh {a}) (f_tanh {cl}) (* {al} {dy}))");
                let _ = writeln!(
                    hyp,
                    "(assert (=> (and (<= {lo} {a}) (<= {a} {hi})) (and (<= {t} (* {de} {ady})) (<= (- (* {de} {ady})) {t}))))",
                    lo = lit(st.range.lo),
                    hi = lit(st.range.hi)
                );
                expr = format!("(f_tanh {a})");
            }
            LemmaStep::Unsupported => {
                return Err(LemmaError::Unsupported {
                    node: id.0,
                    op: n.op.name(),
                });
            }
        }
        let ek = lit(fk.form[fk.form.len() - 1]);
        let lk = lin_term(&fk.form);
        let _ = writeln!(
            lemmas,
            "; node {} ({}) affine: |value - L| <= {:e}",
            id.0,
            n.op.name(),
            fk.form[fk.form.len() - 1]
        );
        lemmas.push_str("(push 1)\n");
        lemmas.push_str(&hyp);
        let _ = writeln!(
            lemmas,
            "(assert (not (and (<= (- {expr} {lk}) {ek}) (<= (- {ek}) (- {expr} {lk})))))\n(check-sat)\n(pop 1)"
        );
        checks += 1;
    }
    Ok(checks)
}
