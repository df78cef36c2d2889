//! Differentiation on the DAG. Derivatives are new IR nodes that share
//! subexpressions with the original (e.g. `d tanh(u) = 1 - tanh(u)^2` reuses
//! the `tanh(u)` node), so they can be simplified, proved and emitted like
//! any other expression.

use std::collections::HashMap;

use crate::graph::{Graph, Id};
use crate::op::Op;

impl Graph {
    /// Reverse-mode gradient of `root` with respect to the nodes `wrt`
    /// (usually variables). Returns one node per entry of `wrt`.
    pub fn grad(&mut self, root: Id, wrt: &[Id]) -> Vec<Id> {
        let order = self.reachable(&[root]);
        let mut adj: HashMap<Id, Id> = HashMap::new();
        let one = self.constant(1.0);
        adj.insert(root, one);
        for &id in order.iter().rev() {
            let Some(&g_id) = adj.get(&id) else { continue };
            let n = self.node(id);
            let ar = n.op.arity();
            if ar == 0 {
                continue;
            }
            let parts = n.op.der(self, &id, &n.args[..ar]);
            for (&child, &part) in n.args.iter().zip(&parts).take(ar) {
                let contrib = self.mul(g_id, part);
                let new = match adj.get(&child) {
                    Some(&prev) => self.add(prev, contrib),
                    None => contrib,
                };
                adj.insert(child, new);
            }
        }
        let zero = self.constant(0.0);
        wrt.iter()
            .map(|w| adj.get(w).copied().unwrap_or(zero))
            .collect()
    }

    /// Forward-mode directional derivative (JVP): for each root, the node
    /// `Σ_i ∂root/∂wrt_i · dir_i`. Only the tangent of nodes that depend on
    /// `wrt` is built, so the cost is one pass over the DAG.
    pub fn jvp(&mut self, roots: &[Id], wrt: &[Id], dir: &[Id]) -> Vec<Id> {
        assert_eq!(wrt.len(), dir.len(), "jvp: wrt and dir lengths differ");
        let order = self.reachable(roots);
        let mut tan: HashMap<Id, Id> = wrt.iter().copied().zip(dir.iter().copied()).collect();
        for &id in &order {
            if tan.contains_key(&id) {
                continue;
            }
            let n = self.node(id);
            let ar = n.op.arity();
            if ar == 0 {
                continue;
            }
            let ta = tan.get(&n.args[0]).copied();
            let tb = if ar == 2 {
                tan.get(&n.args[1]).copied()
            } else {
                None
            };
            if ta.is_none() && tb.is_none() {
                continue;
            }
            let t = match n.op {
                // linear ops: no partials needed
                Op::Add => match (ta, tb) {
                    (Some(x), Some(y)) => self.add(x, y),
                    (Some(x), None) | (None, Some(x)) => x,
                    (None, None) => unreachable!(),
                },
                Op::Sub => match (ta, tb) {
                    (Some(x), Some(y)) => self.sub(x, y),
                    (Some(x), None) => x,
                    (None, Some(y)) => self.neg(y),
                    (None, None) => unreachable!(),
                },
                Op::Neg => {
                    let x = ta.expect("unary tangent");
                    self.neg(x)
                }
                // leaves have no arguments (skipped above)
                Op::Const(_) | Op::Var(_) => unreachable!("a leaf has no tangent to push"),
                op @ (Op::Mul
                | Op::Div
                | Op::Powi(_)
                | Op::Sqrt
                | Op::Abs
                | Op::Tanh
                | Op::Sin
                | Op::Cos
                | Op::Exp
                | Op::Atan
                | Op::Log
                | Op::Sign) => {
                    let parts = op.der(self, &id, &n.args[..ar]);
                    let mut terms = Vec::with_capacity(2);
                    if let Some(x) = ta {
                        terms.push(self.mul(parts[0], x));
                    }
                    if let Some(y) = tb {
                        terms.push(self.mul(parts[1], y));
                    }
                    self.sum(&terms)
                }
            };
            tan.insert(id, t);
        }
        let zero = self.constant(0.0);
        roots
            .iter()
            .map(|r| tan.get(r).copied().unwrap_or(zero))
            .collect()
    }
}
