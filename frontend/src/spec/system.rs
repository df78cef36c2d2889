//! The plant part of a spec: parameters, f and g, the data key, the sample
//! time and the boxes X and U with ū, r and the closed-loop horizon.

use std::collections::{BTreeMap, BTreeSet};
use std::ops::Range;
use std::path::PathBuf;

use symbolic::plant::{OperatingPoint, PlantIr};
use symbolic::{Graph, Id};
use toml::de::{DeTable, DeValue};

use super::checks;
use super::reader::{line_col, Reader, Val};
use super::{DataKey, SpecError};

/// `[params]`: numbers or expressions over other parameters, evaluated in
/// f64 in dependency order.
pub(super) fn read_params(
    rd: &Reader<'_>,
    root: &DeTable<'_>,
    states: &[String],
    inputs: &[String],
) -> Result<BTreeMap<String, f64>, SpecError> {
    let mut params: BTreeMap<String, f64> = BTreeMap::new();
    if let Some(pv) = Reader::get(root, "params") {
        let DeValue::Table(pt) = pv.get_ref() else {
            return Err(rd.err(
                pv.span().start,
                "params",
                format!("expected a table, found {}", pv.get_ref().type_str()),
            ));
        };
        let entries: Vec<(String, &Val<'_>, usize)> = pt
            .iter()
            .map(|(k, v)| (k.get_ref().to_string(), v, k.span().start))
            .collect();
        for (k, v, at) in &entries {
            let field = format!("params.{k}");
            misplaced_top_key(rd, (k, v, *at), "params")?;
            rd.identifier(k, *at, &field)?;
            if states.contains(k) || inputs.contains(k) {
                return Err(rd.err(*at, &field, format!("'{k}' is also a state or input name")));
            }
        }
        let all: BTreeSet<String> = entries.iter().map(|(k, _, _)| k.clone()).collect();
        let mut pending: Vec<&(String, &Val<'_>, usize)> = entries.iter().collect();
        while !pending.is_empty() {
            let mut progress = false;
            let mut still = Vec::new();
            for entry in pending {
                let (k, v, _) = entry;
                let field = format!("params.{k}");
                let mut waiting = false;
                let mut g = Graph::new();
                let id = rd.expression(v, &field, &mut g, |g, name| {
                    if let Some(x) = params.get(name) {
                        Ok(Some(g.constant(*x)))
                    } else if all.contains(name) {
                        waiting = true;
                        Ok(Some(g.constant(0.0)))
                    } else if states.iter().any(|s| s == name) || inputs.iter().any(|s| s == name) {
                        Err(format!("parameters may only use other parameters, not the state or input '{name}'"))
                    } else {
                        Ok(None)
                    }
                })?;
                if waiting {
                    still.push(entry);
                } else {
                    let x = g.eval(&[id], &[])[0];
                    if !x.is_finite() {
                        return Err(rd.err(
                            v.span().start,
                            &field,
                            format!("evaluates to {x}, not a finite number"),
                        ));
                    }
                    params.insert(k.clone(), x);
                    progress = true;
                }
            }
            if !progress {
                let (k, v, _) = still[0];
                return Err(rd.err(
                    v.span().start,
                    &format!("params.{k}"),
                    "circular definition (the parameters refer to each other)",
                ));
            }
            pending = still;
        }
    }
    Ok(params)
}

/// `x_eq` and `u_eq` (f, g, X and U are in the plant's own coordinates, and
/// the tool works in the deviations from this point, the origin every
/// certificate is about): numbers or constant expressions over the parameters
/// (`"pi"`, `"sqrt(g * m / c)"`); either may be left out (zero). `None` when
/// both are absent, so a spec without them gives the same IR as before.
pub(super) fn read_operating_point(
    rd: &Reader<'_>,
    root: &DeTable<'_>,
    (n, m): (usize, usize),
    params: &BTreeMap<String, f64>,
    has_plant: bool,
) -> Result<Option<OperatingPoint>, SpecError> {
    let constants = |key: &str, len: usize, what: &str| -> Result<Option<Vec<f64>>, SpecError> {
        let Some(v) = Reader::get(root, key) else {
            return Ok(None);
        };
        if !has_plant {
            return Err(rd.err(
                v.span().start,
                key,
                "needs f and g: a data-only spec's data are taken as they are (write its CSV \
                 in the deviations from the operating point)",
            ));
        }
        Ok(Some(rd.constants(v, key, len, what, params)?))
    };
    let x_eq = constants("x_eq", n, "one per state")?;
    let u_eq = constants("u_eq", m, "one per input")?;
    if x_eq.is_none() && u_eq.is_none() {
        return Ok(None);
    }
    Ok(Some(OperatingPoint {
        x_eq: x_eq.unwrap_or_else(|| vec![0.0; n]),
        u_eq: u_eq.unwrap_or_else(|| vec![0.0; m]),
    }))
}

/// `f` and `g` as IR (both, or neither for a data-only system), and where
/// their entries stand in the text for the load-time checks.
pub(super) fn read_plant(
    rd: &Reader<'_>,
    root: &DeTable<'_>,
    states_v: &Val<'_>,
    states: &[String],
    inputs: &[String],
    params: &BTreeMap<String, f64>,
    op: Option<&OperatingPoint>,
) -> Result<(Option<PlantIr>, checks::Sites), SpecError> {
    let (n, m) = (states.len(), inputs.len());
    let mut graph = Graph::with_vars(states);
    let base = |g: &mut Graph, name: &str| -> Result<Option<Id>, String> {
        if let Some(i) = states.iter().position(|s| s == name) {
            let var = g.var(i as u32);
            // the plant's own state is x_eq + the tool's state (a deviation)
            Ok(Some(match op.map(|p| p.x_eq[i]) {
                Some(x) if x != 0.0 => {
                    let c = g.constant(x);
                    g.add(c, var)
                }
                _ => var,
            }))
        } else if let Some(x) = params.get(name) {
            Ok(Some(g.constant(*x)))
        } else if inputs.iter().any(|s| s == name) {
            Err(format!(
                "input '{name}' may not appear in f or g (the system is control-affine: put the coefficient of '{name}' in its column of g)"
            ))
        } else {
            Err(format!(
                "unknown symbol '{name}' (not a state, parameter or `[defs]` entry)"
            ))
        }
    };
    let defs = read_defs(rd, root, (states, inputs, params), &mut graph, &base)?;
    if !defs.is_empty() && Reader::get(root, "f").is_none() {
        let at = Reader::get(root, "defs").map_or(0, |v| v.span().start);
        return Err(rd.err(
            at,
            "defs",
            "named expressions of the dynamics need f and g (a data-only spec has none)",
        ));
    }
    let resolver = |g: &mut Graph, name: &str| -> Result<Option<Id>, String> {
        match defs.get(name) {
            Some(&id) => Ok(Some(id)),
            None => base(g, name),
        }
    };
    let mut sites = checks::Sites {
        states: rd
            .array(states_v, "states")?
            .iter()
            .map(|v| v.span().start)
            .collect(),
        ..checks::Sites::default()
    };
    // f and g: both (a plant) or neither (a data-only system)
    let plant = match (Reader::get(root, "f"), Reader::get(root, "g")) {
        (None, None) => None,
        (Some(fv), None) => {
            return Err(rd.err(
                fv.span().start,
                "g",
                "missing: f is given, so g is needed too (give both f and g, or neither for a \
                 data-only system whose data come from the `data` key or --data)",
            ))
        }
        (None, Some(gv)) => {
            return Err(rd.err(
                gv.span().start,
                "f",
                "missing: g is given, so f is needed too (give both f and g, or neither for a \
                 data-only system whose data come from the `data` key or --data)",
            ))
        }
        (Some(fv), Some(gv)) => {
            let mut f = Vec::with_capacity(n);
            for (i, e) in rd
                .array_len(fv, "f", n, "one per state")?
                .iter()
                .enumerate()
            {
                f.push(rd.expression(e, &format!("f[{i}]"), &mut graph, resolver)?);
                sites.f.push(rd.expression_start(e));
            }
            let mut g = Vec::with_capacity(m);
            for (i, col) in rd
                .array_len(gv, "g", m, "one column per input")?
                .iter()
                .enumerate()
            {
                let field = format!("g[{i}]");
                let mut c = Vec::with_capacity(n);
                let mut at = Vec::with_capacity(n);
                for (j, e) in rd
                    .array_len(col, &field, n, "one per state")?
                    .iter()
                    .enumerate()
                {
                    c.push(rd.expression(e, &format!("g[{i}][{j}]"), &mut graph, resolver)?);
                    at.push(rd.expression_start(e));
                }
                g.push(c);
                sites.g.push(at);
                sites.g_cols.push(col.span().start);
            }
            // the held input u_eq moves into the drift: f + G (u_eq + δu)
            if let Some(op) = op {
                for (j, col) in g.iter().enumerate() {
                    if op.u_eq[j] == 0.0 {
                        continue;
                    }
                    let u = graph.constant(op.u_eq[j]);
                    let zero = graph.constant(0.0);
                    for (fi, &gij) in f.iter_mut().zip(col) {
                        if gij == zero {
                            continue;
                        }
                        let term = graph.mul(gij, u);
                        *fi = graph.add(*fi, term);
                    }
                }
            }
            Some(PlantIr { graph, f, g })
        }
    };
    Ok((plant, sites))
}

/// A top-level key found inside the table `[table]`: TOML gives every key
/// after a table header to that table, so `x_eq = […]` written below
/// `[params]` is `params.x_eq`. Refused with that explanation rather than as
/// a malformed entry, when the value is an array or a table (which no entry
/// of these tables can be; a number or a string under a top-level name,
/// such as `g = 9.81`, is an entry like any other).
fn misplaced_top_key(
    rd: &Reader<'_>,
    (k, v, at): (&str, &Val<'_>, usize),
    table: &str,
) -> Result<(), SpecError> {
    let structured = matches!(v.get_ref(), DeValue::Array(_) | DeValue::Table(_));
    if structured && super::TOP_KEYS.contains(&k) {
        return Err(rd.err(
            at,
            &format!("{table}.{k}"),
            format!(
                "'{k}' is a top-level key, but it stands below the [{table}] header, so TOML puts it \
                 in that table: move [{table}] and its entries after the top-level keys"
            ),
        ));
    }
    Ok(())
}

/// How a name in an expression of f or g becomes a node (a state, a
/// parameter) or an error message.
type Resolve<'a> = dyn Fn(&mut Graph, &str) -> Result<Option<Id>, String> + 'a;

/// `[defs]`: named expressions over the states, the parameters and other
/// entries (in any order; circular definitions are an error), for the parts
/// of f and g a physicist names (a mass matrix entry, a denominator); built
/// once into the plant's graph, so f and g share them. Inputs may not appear
/// (the system is control-affine). Names follow the parameters' rules and may
/// not be a state, input or parameter name.
fn read_defs(
    rd: &Reader<'_>,
    root: &DeTable<'_>,
    (states, inputs, params): (&[String], &[String], &BTreeMap<String, f64>),
    graph: &mut Graph,
    base: &Resolve<'_>,
) -> Result<BTreeMap<String, Id>, SpecError> {
    let mut defs: BTreeMap<String, Id> = BTreeMap::new();
    let Some(dv) = Reader::get(root, "defs") else {
        return Ok(defs);
    };
    let DeValue::Table(dt) = dv.get_ref() else {
        return Err(rd.err(
            dv.span().start,
            "defs",
            format!(
                "expected a table of named expressions, found {}",
                dv.get_ref().type_str()
            ),
        ));
    };
    let entries: Vec<(String, &Val<'_>, usize)> = dt
        .iter()
        .map(|(k, v)| (k.get_ref().to_string(), v, k.span().start))
        .collect();
    for (k, v, at) in &entries {
        let field = format!("defs.{k}");
        misplaced_top_key(rd, (k, v, *at), "defs")?;
        rd.identifier(k, *at, &field)?;
        if params.contains_key(k) {
            return Err(rd.err(*at, &field, format!("'{k}' is also a parameter name")));
        }
        if states.contains(k) || inputs.contains(k) {
            return Err(rd.err(*at, &field, format!("'{k}' is also a state or input name")));
        }
    }
    let all: BTreeSet<String> = entries.iter().map(|(k, _, _)| k.clone()).collect();
    let mut pending: Vec<&(String, &Val<'_>, usize)> = entries.iter().collect();
    while !pending.is_empty() {
        let mut progress = false;
        let mut still = Vec::new();
        for entry in pending {
            let (k, v, _) = entry;
            let field = format!("defs.{k}");
            // built on a copy of the graph, kept only if it waited for no
            // entry not built yet (else its stand-in zeros are dropped)
            let mut waiting = false;
            let mut built = graph.clone();
            let id = rd.expression(v, &field, &mut built, |g, name| {
                if let Some(&id) = defs.get(name) {
                    Ok(Some(id))
                } else if all.contains(name) {
                    waiting = true;
                    Ok(Some(g.constant(0.0)))
                } else {
                    base(g, name)
                }
            })?;
            if waiting {
                still.push(entry);
                continue;
            }
            *graph = built;
            defs.insert(k.clone(), id);
            progress = true;
        }
        if !progress {
            let (k, v, _) = still[0];
            return Err(rd.err(
                v.span().start,
                &format!("defs.{k}"),
                "circular definition (the entries of [defs] refer to each other)",
            ));
        }
        pending = still;
    }
    Ok(defs)
}

/// The `data` key, kept as written (resolved against the spec's folder by
/// `from_file` / `load`).
pub(super) fn read_data_key(
    rd: &Reader<'_>,
    root: &DeTable<'_>,
) -> Result<Option<DataKey>, SpecError> {
    let data = match Reader::get(root, "data") {
        None => None,
        Some(v) => {
            let written = rd.string(v, "data")?;
            if written.trim().is_empty() {
                return Err(rd.err(
                    v.span().start,
                    "data",
                    "empty path: expected a CSV file name",
                ));
            }
            let (line, column) = line_col(rd.src, v.span().start);
            Some(DataKey {
                written: written.to_string(),
                path: PathBuf::from(written),
                line,
                column,
            })
        }
    };
    Ok(data)
}

/// The sample time, the boxes and the bounds of a spec.
pub(super) struct Bounds {
    pub(super) t: f64,
    pub(super) x_lb: Vec<f64>,
    pub(super) x_ub: Vec<f64>,
    pub(super) x_from_data: bool,
    pub(super) u_lb: Vec<f64>,
    pub(super) u_ub: Vec<f64>,
    pub(super) u_bar: f64,
    pub(super) r: f64,
    pub(super) r_defaulted: bool,
    pub(super) closed_loop_horizon: f64,
}

/// `T`, X (`x_lb`, `x_ub`; a data-only spec may leave it out), U, ū, r and
/// the closed-loop horizon; records where U and ū stand for the checks. X, U
/// and ū may be constant expressions over the params; X and U are given in
/// the plant's coordinates and returned in the deviations from `op`.
pub(super) fn read_bounds(
    rd: &Reader<'_>,
    root: &DeTable<'_>,
    root_span: &Range<usize>,
    (n, m): (usize, usize),
    has_plant: bool,
    sites: &mut checks::Sites,
    (params, op): (&BTreeMap<String, f64>, Option<&OperatingPoint>),
) -> Result<Bounds, SpecError> {
    let tv = rd.require(root, root_span, "T")?;
    let t = rd.number(tv, "T")?;
    if t <= 0.0 {
        return Err(rd.err(
            tv.span().start,
            "T",
            format!("sample time must be > 0, found {t}"),
        ));
    }
    let (lbv, ubv) = (Reader::get(root, "x_lb"), Reader::get(root, "x_ub"));
    let (x_lb, x_ub, x_from_data) = match (lbv, ubv) {
        // a data-only spec may leave X out: it is then the data's range
        (None, None) if !has_plant => (Vec::new(), Vec::new(), true),
        (None, None) => {
            return Err(rd.err(
                root_span.start,
                "x_lb",
                "missing (this field is required when f and g are given: the load-time \
                 checks work over X; only a data-only spec may leave X out and take it from \
                 its data)",
            ))
        }
        (Some(v), None) => {
            return Err(rd.err(
                v.span().start,
                "x_ub",
                "missing: x_lb is given, so x_ub is needed too (give both, or neither to \
                 take X from the data of a data-only spec)",
            ))
        }
        (None, Some(v)) => {
            return Err(rd.err(
                v.span().start,
                "x_lb",
                "missing: x_ub is given, so x_lb is needed too (give both, or neither to \
                 take X from the data of a data-only spec)",
            ))
        }
        (Some(lbv), Some(xubv)) => {
            sites.x_ub = Some(xubv.span().start);
            let mut x_lb = rd.constants(lbv, "x_lb", n, "one per state", params)?;
            let mut x_ub = rd.constants(xubv, "x_ub", n, "one per state", params)?;
            for i in 0..n {
                if x_lb[i] >= x_ub[i] {
                    return Err(rd.err(
                        xubv.span().start,
                        &format!("x_ub[{i}]"),
                        format!("the box X must satisfy x_lb < x_ub, found x_lb[{i}] = {} and x_ub[{i}] = {}", x_lb[i], x_ub[i]),
                    ));
                }
                let eq = op.map_or(0.0, |p| p.x_eq[i]);
                if x_lb[i] > eq || x_ub[i] < eq {
                    let what = if op.is_some() {
                        format!("the operating point x_eq[{i}] = {eq}")
                    } else {
                        "the origin".to_string()
                    };
                    return Err(rd.err(
                        xubv.span().start,
                        &format!("x_ub[{i}]"),
                        format!(
                            "the box X must contain {what}, found [{}, {}] for state {i}",
                            x_lb[i], x_ub[i]
                        ),
                    ));
                }
                // from here on X is in deviations from x_eq
                x_lb[i] -= eq;
                x_ub[i] -= eq;
            }
            (x_lb, x_ub, false)
        }
    };
    let mut u_lb = rd.constants(
        rd.require(root, root_span, "u_lb")?,
        "u_lb",
        m,
        "one per input",
        params,
    )?;
    let uubv = rd.require(root, root_span, "u_ub")?;
    let mut u_ub = rd.constants(uubv, "u_ub", m, "one per input", params)?;
    for i in 0..m {
        if u_lb[i] > u_ub[i] {
            return Err(rd.err(
                uubv.span().start,
                &format!("u_ub[{i}]"),
                format!(
                    "the box U must satisfy u_lb ≤ u_ub, found u_lb[{i}] = {} and u_ub[{i}] = {}",
                    u_lb[i], u_ub[i]
                ),
            ));
        }
        if let Some(p) = op {
            let eq = p.u_eq[i];
            if u_lb[i] > eq || u_ub[i] < eq {
                return Err(rd.err(
                    uubv.span().start,
                    &format!("u_ub[{i}]"),
                    format!(
                        "the box U must contain the operating point's input u_eq[{i}] = {eq}, \
                         found [{}, {}]",
                        u_lb[i], u_ub[i]
                    ),
                ));
            }
            // from here on U is in deviations from u_eq
            u_lb[i] -= eq;
            u_ub[i] -= eq;
        }
    }
    sites.u_ub = uubv.span().start;
    let u_bar = match Reader::get(root, "u_bar") {
        Some(v) => {
            sites.u_bar = Some(v.span().start);
            let x = rd.constant(v, "u_bar", params)?;
            if x <= 0.0 {
                return Err(rd.err(v.span().start, "u_bar", format!("must be > 0, found {x}")));
            }
            x
        }
        None => {
            let x = u_lb
                .iter()
                .chain(&u_ub)
                .map(|b| b.abs())
                .fold(f64::INFINITY, f64::min);
            if x <= 0.0 {
                return Err(rd.err(
                    uubv.span().start,
                    "u_bar",
                    if op.is_some() {
                        "cannot default to the least distance from u_eq to a face of U because \
                         u_eq lies on a face of U; set u_bar explicitly"
                    } else {
                        "cannot default to min |U bound| because a bound of U is 0; set u_bar explicitly"
                    },
                ));
            }
            x
        }
    };
    let r = match Reader::get(root, "r") {
        Some(v) => {
            sites.r = Some(v.span().start);
            let x = rd.number(v, "r")?;
            if x < 0.0 {
                return Err(rd.err(v.span().start, "r", format!("must be ≥ 0, found {x}")));
            }
            x
        }
        // a box taken from the data gets its default in `box_from_data`
        None => default_r(&x_lb, &x_ub),
    };
    let closed_loop_horizon = match Reader::get(root, "closed_loop_horizon") {
        Some(v) => {
            let x = rd.number(v, "closed_loop_horizon")?;
            if !(x > 0.0 && x.is_finite()) {
                return Err(rd.err(
                    v.span().start,
                    "closed_loop_horizon",
                    format!("must be a positive number of seconds, found {x}"),
                ));
            }
            x
        }
        // 4000 sample times (20 s at the built-ins' T = 0.005): T is the
        // time scale the user resolves the plant at, so a fast plant (a
        // maglev at T = 0.5 ms) is not simulated for 40,000 steps per start
        None => DEFAULT_HORIZON_STEPS * t,
    };
    Ok(Bounds {
        t,
        x_lb,
        x_ub,
        x_from_data,
        u_lb,
        u_ub,
        u_bar,
        r,
        r_defaulted: sites.r.is_none(),
        closed_loop_horizon,
    })
}

/// The report's closed-loop horizon when the spec does not give
/// `closed_loop_horizon`, in sample times T.
pub const DEFAULT_HORIZON_STEPS: f64 = 4000.0;

/// The default radius of the excluded ball: 0.1, or a tenth of X's smallest
/// half-width when that is less, so that a box in small units (a gap of
/// ±3 mm written in metres) is not swallowed by the ball; rounded down to one
/// significant digit (r = 0.0003, not 0.00030000000000000003). Empty boxes
/// (X still to come from the data) get 0.1.
pub(crate) fn default_r(x_lb: &[f64], x_ub: &[f64]) -> f64 {
    let tenth = x_lb
        .iter()
        .zip(x_ub)
        .map(|(l, u)| (u - l) / 20.0)
        .fold(0.1, f64::min);
    if tenth >= 0.1 {
        return 0.1;
    }
    // d·10^k ≤ tenth with d in 1..=9, read back from its decimal text; the
    // slack 1e-9 keeps 1.4 / 20 = 0.06999999999999999 at 0.07
    let slack = tenth * (1.0 + 1e-9);
    let k = slack.log10().floor() as i32;
    let d = (slack / 10f64.powi(k)).floor().clamp(1.0, 9.0);
    let r: f64 = format!("{d}e{k}").parse().expect("a decimal number");
    r.min(slack)
}
