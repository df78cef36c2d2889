//! Load-time checks of a parsed spec: the things that parse but make every
//! later step meaningless (rules and their reasons: `docs/spec-format.md`,
//! "Load-time checks").
//!
//! Errors (the spec is refused):
//! - f or g provably undefined somewhere in X: a division (or negative power)
//!   whose denominator is identically 0, is exactly 0 in f64 at a sample point
//!   of X, or changes sign between two sample points while being continuous
//!   on X (then it is 0 on the segment between them, inside the convex box X);
//!   a `sqrt` whose argument is provably negative at a point of X;
//! - f or g not finite (f64) at a sample point of X;
//! - f(0) ≠ 0, proved by interval evaluation at the origin beyond rounding size;
//! - a column `g[i]` identically 0 on X (input i acts on nothing);
//! - a state whose derivative is identically 0 on X (it can never be moved to 0);
//! - ū larger than every ‖u‖₂ with u in U.
//!
//! Warnings (the spec loads, [`SystemSpec::warnings`] says why to look):
//! - a denominator or `sqrt` argument that interval arithmetic with bisection
//!   could not keep away from 0 (resp. ≥ 0) on X, though no sample point
//!   showed a problem — interval arithmetic may just be loose there;
//! - f(0) nonzero but of rounding size (e.g. `sin(theta + pi)` with an f64 π);
//! - a state no input can influence, directly or through other states;
//! - some u with ‖u‖₂ ≤ ū lies outside U (the data never excited the plant there).

use std::collections::BTreeSet;
use std::fmt;

use symbolic::op::Definedness;
use symbolic::plant::PlantIr;
use symbolic::{Graph, Id, Interval};

use super::{line_col, Reader, SpecError, SystemSpec};

/// A finding that does not make the spec unusable but deserves a look. It
/// is positioned like a [`SpecError`]: origin, 1-based line and column in
/// the TOML text, and the field.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SpecWarning {
    /// File path or `builtin:NAME`.
    pub origin: String,
    /// 1-based line.
    pub line: usize,
    /// 1-based column.
    pub column: usize,
    /// The field, e.g. `f[1]`, `states[2]`, `u_bar`.
    pub field: String,
    /// What deserves a look.
    pub message: String,
}

impl fmt::Display for SpecWarning {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{}: line {}, column {}: warning: field `{}`: {}",
            self.origin, self.line, self.column, self.field, self.message
        )
    }
}

/// Byte offsets in the TOML text of the values the checks point at.
#[derive(Clone, Debug, Default)]
pub(super) struct Sites {
    /// Start of the expression text of `f[i]`.
    pub f: Vec<usize>,
    /// Start of the expression text of `g[i][j]`.
    pub g: Vec<Vec<usize>>,
    /// Start of the array `g[i]`.
    pub g_cols: Vec<usize>,
    /// Start of the name `states[j]`.
    pub states: Vec<usize>,
    /// Start of the `u_bar` value, if the key is given.
    pub u_bar: Option<usize>,
    /// Start of the `u_ub` array (where a defaulted ū comes from).
    pub u_ub: usize,
    /// Start of the `r` value, if the key is given.
    pub r: Option<usize>,
    /// Start of the `x_ub` array, if the key is given (where a defaulted r
    /// comes from).
    pub x_ub: Option<usize>,
}

/// Interval evaluations one partial operation may spend on bisecting X to
/// prove its denominator (or `sqrt` argument) safe. Specs are tiny graphs,
/// so this costs milliseconds.
const BISECTION_BUDGET: usize = 2048;

/// Halton points added to the origin, the centre and the corners of X.
const HALTON_POINTS: usize = 256;

/// Corners of X are sampled only up to this many states (2^n points).
const MAX_CORNER_STATES: usize = 8;

/// |f_i(0)| below this (relative to 1 + the largest |f_i| at the sample
/// points) is a rounding-size offset: a warning, not an error.
const ROUNDING_OFFSET: f64 = 1e-9;

/// The enclosure proves the value 0 up to the smallest normal f64: outward
/// rounding widens an exact `0 * x` to ± one subnormal, so `== [0, 0]`
/// would miss it.
fn negligible(i: Interval) -> bool {
    i.lo >= -f64::MIN_POSITIVE && i.hi <= f64::MIN_POSITIVE
}

/// Which partial operation a node is, with the child that must stay safe.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Partial {
    /// `a / d` or `d ^ k` with k < 0: `d ≠ 0` needed.
    Denominator(Id),
    /// `sqrt(a)`: `a ≥ 0` needed.
    SqrtArg(Id),
    /// `log(a)` (also a non-integer power `a^p`, written `exp(p log a)`): `a > 0` needed.
    LogArg(Id),
}

fn partial_of(g: &Graph, id: Id) -> Option<Partial> {
    let n = g.node(id);
    match n.op.definedness() {
        Definedness::Everywhere => None,
        Definedness::NonZero(k) => Some(Partial::Denominator(n.args[k])),
        Definedness::NonNegative(k) => Some(Partial::SqrtArg(n.args[k])),
        Definedness::Positive(k) => Some(Partial::LogArg(n.args[k])),
    }
}

impl Partial {
    fn child(self) -> Id {
        match self {
            Partial::Denominator(d) | Partial::SqrtArg(d) | Partial::LogArg(d) => d,
        }
    }

    /// The enclosure `i` of the child proves the operation defined.
    fn safe(self, i: Interval) -> bool {
        match self {
            Partial::Denominator(_) => Definedness::NonZero(0),
            Partial::SqrtArg(_) => Definedness::NonNegative(0),
            Partial::LogArg(_) => Definedness::Positive(0),
        }
        .holds_on(i)
    }
}

/// Sample points of X: the origin, the centre, the corners (small n) and
/// Halton points — deterministic, so a spec's verdict never changes.
fn sample_points(lb: &[f64], ub: &[f64]) -> Vec<Vec<f64>> {
    let n = lb.len();
    let mut pts = vec![vec![0.0; n]];
    pts.push(lb.iter().zip(ub).map(|(l, u)| 0.5 * l + 0.5 * u).collect());
    if n <= MAX_CORNER_STATES {
        for mask in 0..(1usize << n) {
            pts.push(
                (0..n)
                    .map(|i| if mask >> i & 1 == 1 { ub[i] } else { lb[i] })
                    .collect(),
            );
        }
    }
    let primes = first_primes(n);
    for k in 1..=HALTON_POINTS {
        pts.push(
            (0..n)
                .map(|i| (lb[i] + halton(k, primes[i]) * (ub[i] - lb[i])).clamp(lb[i], ub[i]))
                .collect(),
        );
    }
    pts
}

fn first_primes(n: usize) -> Vec<usize> {
    let mut ps: Vec<usize> = Vec::with_capacity(n);
    let mut c = 2;
    while ps.len() < n {
        if ps.iter().all(|p| c % p != 0) {
            ps.push(c);
        }
        c += 1;
    }
    ps
}

fn halton(mut k: usize, base: usize) -> f64 {
    let (mut f, mut r) = (1.0, 0.0);
    while k > 0 {
        f /= base as f64;
        r += f * (k % base) as f64;
        k /= base;
    }
    r
}

fn point_box(x: &[f64]) -> Vec<Interval> {
    x.iter().map(|&v| Interval::point(v)).collect()
}

fn fmt_point(states: &[String], x: &[f64]) -> String {
    let parts: Vec<String> = states
        .iter()
        .zip(x)
        .map(|(s, v)| format!("{s} = {v}"))
        .collect();
    format!("({})", parts.join(", "))
}

/// Shortest round-trip digits; exponent form for very small or large magnitudes.
fn fmt_f64(v: f64) -> String {
    let a = v.abs();
    if v == 0.0 || !v.is_finite() || (1e-4..1e7).contains(&a) {
        format!("{v}")
    } else {
        format!("{v:e}")
    }
}

fn fmt_interval(i: Interval) -> String {
    format!("[{}, {}]", fmt_f64(i.lo), fmt_f64(i.hi))
}

/// Try to prove `ok` of the enclosure of `root` on every sub-box of `x` by
/// bisection (breadth first, so the budget is spread over X rather than
/// spent in one corner).
fn proved_by_bisection(g: &Graph, root: Id, ok: impl Fn(Interval) -> bool, x: &[Interval]) -> bool {
    let mut queue = std::collections::VecDeque::from([x.to_vec()]);
    let mut spent = 0;
    while let Some(b) = queue.pop_front() {
        spent += 1;
        if spent > BISECTION_BUDGET {
            return false;
        }
        if ok(g.eval_interval(&[root], &b)[0]) {
            continue;
        }
        let (l, r) = symbolic::interval::bisect(&b);
        queue.push_back(l);
        queue.push_back(r);
    }
    true
}

/// A warning at byte `offset` of the spec text.
pub(super) fn warning(rd: &Reader<'_>, offset: usize, field: &str, message: String) -> SpecWarning {
    let (line, column) = line_col(rd.src, offset);
    SpecWarning {
        origin: rd.origin.to_string(),
        line,
        column,
        field: field.to_string(),
        message,
    }
}

/// Every check: the plant's (when the spec gives f and g; a data-only spec
/// has nothing to check there), then ū against U.
pub(super) fn check(
    spec: &SystemSpec,
    sites: &Sites,
    rd: &Reader<'_>,
) -> Result<Vec<SpecWarning>, SpecError> {
    let mut warnings = match &spec.plant {
        Some(plant) => check_plant(spec, plant, sites, rd)?,
        None => Vec::new(),
    };
    warnings.extend(check_input_bound(spec, sites, rd)?);
    warnings.extend(check_ball(spec, sites, rd));
    Ok(warnings)
}

/// The excluded ball `B_r` reaches the boundary of X: every claim is about
/// `X \ B_r`, so the states of X within r of the origin — along some state,
/// all of its range — are left out of it.
fn check_ball(spec: &SystemSpec, sites: &Sites, rd: &Reader<'_>) -> Option<SpecWarning> {
    let (i, reach) = spec
        .x_lb
        .iter()
        .zip(&spec.x_ub)
        .map(|(l, u)| (-l).min(*u))
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    // (an origin on a face of X is another problem: every ball reaches it)
    if spec.r == 0.0 || reach == 0.0 || spec.r < reach {
        return None;
    }
    let (at, how) = match (sites.r, sites.x_ub) {
        (Some(at), _) => (at, ""),
        (None, Some(at)) => (at, " (the default)"),
        (None, None) => return None,
    };
    Some(warning(
        rd,
        at,
        "r",
        format!(
            "the excluded ball r = {}{how} reaches the boundary of X along state '{}' (X = [{}, {}]): \
             the certificates are about X outside the ball, so they say nothing about the \
             states of X within r of the origin; give an r below {}",
            fmt_f64(spec.r),
            spec.states[i],
            fmt_f64(spec.x_lb[i]),
            fmt_f64(spec.x_ub[i]),
            fmt_f64(reach)
        ),
    ))
}

/// The plant's checks, in the order their messages are most useful: a division by
/// zero explains a non-finite value, which explains a failed f(0) = 0.
fn check_plant(
    spec: &SystemSpec,
    plant: &PlantIr,
    sites: &Sites,
    rd: &Reader<'_>,
) -> Result<Vec<SpecWarning>, SpecError> {
    let g = &plant.graph;
    let n = spec.n();
    let xbox: Vec<Interval> = spec
        .x_lb
        .iter()
        .zip(&spec.x_ub)
        .map(|(&l, &u)| Interval::new(l, u))
        .collect();
    let samples = sample_points(&spec.x_lb, &spec.x_ub);
    let mut warnings = Vec::new();
    let warn = |offset: usize, field: &str, message: String| warning(rd, offset, field, message);

    // every expression with its field name and position, f first
    let mut exprs: Vec<(Id, String, usize)> = Vec::new();
    for (i, &id) in plant.f.iter().enumerate() {
        exprs.push((id, format!("f[{i}]"), sites.f[i]));
    }
    for (i, col) in plant.g.iter().enumerate() {
        for (j, &id) in col.iter().enumerate() {
            exprs.push((id, format!("g[{i}][{j}]"), sites.g[i][j]));
        }
    }

    // 1. partial operations over X; each node is judged once, under the
    // first field that uses it
    let mut judged: BTreeSet<Id> = BTreeSet::new();
    let mut unsafe_nodes: BTreeSet<Id> = BTreeSet::new();
    for (root, field, at) in &exprs {
        for id in g.reachable(&[*root]) {
            let Some(p) = partial_of(g, id) else { continue };
            if !judged.insert(id) {
                continue;
            }
            let d = p.child();
            let sub = g.reachable(&[d]);
            if sub.iter().any(|s| unsafe_nodes.contains(s)) {
                // an inner operation was already reported; its enclosure is useless here
                unsafe_nodes.insert(id);
                continue;
            }
            let over_x = g.eval_interval(&[d], &xbox)[0];
            if p.safe(over_x) {
                continue;
            }
            let text = g.to_infix(d);
            if let Some(message) = refuted(g, p, &text, over_x, &samples, &spec.states) {
                return Err(rd.err(*at, field, message));
            }
            if proved_by_bisection(g, d, |i| p.safe(i), &xbox) {
                continue;
            }
            unsafe_nodes.insert(id);
            let what = match p {
                Partial::Denominator(_) => format!(
                    "interval arithmetic could not keep the denominator `{text}` away from 0 on X \
                     (enclosure over X {}, not narrowed by {BISECTION_BUDGET} bisection steps)",
                    fmt_interval(over_x)
                ),
                Partial::SqrtArg(_) => format!(
                    "interval arithmetic could not show the argument `{text}` of sqrt ≥ 0 on X \
                     (enclosure over X {}, not narrowed by {BISECTION_BUDGET} bisection steps)",
                    fmt_interval(over_x)
                ),
                Partial::LogArg(_) => format!(
                    "interval arithmetic could not show the argument `{text}` of log (or of a \
                     non-integer power) > 0 on X (enclosure over X {}, not narrowed by \
                     {BISECTION_BUDGET} bisection steps)",
                    fmt_interval(over_x)
                ),
            };
            warnings.push(warn(
                *at,
                field,
                format!(
                    "{what}; no problem at {} sample points: check that it cannot happen in X",
                    samples.len()
                ),
            ));
        }
    }

    // 2. the origin: f(0) = 0 (an equilibrium), g(0) finite
    let origin = vec![0.0; n];
    let scale: Vec<f64> = plant
        .f
        .iter()
        .map(|&id| {
            samples
                .iter()
                .map(|x| g.eval(&[id], x)[0].abs())
                .filter(|v| v.is_finite())
                .fold(1.0, f64::max)
        })
        .collect();
    for (root, field, at) in &exprs {
        let v = g.eval(&[*root], &origin)[0];
        let enc = g.eval_interval(&[*root], &point_box(&origin))[0];
        if !v.is_finite() || !enc.is_bounded() {
            return Err(rd.err(
                *at,
                field,
                format!(
                    "not finite at the origin: evaluates to {v} (enclosure {}); f and g must be \
                     defined at x = 0",
                    fmt_interval(enc)
                ),
            ));
        }
        let Some(i) = field
            .strip_prefix("f[")
            .and_then(|s| s.strip_suffix(']'))
            .and_then(|s| s.parse::<usize>().ok())
        else {
            continue;
        };
        if enc.contains(0.0) {
            continue;
        }
        let state = &spec.states[i];
        if v.abs() <= ROUNDING_OFFSET * scale[i] {
            warnings.push(warn(
                *at,
                field,
                format!(
                    "f[{i}] = {v:e} at the origin (enclosure {}), not exactly 0: the origin is \
                     an equilibrium only up to rounding (a constant such as an f64 π?)",
                    fmt_interval(enc)
                ),
            ));
            continue;
        }
        let message = match &spec.operating_point {
            None => format!(
                "f[{i}] = {v} at the origin (d{state}/dt at x = 0, u = 0; enclosure {}), but the \
                 origin must be an equilibrium, f(0) = 0, or every CLF claim about it is void \
                 (equations written around another equilibrium: give it as `x_eq` and the input \
                 that holds it as `u_eq`)",
                fmt_interval(enc)
            ),
            Some(op) => format!(
                "f[{i}] + (G u_eq)[{i}] = {v} at the operating point (d{state}/dt at x = x_eq = \
                 {:?}, u = u_eq = {:?}; enclosure {}), but the operating point must be an \
                 equilibrium, f(x_eq) + G(x_eq) u_eq = 0, or every CLF claim about it is void",
                op.x_eq,
                op.u_eq,
                fmt_interval(enc)
            ),
        };
        return Err(rd.err(*at, field, message));
    }

    // 3. finite at every sample point
    for (root, field, at) in &exprs {
        for x in &samples {
            let v = g.eval(&[*root], x)[0];
            if !v.is_finite() {
                return Err(rd.err(
                    *at,
                    field,
                    format!(
                        "evaluates to {v} at x = {} in X: f and g must be finite on X",
                        fmt_point(&spec.states, x)
                    ),
                ));
            }
        }
        let enc = g.eval_interval(&[*root], &xbox)[0];
        let reported = g
            .reachable(&[*root])
            .iter()
            .any(|s| unsafe_nodes.contains(s));
        if !enc.is_bounded()
            && !reported
            && !proved_by_bisection(g, *root, Interval::is_bounded, &xbox)
        {
            warnings.push(warn(
                *at,
                field,
                format!(
                    "interval arithmetic gives the unbounded enclosure {} over X, not narrowed by \
                     {BISECTION_BUDGET} bisection steps (an overflow of exp?)",
                    fmt_interval(enc)
                ),
            ));
        }
    }

    // 4. inputs: a column identically 0 on X
    let zero_on_x = |id: Id| negligible(g.eval_interval(&[id], &xbox)[0]);
    for (i, col) in plant.g.iter().enumerate() {
        if col.iter().all(|&id| zero_on_x(id)) {
            return Err(rd.err(
                sites.g_cols[i],
                &format!("g[{i}]"),
                format!(
                    "input '{}' acts on nothing: every entry of its column g[{i}] is 0 on X, so the \
                     system is uncontrollable in '{}' (remove the input or write its column)",
                    spec.inputs[i], spec.inputs[i]
                ),
            ));
        }
    }

    // 5. states: frozen ones (error) and ones no input reaches (warning)
    for j in 0..n {
        if zero_on_x(plant.f[j]) && plant.g.iter().all(|col| zero_on_x(col[j])) {
            return Err(rd.err(
                sites.f[j],
                &format!("f[{j}]"),
                format!(
                    "state '{}' never changes: f[{j}] and every g[i][{j}] are 0 on X, so no input \
                     can bring it to 0 and the origin cannot be stabilised",
                    spec.states[j]
                ),
            ));
        }
    }
    // x_k influences x_j if x_k occurs in row j; inputs act on the rows where their column is not 0
    let occurs = |root: Id| -> BTreeSet<usize> {
        g.reachable(&[root])
            .into_iter()
            .filter_map(|id| g.node(id).op.var_index().map(|k| k as usize))
            .collect()
    };
    let row_vars: Vec<BTreeSet<usize>> = (0..n)
        .map(|j| {
            let mut s = occurs(plant.f[j]);
            for col in &plant.g {
                s.extend(occurs(col[j]));
            }
            s
        })
        .collect();
    let mut reached: Vec<bool> = (0..n)
        .map(|j| plant.g.iter().any(|col| !zero_on_x(col[j])))
        .collect();
    loop {
        let mut grew = false;
        for j in 0..n {
            if !reached[j] && row_vars[j].iter().any(|&k| reached[k]) {
                reached[j] = true;
                grew = true;
            }
        }
        if !grew {
            break;
        }
    }
    let appears_nowhere: Vec<bool> = (0..n)
        .map(|k| row_vars.iter().all(|s| !s.contains(&k)))
        .collect();
    for j in 0..n {
        if reached[j] {
            continue;
        }
        let nowhere = if appears_nowhere[j] {
            " It also appears in no expression of f or g."
        } else {
            ""
        };
        warnings.push(warn(
            sites.states[j],
            &format!("states[{j}]"),
            format!(
                "no input can influence state '{}', directly or through other states: the origin \
                 is stabilisable only if that part of the plant is stable by itself.{nowhere}",
                spec.states[j]
            ),
        ));
    }

    Ok(warnings)
}

/// ū against U (needs no plant).
fn check_input_bound(
    spec: &SystemSpec,
    sites: &Sites,
    rd: &Reader<'_>,
) -> Result<Vec<SpecWarning>, SpecError> {
    let mut warnings = Vec::new();
    let warn = |offset: usize, field: &str, message: String| warning(rd, offset, field, message);
    let (ubar_at, ubar_how) = match sites.u_bar {
        Some(at) => (at, ""),
        None => (sites.u_ub, " (the default, min |U bound|)"),
    };
    let far2: f64 = spec
        .u_lb
        .iter()
        .zip(&spec.u_ub)
        .map(|(l, u)| l.abs().max(u.abs()).powi(2))
        .sum();
    let far = far2.sqrt();
    if spec.u_bar > far {
        return Err(rd.err(
            ubar_at,
            "u_bar",
            format!(
                "ū = {}{ubar_how} is larger than every ‖u‖₂ with u in U (at most {far}): the \
                 certified bound would allow inputs the data never contains; make ū ≤ {far} or widen U",
                spec.u_bar
            ),
        ));
    }
    let inside = spec
        .u_lb
        .iter()
        .zip(&spec.u_ub)
        .all(|(&l, &u)| l <= -spec.u_bar && u >= spec.u_bar);
    if !inside {
        let fits = spec
            .u_lb
            .iter()
            .chain(&spec.u_ub)
            .map(|b| b.abs())
            .fold(f64::INFINITY, f64::min);
        let fits = if spec
            .u_lb
            .iter()
            .zip(&spec.u_ub)
            .all(|(&l, &u)| l <= 0.0 && u >= 0.0)
        {
            format!("ū ≤ {fits}")
        } else {
            "U containing 0".to_string()
        };
        warnings.push(warn(
            ubar_at,
            "u_bar",
            format!(
                "some inputs with ‖u‖₂ ≤ ū = {}{ubar_how} lie outside U = {}: the lifted model was \
                 not fitted there (the ball fits for {fits})",
                spec.u_bar,
                fmt_box(&spec.u_lb, &spec.u_ub)
            ),
        ));
    }
    Ok(warnings)
}

fn fmt_box(lb: &[f64], ub: &[f64]) -> String {
    let parts: Vec<String> = lb
        .iter()
        .zip(ub)
        .map(|(l, u)| format!("[{l}, {u}]"))
        .collect();
    parts.join(" × ")
}

/// Why `p` is provably undefined somewhere in X, if it is (see the module
/// docs). Called only when every partial operation inside the child was
/// proved safe on X, so the child is continuous on X and a sign change
/// between two points means a zero on the segment joining them.
fn refuted(
    g: &Graph,
    p: Partial,
    text: &str,
    over_x: Interval,
    samples: &[Vec<f64>],
    states: &[String],
) -> Option<String> {
    let d = p.child();
    match p {
        Partial::Denominator(_) => {
            if negligible(over_x) {
                return Some(format!(
                    "division by zero: the denominator `{text}` is 0 everywhere on X (enclosure {})",
                    fmt_interval(over_x)
                ));
            }
            let (mut pos, mut neg): (Option<&Vec<f64>>, Option<&Vec<f64>>) = (None, None);
            for x in samples {
                if g.eval(&[d], x)[0] == 0.0 {
                    return Some(format!(
                        "division by zero: the denominator `{text}` is 0 at x = {} in X",
                        fmt_point(states, x)
                    ));
                }
                let e = g.eval_interval(&[d], &point_box(x))[0];
                if e.lo > 0.0 {
                    pos.get_or_insert(x);
                } else if e.hi < 0.0 {
                    neg.get_or_insert(x);
                }
            }
            match (pos, neg) {
                (Some(a), Some(b)) => Some(format!(
                    "division by zero: the denominator `{text}` is continuous on X and positive at \
                     x = {} but negative at x = {}, so it is 0 between them (X is convex)",
                    fmt_point(states, a),
                    fmt_point(states, b)
                )),
                _ => None,
            }
        }
        Partial::SqrtArg(_) => {
            if over_x.hi < 0.0 {
                return Some(format!(
                    "sqrt of a negative number: its argument `{text}` is negative everywhere on X \
                     (enclosure {})",
                    fmt_interval(over_x)
                ));
            }
            for x in samples {
                let e = g.eval_interval(&[d], &point_box(x))[0];
                if e.hi < 0.0 {
                    return Some(format!(
                        "sqrt of a negative number: its argument `{text}` is {} at x = {} in X",
                        g.eval(&[d], x)[0],
                        fmt_point(states, x)
                    ));
                }
            }
            None
        }
        Partial::LogArg(_) => {
            if over_x.hi <= 0.0 {
                return Some(format!(
                    "log of a number ≤ 0 (log, or a non-integer power of a base ≤ 0): its \
                     argument `{text}` is ≤ 0 everywhere on X (enclosure {})",
                    fmt_interval(over_x)
                ));
            }
            for x in samples {
                let e = g.eval_interval(&[d], &point_box(x))[0];
                if e.hi <= 0.0 {
                    return Some(format!(
                        "log of a number ≤ 0 (log, or a non-integer power of a base ≤ 0): its \
                         argument `{text}` is {} at x = {} in X",
                        g.eval(&[d], x)[0],
                        fmt_point(states, x)
                    ));
                }
            }
            None
        }
    }
}
