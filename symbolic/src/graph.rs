//! The hash-consed expression DAG.

use std::collections::HashMap;
use std::fmt::Write as _;

use crate::interval::Interval;
use crate::op::{Domain, F64Point, IntervalBox, Op};

/// Index of a node in a [`Graph`]. Children always have smaller ids than parents.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Id(pub u32);

impl Id {
    /// The index as `usize`.
    #[inline]
    pub fn index(self) -> usize {
        self.0 as usize
    }
}

/// One node: an op and up to two children (unused slots hold `Id(0)`... never read).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Node {
    /// The operation.
    pub op: Op,
    /// Children; only the first `op.arity()` are meaningful.
    pub args: [Id; 2],
}

/// A hash-consed DAG of [`Node`]s stored children-first, with named variables.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    nodes: Vec<Node>,
    dedup: HashMap<Node, Id>,
    var_names: Vec<String>,
}

impl Graph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty graph with variables `names[i]` at index `i`.
    pub fn with_vars<S: AsRef<str>>(names: &[S]) -> Self {
        let mut g = Self::new();
        g.var_names = names.iter().map(|s| s.as_ref().to_string()).collect();
        g
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// True if the graph has no nodes.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// The node with this id.
    #[inline]
    pub fn node(&self, id: Id) -> Node {
        self.nodes[id.index()]
    }

    /// All nodes, children first.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// Variable names (index = variable number).
    pub fn var_names(&self) -> &[String] {
        &self.var_names
    }

    /// Number of declared variables.
    pub fn num_vars(&self) -> usize {
        self.var_names.len()
    }

    /// Name of variable `i` (`v{i}` if unnamed).
    pub fn var_name(&self, i: u32) -> String {
        self.var_names
            .get(i as usize)
            .cloned()
            .unwrap_or_else(|| format!("v{i}"))
    }

    /// Insert a node (or return the existing identical one).
    pub fn add_node(&mut self, op: Op, args: [Id; 2]) -> Id {
        let args = match op.arity() {
            0 => [Id(0), Id(0)],
            1 => [args[0], Id(0)],
            _ => args,
        };
        let node = Node { op, args };
        if let Some(&id) = self.dedup.get(&node) {
            return id;
        }
        for a in &args[..op.arity()] {
            assert!(a.index() < self.nodes.len(), "child {a:?} not in graph");
        }
        let id = Id(u32::try_from(self.nodes.len()).expect("graph too large"));
        self.nodes.push(node);
        self.dedup.insert(node, id);
        id
    }

    /// The constant `v` (read as an exact rational).
    pub fn constant(&mut self, v: f64) -> Id {
        self.add_node(Op::constant(v), [Id(0); 2])
    }

    /// Variable number `i`; declares unnamed variables up to `i` if needed.
    pub fn var(&mut self, i: u32) -> Id {
        while self.var_names.len() <= i as usize {
            let k = self.var_names.len();
            self.var_names.push(format!("v{k}"));
        }
        self.add_node(Op::Var(i), [Id(0); 2])
    }

    /// All declared variables as nodes, in order.
    pub fn vars(&mut self) -> Vec<Id> {
        (0..self.var_names.len() as u32)
            .map(|i| self.var(i))
            .collect()
    }

    /// `a + b`
    pub fn add(&mut self, a: Id, b: Id) -> Id {
        self.add_node(Op::Add, [a, b])
    }
    /// `a - b`
    pub fn sub(&mut self, a: Id, b: Id) -> Id {
        self.add_node(Op::Sub, [a, b])
    }
    /// `a * b`
    pub fn mul(&mut self, a: Id, b: Id) -> Id {
        self.add_node(Op::Mul, [a, b])
    }
    /// `a / b`
    pub fn div(&mut self, a: Id, b: Id) -> Id {
        self.add_node(Op::Div, [a, b])
    }
    /// `-a`
    pub fn neg(&mut self, a: Id) -> Id {
        self.add_node(Op::Neg, [a, Id(0)])
    }
    /// `a ^ k`
    pub fn powi(&mut self, a: Id, k: i32) -> Id {
        self.add_node(Op::Powi(k), [a, Id(0)])
    }
    /// `sqrt(a)`
    pub fn sqrt(&mut self, a: Id) -> Id {
        self.add_node(Op::Sqrt, [a, Id(0)])
    }
    /// `|a|`
    pub fn abs(&mut self, a: Id) -> Id {
        self.add_node(Op::Abs, [a, Id(0)])
    }
    /// `sign(a)` (1, 0, −1; internal: the derivative of `abs`)
    pub fn sign(&mut self, a: Id) -> Id {
        self.add_node(Op::Sign, [a, Id(0)])
    }
    /// `tanh(a)`
    pub fn tanh(&mut self, a: Id) -> Id {
        self.add_node(Op::Tanh, [a, Id(0)])
    }
    /// `sin(a)`
    pub fn sin(&mut self, a: Id) -> Id {
        self.add_node(Op::Sin, [a, Id(0)])
    }
    /// `cos(a)`
    pub fn cos(&mut self, a: Id) -> Id {
        self.add_node(Op::Cos, [a, Id(0)])
    }
    /// `exp(a)`
    pub fn exp(&mut self, a: Id) -> Id {
        self.add_node(Op::Exp, [a, Id(0)])
    }
    /// `atan(a)`
    pub fn atan(&mut self, a: Id) -> Id {
        self.add_node(Op::Atan, [a, Id(0)])
    }
    /// `log(a)` (natural logarithm)
    pub fn log(&mut self, a: Id) -> Id {
        self.add_node(Op::Log, [a, Id(0)])
    }

    /// Sum of terms (`0` for none), as a left-leaning chain.
    pub fn sum(&mut self, terms: &[Id]) -> Id {
        match terms.split_first() {
            None => self.constant(0.0),
            Some((&first, rest)) => rest.iter().fold(first, |acc, &t| self.add(acc, t)),
        }
    }

    /// Dot product `Σ a_i b_i`.
    pub fn dot(&mut self, a: &[Id], b: &[Id]) -> Id {
        assert_eq!(a.len(), b.len(), "dot of unequal lengths");
        let terms: Vec<Id> = a.iter().zip(b).map(|(&x, &y)| self.mul(x, y)).collect();
        self.sum(&terms)
    }

    /// Ids of all nodes reachable from `roots`, in increasing (children-first) order.
    pub fn reachable(&self, roots: &[Id]) -> Vec<Id> {
        let mut mark = vec![false; self.nodes.len()];
        let mut stack: Vec<Id> = roots.to_vec();
        while let Some(id) = stack.pop() {
            if mark[id.index()] {
                continue;
            }
            mark[id.index()] = true;
            let n = self.nodes[id.index()];
            stack.extend_from_slice(&n.args[..n.op.arity()]);
        }
        (0..self.nodes.len() as u32)
            .filter(|&i| mark[i as usize])
            .map(Id)
            .collect()
    }

    /// Number of distinct nodes reachable from `roots` (the DAG size).
    pub fn count_nodes(&self, roots: &[Id]) -> usize {
        self.reachable(roots).len()
    }

    /// Evaluate `roots` at the point `x` (variable `i` takes `x[i]`) in f64.
    /// Walks only the reachable nodes; use a [`crate::Tape`] in hot loops.
    pub fn eval(&self, roots: &[Id], x: &[f64]) -> Vec<f64> {
        let order = self.reachable(roots);
        let mut val = vec![0.0; self.nodes.len()];
        for id in order {
            let n = self.nodes[id.index()];
            let args = [val[n.args[0].index()], val[n.args[1].index()]];
            val[id.index()] = n.op.apply(&mut F64Point(x), &args);
        }
        roots.iter().map(|r| val[r.index()]).collect()
    }

    /// Evaluate `roots` over the box `x` (variable `i` ranges over `x[i]`)
    /// with outward-rounded interval arithmetic. Every real value of a root
    /// over the box lies inside the returned interval.
    pub fn eval_interval(&self, roots: &[Id], x: &[Interval]) -> Vec<Interval> {
        let order = self.reachable(roots);
        let mut val = vec![Interval::ENTIRE; self.nodes.len()];
        for id in order {
            let n = self.nodes[id.index()];
            let args = [val[n.args[0].index()], val[n.args[1].index()]];
            val[id.index()] = n.op.apply(&mut IntervalBox(x), &args);
        }
        roots.iter().map(|r| val[r.index()]).collect()
    }

    /// Copy the sub-DAG of `roots` from `other` into `self`, mapping variable
    /// `i` of `other` to `var_map[i]` (an arbitrary node of `self`). Returns
    /// the new ids of `roots`. This is how expressions are composed (e.g. V∘Φ).
    pub fn import(&mut self, other: &Graph, roots: &[Id], var_map: &[Id]) -> Vec<Id> {
        let order = other.reachable(roots);
        let mut map: HashMap<Id, Id> = HashMap::with_capacity(order.len());
        for id in order {
            let n = other.node(id);
            let new = match n.op {
                Op::Var(i) => var_map[i as usize],
                op => {
                    let a = map.get(&n.args[0]).copied().unwrap_or(Id(0));
                    let b = map.get(&n.args[1]).copied().unwrap_or(Id(0));
                    self.add_node(op, [a, b])
                }
            };
            map.insert(id, new);
        }
        roots.iter().map(|r| map[r]).collect()
    }

    /// Infix print-out of `root` with shared subterms expanded (for small
    /// expressions and error messages; use [`Graph::to_let_form`] for large ones).
    pub fn to_infix(&self, root: Id) -> String {
        let mut val: Vec<(String, u8)> = vec![(String::new(), 0); self.nodes.len()];
        let mut dom = Infix(self);
        for id in self.reachable(&[root]) {
            let n = self.nodes[id.index()];
            let args: Vec<(String, u8)> = n.args[..n.op.arity()]
                .iter()
                .map(|c| val[c.index()].clone())
                .collect();
            val[id.index()] = n.op.apply(&mut dom, &args);
        }
        std::mem::take(&mut val[root.index()].0)
    }

    /// Print-out with every shared interior node bound once: lines
    /// `t17 = tanh(t12 + 0.5)` followed by the roots. Deterministic.
    pub fn to_let_form(&self, roots: &[Id], root_names: &[&str]) -> String {
        let order = self.reachable(roots);
        let mut out = String::new();
        let name = |id: Id| -> String {
            let n = self.node(id);
            match (n.op.const_value(), n.op.var_index()) {
                (Some(v), _) => format!("{v:?}"),
                (None, Some(i)) => self.var_name(i),
                (None, None) => format!("t{}", id.0),
            }
        };
        for id in &order {
            let n = self.node(*id);
            let (a, b) = (name(n.args[0]), name(n.args[1]));
            let rhs = match n.op {
                Op::Const(_) | Op::Var(_) => continue,
                Op::Add | Op::Sub | Op::Mul | Op::Div => format!("{a} {} {b}", n.op.name()),
                Op::Neg => format!("-{a}"),
                Op::Powi(k) => format!("{a}^{k}"),
                op @ (Op::Sqrt
                | Op::Abs
                | Op::Tanh
                | Op::Sin
                | Op::Cos
                | Op::Exp
                | Op::Atan
                | Op::Log
                | Op::Sign) => {
                    format!("{}({a})", op.name())
                }
            };
            let _ = writeln!(out, "t{} = {rhs}", id.0);
        }
        for (i, r) in roots.iter().enumerate() {
            let label = root_names.get(i).copied().unwrap_or("out");
            let _ = writeln!(out, "{label} = {}", name(*r));
        }
        out
    }
}

/// Infix text as a domain: a value is its text and its precedence (1 for
/// `+ -`, 2 for `* /`, 3 for negation, 4 for powers, 5 for atoms and calls;
/// 0 for a negative constant, which is parenthesised wherever it is an
/// operand). An operand is parenthesised when it binds more loosely than its
/// position needs.
struct Infix<'g>(&'g Graph);

/// `a` in a position that needs precedence at least `p`.
fn operand(a: &(String, u8), p: u8) -> String {
    if a.1 < p {
        format!("({})", a.0)
    } else {
        a.0.clone()
    }
}

impl Infix<'_> {
    fn infix(op: Op, prec: u8, a: &(String, u8), b: &(String, u8)) -> (String, u8) {
        // the right operand of - and / binds tighter
        let rp = if matches!(op, Op::Sub | Op::Div) {
            prec + 1
        } else {
            prec
        };
        let t = format!("{} {} {}", operand(a, prec), op.name(), operand(b, rp));
        (t, prec)
    }

    fn call(op: Op, a: &(String, u8)) -> (String, u8) {
        (format!("{}({})", op.name(), a.0), 5)
    }
}

impl Domain for Infix<'_> {
    type Val = (String, u8);
    fn constant(&mut self, v: f64) -> Self::Val {
        (format!("{v:?}"), if v < 0.0 { 0 } else { 5 })
    }
    fn var(&mut self, i: u32) -> Self::Val {
        (self.0.var_name(i), 5)
    }
    fn add(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val {
        Self::infix(Op::Add, 1, a, b)
    }
    fn sub(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val {
        Self::infix(Op::Sub, 1, a, b)
    }
    fn mul(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val {
        Self::infix(Op::Mul, 2, a, b)
    }
    fn div(&mut self, a: &Self::Val, b: &Self::Val) -> Self::Val {
        Self::infix(Op::Div, 2, a, b)
    }
    fn neg(&mut self, a: &Self::Val) -> Self::Val {
        (format!("-{}", operand(a, 4)), 3)
    }
    fn powi(&mut self, a: &Self::Val, k: i32) -> Self::Val {
        let t = if k < 0 {
            format!("{}^({k})", operand(a, 5))
        } else {
            format!("{}^{k}", operand(a, 5))
        };
        (t, 4)
    }
    fn sqrt(&mut self, a: &Self::Val) -> Self::Val {
        Self::call(Op::Sqrt, a)
    }
    fn abs(&mut self, a: &Self::Val) -> Self::Val {
        Self::call(Op::Abs, a)
    }
    fn tanh(&mut self, a: &Self::Val) -> Self::Val {
        Self::call(Op::Tanh, a)
    }
    fn sin(&mut self, a: &Self::Val) -> Self::Val {
        Self::call(Op::Sin, a)
    }
    fn cos(&mut self, a: &Self::Val) -> Self::Val {
        Self::call(Op::Cos, a)
    }
    fn exp(&mut self, a: &Self::Val) -> Self::Val {
        Self::call(Op::Exp, a)
    }
    fn atan(&mut self, a: &Self::Val) -> Self::Val {
        Self::call(Op::Atan, a)
    }
    fn log(&mut self, a: &Self::Val) -> Self::Val {
        Self::call(Op::Log, a)
    }
    fn sign(&mut self, a: &Self::Val) -> Self::Val {
        Self::call(Op::Sign, a)
    }
}
