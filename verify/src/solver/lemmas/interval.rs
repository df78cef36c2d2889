//! The natural-interval node lemmas: one query per node, "children in
//! their intervals ⇒ node in its interval" ([`NodeQuery`] through `Op::apply`).

use std::fmt::Write as _;

use symbolic::smt::lit;
use symbolic::{Graph, Id, Interval, Op};

use super::facts::{Fact, FactMap};
use super::{bounds_on, check_bounded, LemmaError, TANH_CLAMP};

/// An operand of a node query: the child's id and the generic constant
/// (`c0`, `c1`) that stands for it in the query.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Child {
    id: Id,
    sym: &'static str,
}

/// The natural-interval query of one node as a [`symbolic::op::Domain`]:
/// each op's primitive writes the hypotheses (the children in their
/// intervals, the end-point facts it uses) into `hyp`, the node's value as a
/// term of its children into `expr`, the facts it states into `facts`, or an
/// error. The value returned is the node itself as an operand.
pub(crate) struct NodeQuery<'a> {
    g: &'a Graph,
    iv: &'a [Interval],
    node: Id,
    hyp: String,
    facts: Vec<Fact>,
    expr: Result<String, LemmaError>,
}

impl NodeQuery<'_> {
    /// A child as a term: a constant's exact literal, or the generic constant
    /// `sym` with its interval as hypotheses.
    fn child(&mut self, c: &Child) -> Result<String, LemmaError> {
        if let Op::Const(bits) = self.g.node(c.id).op {
            return Ok(lit(f64::from_bits(bits)));
        }
        let cv = self.iv[c.id.index()];
        check_bounded(self.g, c.id, cv)?;
        self.hyp.push_str(&bounds_on(c.sym, cv));
        Ok(c.sym.to_string())
    }

    /// The node's own interval must be bounded.
    fn bounded(&self) -> Result<(), LemmaError> {
        check_bounded(self.g, self.node, self.iv[self.node.index()])
    }

    /// The error for an op (or an operand range) the format does not handle.
    fn unsupported(&self, op: &'static str) -> Result<String, LemmaError> {
        Err(LemmaError::Unsupported {
            node: self.node.0,
            op,
        })
    }

    /// Records the node's term (or error) and returns the node as an operand.
    fn put(&mut self, e: Result<String, LemmaError>) -> Child {
        self.expr = e;
        Child {
            id: self.node,
            sym: "",
        }
    }

    /// `(op a b)` for the arithmetic ops.
    fn binary(&mut self, op: Op, a: &Child, b: &Child) -> Result<String, LemmaError> {
        self.bounded()?;
        let a = self.child(a)?;
        let b = self.child(b)?;
        Ok(format!("({} {a} {b})", op.smt_name().unwrap_or("?")))
    }

    /// A unary op whose term is `f(a)` of the child's term.
    fn unary(&mut self, a: &Child, f: impl Fn(&str) -> String) -> Result<String, LemmaError> {
        self.bounded()?;
        let a = self.child(a)?;
        Ok(f(&a))
    }

    /// `sqrt(a)` as the non-negative `s` with `s² = a`.
    fn root(&mut self, a: &Child) -> Result<String, LemmaError> {
        self.bounded()?;
        let cv = self.iv[a.id.index()];
        if !(cv.lo >= 0.0) {
            return self.unsupported("sqrt");
        }
        let a = self.child(a)?;
        let _ = writeln!(self.hyp, "(assert (>= s 0.0))\n(assert (= (* s s) {a}))");
        Ok("s".into())
    }

    /// `tanh` or `exp` (`op`) as an uninterpreted function with its range and
    /// the end-point facts at (a clamp of) the child's ends, carried by
    /// monotonicity.
    fn monotone(&mut self, op: Op, c: &Child) -> Result<String, LemmaError> {
        let fact_fn = op.exp_based().expect("tanh and exp state facts");
        let tanh = op == Op::Tanh;
        self.bounded()?;
        let y = self.iv[self.node.index()];
        let cv = self.iv[c.id.index()];
        check_bounded(self.g, c.id, cv)?;
        let a = self.child(c)?;
        let f = if tanh { "f_tanh" } else { "f_exp" };
        // Facts are stated at p_lo <= cv.lo and p_hi >= cv.hi. For tanh,
        // an end beyond ±40 uses the fact at ±40 (monotonicity carries it)
        // or, on the far side, only the range fact -1 < tanh < 1.
        if !tanh && (cv.lo.abs() > 700.0 || cv.hi.abs() > 700.0) {
            return self.unsupported("exp");
        }
        let range = if tanh {
            format!("(assert (< (- 1.0) ({f} {a})))\n(assert (< ({f} {a}) 1.0))\n")
        } else {
            format!("(assert (< 0.0 ({f} {a})))\n")
        };
        self.hyp.push_str(&range);
        let clamp = |p: f64| {
            if tanh {
                p.clamp(-TANH_CLAMP, TANH_CLAMP)
            } else {
                p
            }
        };
        let lower_needed = !(tanh && cv.lo < -TANH_CLAMP);
        let upper_needed = !(tanh && cv.hi > TANH_CLAMP);
        if lower_needed {
            let p = clamp(cv.lo);
            let fact = Fact {
                op: fact_fn,
                p,
                q: y.lo,
                lower: true,
            };
            self.hyp.push_str(&fact.axiom());
            let l = lit(p);
            let _ = writeln!(
                self.hyp,
                "(assert (=> (<= {l} {a}) (<= ({f} {l}) ({f} {a}))))"
            );
            self.facts.push(fact);
        }
        if upper_needed {
            let p = clamp(cv.hi);
            let fact = Fact {
                op: fact_fn,
                p,
                q: y.hi,
                lower: false,
            };
            self.hyp.push_str(&fact.axiom());
            let h = lit(p);
            let _ = writeln!(
                self.hyp,
                "(assert (=> (<= {a} {h}) (<= ({f} {a}) ({f} {h}))))"
            );
            self.facts.push(fact);
        }
        Ok(format!("({f} {a})"))
    }
}

impl symbolic::op::Domain for NodeQuery<'_> {
    type Val = Child;
    fn constant(&mut self, v: f64) -> Child {
        let e = self.unsupported(Op::constant(v).name());
        self.put(e)
    }
    fn var(&mut self, i: u32) -> Child {
        let e = self.unsupported(Op::Var(i).name());
        self.put(e)
    }
    fn add(&mut self, a: &Child, b: &Child) -> Child {
        let e = self.binary(Op::Add, a, b);
        self.put(e)
    }
    fn sub(&mut self, a: &Child, b: &Child) -> Child {
        let e = self.binary(Op::Sub, a, b);
        self.put(e)
    }
    fn mul(&mut self, a: &Child, b: &Child) -> Child {
        let e = self.binary(Op::Mul, a, b);
        self.put(e)
    }
    fn div(&mut self, a: &Child, b: &Child) -> Child {
        let e = self.binary(Op::Div, a, b);
        self.put(e)
    }
    fn neg(&mut self, a: &Child) -> Child {
        let e = self.unary(a, |a| format!("(- {a})"));
        self.put(e)
    }
    fn powi(&mut self, a: &Child, k: i32) -> Child {
        let e = self.unary(a, |a| symbolic::smt::power(a, k));
        self.put(e)
    }
    fn sqrt(&mut self, a: &Child) -> Child {
        let e = self.root(a);
        self.put(e)
    }
    fn abs(&mut self, a: &Child) -> Child {
        let e = self.unary(a, |a| format!("(ite (>= {a} 0.0) {a} (- {a}))"));
        self.put(e)
    }
    fn tanh(&mut self, a: &Child) -> Child {
        let e = self.monotone(Op::Tanh, a);
        self.put(e)
    }
    fn sin(&mut self, _: &Child) -> Child {
        let e = self.unsupported(Op::Sin.name());
        self.put(e)
    }
    fn cos(&mut self, _: &Child) -> Child {
        let e = self.unsupported(Op::Cos.name());
        self.put(e)
    }
    fn exp(&mut self, a: &Child) -> Child {
        let e = self.monotone(Op::Exp, a);
        self.put(e)
    }
    fn atan(&mut self, _: &Child) -> Child {
        let e = self.unsupported(Op::Atan.name());
        self.put(e)
    }
    fn log(&mut self, _: &Child) -> Child {
        let e = self.unsupported(Op::Log.name());
        self.put(e)
    }
    fn sign(&mut self, a: &Child) -> Child {
        let e = self.unary(a, |a| {
            format!("(ite (> {a} 0.0) 1.0 (ite (< {a} 0.0) (- 1.0) 0.0))")
        });
        self.put(e)
    }
}

/// The natural-interval node lemmas for the nodes `order` with intervals
/// `iv` (appended to `lemmas`, end-point facts collected in `facts`);
/// returns the number of checks written.
pub(crate) fn interval_section(
    g: &Graph,
    order: &[Id],
    iv: &[Interval],
    facts: &mut FactMap,
    lemmas: &mut String,
) -> Result<usize, LemmaError> {
    let mut checks = 0usize;
    for &id in order {
        let n = g.node(id);
        let y = iv[id.index()];
        if matches!(n.op, Op::Const(_) | Op::Var(_)) {
            continue;
        }
        let second = if n.op.arity() >= 2 {
            n.args[1]
        } else {
            n.args[0]
        };
        let args = [
            Child {
                id: n.args[0],
                sym: "c0",
            },
            Child {
                id: second,
                sym: "c1",
            },
        ];
        let mut q = NodeQuery {
            g,
            iv,
            node: id,
            hyp: String::new(),
            facts: Vec::new(),
            expr: Ok(String::new()),
        };
        n.op.apply(&mut q, &args);
        let expr = q.expr?;
        let hyp = q.hyp;
        for fact in q.facts {
            facts.insert(fact.key(), fact);
        }
        let _ = writeln!(
            lemmas,
            "; node {} ({}) in [{}, {}]",
            id.0,
            n.op.name(),
            y.lo,
            y.hi
        );
        lemmas.push_str("(push 1)\n");
        lemmas.push_str(&hyp);
        let _ = writeln!(
            lemmas,
            "(assert (not (and (<= {} {expr}) (<= {expr} {}))))",
            lit(y.lo),
            lit(y.hi)
        );
        lemmas.push_str("(check-sat)\n(pop 1)\n");
        checks += 1;
    }
    Ok(checks)
}
