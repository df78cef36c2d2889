//! egg simplification with sound real-arithmetic rules.
//!
//! PLACEHOLDER INTERFACE (being implemented): `simplify` currently copies
//! the roots unchanged and reports `StopReason::NotRun`.

use crate::graph::{Graph, Id};

/// Runner limits (always set; egg's defaults are not relied upon).
#[derive(Clone, Debug, PartialEq)]
pub struct Limits {
    /// Maximum rewrite iterations.
    pub iterations: usize,
    /// Maximum e-graph nodes.
    pub nodes: usize,
    /// Maximum wall-clock time in seconds.
    pub seconds: f64,
}

impl Default for Limits {
    fn default() -> Self {
        Limits { iterations: 8, nodes: 50_000, seconds: 5.0 }
    }
}

/// What the runner did.
#[derive(Clone, Debug, PartialEq)]
pub struct SimplifyReport {
    /// egg's stop reason, printed (`Saturated`, `IterationLimit(8)`, ...).
    pub stop_reason: String,
    /// Iterations run.
    pub iterations: usize,
    /// DAG nodes reachable from the roots before.
    pub nodes_before: usize,
    /// DAG nodes reachable from the roots after.
    pub nodes_after: usize,
}

/// A simplified copy: a fresh graph (same variable names) and the new roots.
#[derive(Clone, Debug)]
pub struct Simplified {
    /// The new graph.
    pub graph: Graph,
    /// The roots, in the order given.
    pub roots: Vec<Id>,
    /// Runner report.
    pub report: SimplifyReport,
}

/// Simplify `roots` of `g`.
pub fn simplify(g: &Graph, roots: &[Id], _limits: &Limits) -> Simplified {
    let mut out = Graph::with_vars(g.var_names());
    let vars = out.vars();
    let new_roots = out.import(g, roots, &vars);
    let n = g.count_nodes(roots);
    Simplified {
        graph: out,
        roots: new_roots,
        report: SimplifyReport {
            stop_reason: "NotRun".into(),
            iterations: 0,
            nodes_before: n,
            nodes_after: n,
        },
    }
}
