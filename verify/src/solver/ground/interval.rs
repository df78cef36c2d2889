//! The natural-interval section: each stated node's interval follows from
//! its operands' (one [`IntervalStep`] per node through `Op::apply`).

use symbolic::smt::short_lit as lit;
use symbolic::{Graph, Id, Interval, Op};

use super::terms::{add, mul, neg, sub, ZERO};
use super::writer::Writer;
use crate::solver::lemmas::{check_bounded, Fact, LemmaError, LinearStep, TANH_CLAMP};

/// A node whose value is a linear function of its operands: `+ − neg`, or
/// `×` with exactly one constant operand ([`LinearStep::Scale`]).
pub(super) fn linear(g: &Graph, id: Id) -> Option<LinearStep> {
    let n = g.node(id);
    let is_const = |i: Id| g.node(i).op.const_value().is_some();
    LinearStep::of(n.op.lemma_step(), || {
        (n.args[0] != n.args[1] && is_const(n.args[1]) != is_const(n.args[0])).then(|| {
            if is_const(n.args[0]) {
                0
            } else {
                1
            }
        })
    })
}

/// Nodes of `order` whose enclosure is stated (with its literals) and
/// checked: the roots, every node that is not linear, and every operand of
/// such a node. A linear node in between is defined exactly from its
/// operands (no literal, no check). The stated enclosures come from the
/// prover's steps (on the prover's or on rounded numbers), so each check
/// passes by their rounding slack: an exact linear image of enclosures lies
/// in the same image of any enclosures that contain them.
pub(super) fn anchored(g: &Graph, order: &[Id], roots: &[Id]) -> Vec<bool> {
    let mut a = vec![false; g.len()];
    for &r in roots {
        a[r.index()] = true;
    }
    for &id in order {
        let n = g.node(id);
        if matches!(n.op, Op::Const(_) | Op::Var(_)) || linear(g, id).is_some() {
            continue;
        }
        a[id.index()] = true;
        for &c in &n.args[..n.op.arity()] {
            a[c.index()] = true;
        }
    }
    a
}

/// How often each node of `order` is an operand of another node of `order`.
pub(super) fn uses(g: &Graph, order: &[Id]) -> Vec<u32> {
    let mut u = vec![0u32; g.len()];
    for &id in order {
        let n = g.node(id);
        for &c in &n.args[..n.op.arity()] {
            u[c.index()] += 1;
        }
    }
    u
}

/// The natural-interval steps of the nodes `order` (intervals `iv`).
pub(super) fn interval_section(
    w: &mut Writer,
    order: &[Id],
    iv: &[Interval],
    roots: &[Id],
) -> Result<Vec<String>, LemmaError> {
    let g = w.g;
    let anchor = anchored(g, order, roots);
    let used = uses(g, order);
    let mut conj = Vec::new();
    for &id in order {
        let n = g.node(id);
        let y = iv[id.index()];
        if matches!(n.op, Op::Const(_)) {
            continue;
        }
        if matches!(n.op, Op::Var(_)) {
            check_bounded(g, id, y)?;
            let lo = w.def(format!("l{}", id.0), y.lo);
            let hi = w.def(format!("u{}", id.0), y.hi);
            w.ivt[id.index()] = Some((lo, hi));
            continue;
        }
        check_bounded(g, id, y)?;
        for &c in &n.args[..n.op.arity()] {
            if !matches!(g.node(c).op, Op::Const(_)) {
                check_bounded(g, c, iv[c.index()])?;
            }
        }
        // the node's own end points are written as literals here (a zero stays `0.0`)
        let (la, ua) = w.iv_terms(n.args[0])?;
        let (lb, ub) = if n.op.arity() >= 2 {
            w.iv_terms(n.args[1])?
        } else {
            (ZERO.into(), ZERO.into())
        };
        if !anchor[id.index()] {
            if let Some(k) = linear(g, id) {
                // exact interval image of a linear step (no literal, no check)
                let (l, u) = match k {
                    LinearStep::Add => (add(&la, &lb), add(&ua, &ub)),
                    LinearStep::Sub => (sub(&la, &ub), sub(&ua, &lb)),
                    LinearStep::Neg => (neg(&ua), neg(&la)),
                    LinearStep::Scale(ci) => {
                        let (kv, (xl, xu)) = if ci == 0 {
                            (g.node(n.args[0]).op.const_value(), (lb.clone(), ub.clone()))
                        } else {
                            (g.node(n.args[1]).op.const_value(), (la.clone(), ua.clone()))
                        };
                        let kv = kv.unwrap_or(f64::NAN);
                        let kt = if ci == 0 { la.clone() } else { lb.clone() };
                        if kv >= 0.0 {
                            (mul(&kt, &xl), mul(&kt, &xu))
                        } else if kv < 0.0 {
                            (mul(&kt, &xu), mul(&kt, &xl))
                        } else {
                            return Err(LemmaError::Unsupported {
                                node: id.0,
                                op: "non-finite constant",
                            });
                        }
                    }
                };
                // used once (by a linear step, which uses each operand once): inline
                w.ivt[id.index()] = Some(if used[id.index()] == 1 {
                    (l, u)
                } else {
                    (
                        w.def_term(format!("l{}", id.0), l),
                        w.def_term(format!("u{}", id.0), u),
                    )
                });
                continue;
            }
        }
        let lo = w.def(format!("l{}", id.0), y.lo);
        let hi = w.def(format!("u{}", id.0), y.hi);
        w.ivt[id.index()] = Some((lo.clone(), hi.clone()));
        let (ca, cb) = (n.args[0], n.args[1]);
        let operand = |c: Id, (lo, hi): (String, String)| Operand {
            lo,
            hi,
            iv: iv[c.index()],
            konst: g.node(c).op.const_value(),
        };
        let a = operand(ca, (la, ua));
        let b = if n.op.arity() >= 2 {
            operand(cb, (lb, ub))
        } else {
            Operand {
                lo: lb,
                hi: ub,
                iv: Interval::point(0.0),
                konst: None,
            }
        };
        let mut step = IntervalStep {
            node: id.0,
            lo,
            hi,
            y,
            linear: linear(g, id).is_some(),
            facts: Vec::new(),
            out: Ok(None),
        };
        n.op.apply(&mut step, &[a, b]);
        for f in step.facts {
            w.fact(f);
        }
        if let Some(c) = step.out? {
            conj.push(c);
        }
    }
    Ok(conj)
}

/// An operand of an interval step: its stated interval as SMT terms (`lo`,
/// `hi`: names or, for a constant, its literal), the prover's enclosure of it
/// (`iv`) and its value if it is a constant.
#[derive(Clone, Debug)]
pub(super) struct Operand {
    lo: String,
    hi: String,
    iv: Interval,
    konst: Option<f64>,
}

/// The interval step of one node as a [`symbolic::op::Domain`]: the node's
/// stated interval (`lo`, `hi` its names, `y` its end points) is given, each
/// op's primitive writes the conjuncts `operands in their intervals ⇒ node in
/// its interval` into `out` (`None`: the end-point facts alone are the step)
/// and the end-point facts it needs into `facts`, or an error. The value
/// returned is the node itself as an operand.
pub(super) struct IntervalStep {
    node: u32,
    lo: String,
    hi: String,
    y: Interval,
    /// The node is `κ·x` with `κ` a constant ([`linear`]).
    linear: bool,
    facts: Vec<Fact>,
    out: Result<Option<String>, LemmaError>,
}

impl IntervalStep {
    /// `lo <= t <= hi`.
    fn within(&self, t: &str) -> String {
        format!("(<= {} {t}) (<= {t} {})", self.lo, self.hi)
    }

    /// `lo <= l` and `u <= hi`.
    fn ends(&self, l: &str, u: &str) -> String {
        format!("(<= {} {l}) (<= {u} {})", self.lo, self.hi)
    }

    /// Records the step's conjuncts (or error) and returns the node as an operand.
    fn put(&mut self, c: Result<Option<String>, LemmaError>) -> Operand {
        self.out = c;
        Operand {
            lo: self.lo.clone(),
            hi: self.hi.clone(),
            iv: self.y,
            konst: None,
        }
    }

    /// The error for an op (or an operand range) the format does not handle.
    fn unsupported(&self, op: &'static str) -> Result<Option<String>, LemmaError> {
        Err(LemmaError::Unsupported {
            node: self.node,
            op,
        })
    }

    /// `x·y` on a rectangle: `κ·x` by the sign of `κ`, else the four corners.
    fn product(&self, a: &Operand, b: &Operand) -> Result<Option<String>, LemmaError> {
        if !self.linear {
            // x·y on a rectangle: its extremes are at the corners
            let corners = [
                mul(&a.lo, &b.lo),
                mul(&a.lo, &b.hi),
                mul(&a.hi, &b.lo),
                mul(&a.hi, &b.hi),
            ];
            return Ok(Some(
                corners
                    .iter()
                    .map(|t| self.within(t))
                    .collect::<Vec<_>>()
                    .join(" "),
            ));
        }
        // κ·x with κ a constant: [κ lo, κ hi] or [κ hi, κ lo] by the sign of κ
        let (k, x) = if a.konst.is_some() { (a, b) } else { (b, a) };
        let kv = k.konst.unwrap_or(f64::NAN);
        if kv >= 0.0 {
            Ok(Some(self.ends(&mul(&k.lo, &x.lo), &mul(&k.lo, &x.hi))))
        } else if kv < 0.0 {
            Ok(Some(self.ends(&mul(&k.lo, &x.hi), &mul(&k.lo, &x.lo))))
        } else {
            self.unsupported("non-finite constant")
        }
    }

    /// `a^k`: increasing for odd `k > 0`, monotone on an interval without 0,
    /// minimum 0 across 0 for even `k > 0`.
    fn power(&self, a: &Operand, k: i32) -> Result<Option<String>, LemmaError> {
        let cv = a.iv;
        let (pa, pb) = (
            symbolic::smt::power(&a.lo, k),
            symbolic::smt::power(&a.hi, k),
        );
        Ok(Some(if k == 0 {
            self.within("1.0")
        } else if k % 2 != 0 && k > 0 {
            // odd positive powers are increasing
            self.ends(&pa, &pb)
        } else if cv.lo > 0.0 || cv.hi < 0.0 {
            // monotone on an interval without 0: extremes at the ends
            let sign = if cv.lo > 0.0 {
                format!("(< 0.0 {})", a.lo)
            } else {
                format!("(< {} 0.0)", a.hi)
            };
            format!("{sign} {} {}", self.within(&pa), self.within(&pb))
        } else if k > 0 {
            // even power across 0: minimum 0, maximum at an end
            let (lo, hi) = (&self.lo, &self.hi);
            format!("(<= {lo} 0.0) (<= {pa} {hi}) (<= {pb} {hi})")
        } else {
            return self.unsupported("powi (negative, across 0)");
        }))
    }

    /// `tanh` or `exp` (`op`): increasing, so each end follows from an
    /// end-point fact at (a clamp of) the operand's end; `None` if the facts
    /// alone are the step.
    fn monotone(&mut self, op: Op, a: &Operand) -> Result<Option<String>, LemmaError> {
        let fact_fn = op.exp_based().expect("tanh and exp state facts");
        let cv = a.iv;
        let tanh = op == Op::Tanh;
        if !tanh && (cv.lo.abs() > 700.0 || cv.hi.abs() > 700.0) {
            return self.unsupported("exp");
        }
        let clamp = |p: f64| {
            if tanh {
                p.clamp(-TANH_CLAMP, TANH_CLAMP)
            } else {
                p
            }
        };
        let mut parts = Vec::new();
        // lower end: f(p) >= l with p <= the child's lower end (monotone),
        // or, for tanh far left, l <= -1 < tanh
        if tanh && cv.lo < -TANH_CLAMP {
            parts.push(format!("(<= {} (- 1.0))", self.lo));
        } else {
            let p = clamp(cv.lo);
            if p != cv.lo {
                parts.push(format!("(<= {} {})", lit(p), a.lo));
            }
            self.facts.push(Fact {
                op: fact_fn,
                p,
                q: self.y.lo,
                lower: true,
            });
        }
        if tanh && cv.hi > TANH_CLAMP {
            parts.push(format!("(<= 1.0 {})", self.hi));
        } else {
            let p = clamp(cv.hi);
            if p != cv.hi {
                parts.push(format!("(<= {} {})", a.hi, lit(p)));
            }
            self.facts.push(Fact {
                op: fact_fn,
                p,
                q: self.y.hi,
                lower: false,
            });
        }
        if parts.is_empty() {
            return Ok(None); // the facts alone are the step
        }
        Ok(Some(parts.join(" ")))
    }
}

impl symbolic::op::Domain for IntervalStep {
    type Val = Operand;
    fn constant(&mut self, v: f64) -> Operand {
        let e = self.unsupported(Op::constant(v).name());
        self.put(e)
    }
    fn var(&mut self, i: u32) -> Operand {
        let e = self.unsupported(Op::Var(i).name());
        self.put(e)
    }
    fn add(&mut self, a: &Operand, b: &Operand) -> Operand {
        let c = self.ends(&add(&a.lo, &b.lo), &add(&a.hi, &b.hi));
        self.put(Ok(Some(c)))
    }
    fn sub(&mut self, a: &Operand, b: &Operand) -> Operand {
        let c = self.ends(&sub(&a.lo, &b.hi), &sub(&a.hi, &b.lo));
        self.put(Ok(Some(c)))
    }
    fn mul(&mut self, a: &Operand, b: &Operand) -> Operand {
        let c = self.product(a, b);
        self.put(c)
    }
    fn div(&mut self, a: &Operand, b: &Operand) -> Operand {
        // x/y with y of one sign is monotone in each argument: corners
        let (la, ua, lb, ub) = (&a.lo, &a.hi, &b.lo, &b.hi);
        let cs = [
            format!("(/ {la} {lb})"),
            format!("(/ {la} {ub})"),
            format!("(/ {ua} {lb})"),
            format!("(/ {ua} {ub})"),
        ];
        let mut s = format!("(or (< 0.0 {lb}) (< {ub} 0.0))");
        for t in &cs {
            s.push(' ');
            s.push_str(&self.within(t));
        }
        self.put(Ok(Some(s)))
    }
    fn neg(&mut self, a: &Operand) -> Operand {
        let c = self.ends(&format!("(- {})", a.hi), &format!("(- {})", a.lo));
        self.put(Ok(Some(c)))
    }
    fn powi(&mut self, a: &Operand, k: i32) -> Operand {
        let c = self.power(a, k);
        self.put(c)
    }
    fn sqrt(&mut self, a: &Operand) -> Operand {
        if !(a.iv.lo >= 0.0) {
            let e = self.unsupported("sqrt");
            return self.put(e);
        }
        // sqrt is increasing; sqrt(a) >= l  <=  l <= 0 or l^2 <= a
        let (la, ua, lo, hi) = (&a.lo, &a.hi, &self.lo, &self.hi);
        let c = format!(
            "(<= 0.0 {la}) (or (<= {lo} 0.0) (<= (* {lo} {lo}) {la})) (<= 0.0 {hi}) (<= {ua} (* {hi} {hi}))"
        );
        self.put(Ok(Some(c)))
    }
    fn abs(&mut self, a: &Operand) -> Operand {
        let (cv, la, ua, lo, hi) = (a.iv, &a.lo, &a.hi, &self.lo, &self.hi);
        let c = if cv.lo >= 0.0 {
            format!("(<= 0.0 {la}) (<= {lo} {la}) (<= {ua} {hi})")
        } else if cv.hi <= 0.0 {
            format!("(<= {ua} 0.0) (<= {lo} (- {ua})) (<= (- {la}) {hi})")
        } else {
            format!("(<= {lo} 0.0) (<= (- {la}) {hi}) (<= {ua} {hi})")
        };
        self.put(Ok(Some(c)))
    }
    fn tanh(&mut self, a: &Operand) -> Operand {
        let c = self.monotone(Op::Tanh, a);
        self.put(c)
    }
    fn sin(&mut self, _: &Operand) -> Operand {
        let e = self.unsupported(Op::Sin.name());
        self.put(e)
    }
    fn cos(&mut self, _: &Operand) -> Operand {
        let e = self.unsupported(Op::Cos.name());
        self.put(e)
    }
    fn exp(&mut self, a: &Operand) -> Operand {
        let c = self.monotone(Op::Exp, a);
        self.put(c)
    }
    fn atan(&mut self, _: &Operand) -> Operand {
        let e = self.unsupported(Op::Atan.name());
        self.put(e)
    }
    fn log(&mut self, _: &Operand) -> Operand {
        let e = self.unsupported(Op::Log.name());
        self.put(e)
    }
    fn sign(&mut self, a: &Operand) -> Operand {
        // sign is ±1 on one side of 0, 0 at 0, and always in [-1, 1]
        let (cv, la, ua, lo, hi) = (a.iv, &a.lo, &a.hi, &self.lo, &self.hi);
        let c = if cv.lo > 0.0 {
            format!("(< 0.0 {la}) (<= {lo} 1.0) (<= 1.0 {hi})")
        } else if cv.hi < 0.0 {
            format!("(< {ua} 0.0) (<= {lo} (- 1.0)) (<= (- 1.0) {hi})")
        } else if cv.lo == 0.0 && cv.hi == 0.0 {
            format!("(= {la} 0.0) (= {ua} 0.0) (<= {lo} 0.0) (<= 0.0 {hi})")
        } else {
            format!("(<= {lo} (- 1.0)) (<= 1.0 {hi})")
        };
        self.put(Ok(Some(c)))
    }
}
