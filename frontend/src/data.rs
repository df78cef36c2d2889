//! Data sets: trajectories of the plant under random inputs.
//!
//! # CSV format (docs/method.md "Files")
//!
//! ```text
//! traj,x1,x2,u1
//! 0,0.5,-0.25,1.125
//! 0,0.50061,-0.2432,-0.75
//! 0,0.50118,-0.2395,0
//! 1,...
//! ```
//!
//! A header `traj,x1,…,xn,u1,…,um`, then one row per sample `k` of a
//! trajectory: its id, the state `x_k` and the input `u_k` applied from
//! `x_k` to `x_{k+1}`. The rows of one trajectory are contiguous; the input
//! on a trajectory's LAST row is unused (no successor state): the writer puts
//! zeros there and the reader ignores it. Trajectory ids are any non-empty
//! text (the writer uses 0, 1, …). Numbers are written with Rust's shortest
//! round-trip formatting, so write → read is bit-exact. The reader rejects:
//! a wrong header or column count, a value that is not a finite number
//! (naming the row, counted 1-based with the header as row 1, and the
//! column), a trajectory id that reappears after another trajectory, and a
//! trajectory with fewer than 2 rows. Empty lines are skipped.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::Path;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::sim::Plant;
use crate::spec::{SpecError, SystemSpec};

/// One trajectory: `states[k+1] = h(states[k], inputs[k])`.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    /// States `x_0..x_H` (H+1 rows of n values).
    pub states: Vec<Vec<f64>>,
    /// Inputs `u_0..u_{H-1}` (H rows of m values).
    pub inputs: Vec<Vec<f64>>,
}

/// Many trajectories; pairs `(x_k, u_k, x_{k+1})` are formed only inside one trajectory.
#[derive(Clone, Debug, PartialEq)]
pub struct Dataset {
    /// State dimension n.
    pub n: usize,
    /// Input dimension m.
    pub m: usize,
    /// The trajectories.
    pub trajectories: Vec<Trajectory>,
}

/// Errors reading or writing data sets; each names the file and, for CSV
/// content, the row (1-based, header = row 1) and the column.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// Reading or writing a file failed (the error names it).
    #[error(transparent)]
    File(#[from] koopcert_io::IoError),
    /// A bad cell or row in a CSV file.
    #[error("{path}: row {row}, column {column} (`{column_name}`): {message}")]
    Csv {
        /// The file.
        path: String,
        /// 1-based row, the header being row 1.
        row: usize,
        /// 1-based column.
        column: usize,
        /// The column's header name.
        column_name: String,
        /// What is wrong.
        message: String,
    },
    /// A file-level or shape problem (bad header length, no rows, short trajectory, bad dataset shape).
    #[error("{path}: {message}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        message: String,
    },
}

/// The CSV header `traj,x1,…,xn,u1,…,um` as a list of names.
pub fn csv_header(n: usize, m: usize) -> Vec<String> {
    let mut h = vec!["traj".to_string()];
    h.extend((1..=n).map(|i| format!("x{i}")));
    h.extend((1..=m).map(|i| format!("u{i}")));
    h
}

/// A generated trajectory ends where a state leaves this many times X's
/// extent: its box radius ([`crate::evidence::box_radius`], `max_i |x_i| /
/// max(|x_lb,i|, |x_ub,i|)`) exceeds `ESCAPE_FACTOR`.
pub const ESCAPE_FACTOR: f64 = 10.0;

/// Generate `trajectories` trajectories of `horizon` steps: `x0 ~ U(X)`,
/// `u_k ~ U(U)` i.i.d. per component, stepped by RK4 with the spec's T.
/// Draw order (for reproducibility): per trajectory, the n components of x0,
/// then for each step the m input components; ChaCha8 seeded with `seed`.
///
/// A trajectory is cut before the first state that is non-finite or lies
/// beyond [`ESCAPE_FACTOR`] times X's extent along some axis (and dropped
/// if fewer than 2 states remain), so the set can always be written and a
/// singularity of the plant outside X (a levitated ball reaching its
/// magnet) does not feed the fit values of 10⁴ and more. The lifted model is
/// claimed on X only; with the built-in systems and their boxes neither cut
/// happens.
///
/// A data-only spec has no plant to generate data from: [`SpecError::NoPlant`].
pub fn generate(
    spec: &SystemSpec,
    trajectories: usize,
    horizon: usize,
    seed: u64,
) -> Result<Dataset, SpecError> {
    let plant = Plant::new(spec.require_plant("generating data")?);
    let (n, m) = (spec.n(), spec.m());
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut scratch = plant.scratch();
    let mut out = Vec::with_capacity(trajectories);
    for _ in 0..trajectories {
        let x0: Vec<f64> = (0..n)
            .map(|i| uniform(&mut rng, spec.x_lb[i], spec.x_ub[i]))
            .collect();
        let inputs: Vec<Vec<f64>> = (0..horizon)
            .map(|_| {
                (0..m)
                    .map(|i| uniform(&mut rng, spec.u_lb[i], spec.u_ub[i]))
                    .collect()
            })
            .collect();
        let mut states = Vec::with_capacity(horizon + 1);
        states.push(x0);
        for u in &inputs {
            let mut next = vec![0.0; n];
            plant.step_into(
                states.last().expect("non-empty"),
                u,
                spec.t,
                &mut scratch,
                &mut next,
            );
            // (box_radius's max skips a NaN, so it is tested on its own)
            let escaped = next.iter().any(|v| v.is_nan())
                || crate::evidence::box_radius(&next, &spec.x_lb, &spec.x_ub) > ESCAPE_FACTOR;
            if escaped {
                break;
            }
            states.push(next);
        }
        if states.len() < 2 {
            continue;
        }
        let used = states.len() - 1;
        out.push(Trajectory {
            states,
            inputs: inputs[..used].to_vec(),
        });
    }
    Ok(Dataset {
        n,
        m,
        trajectories: out,
    })
}

/// `steps` inputs drawn i.i.d. uniformly from the box `[u_lb, u_ub]`
/// (ChaCha8 seeded with `seed`, components in order); for open-loop
/// simulation with random excitation.
pub fn random_inputs(u_lb: &[f64], u_ub: &[f64], steps: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..steps)
        .map(|_| {
            u_lb.iter()
                .zip(u_ub)
                .map(|(&lb, &ub)| uniform(&mut rng, lb, ub))
                .collect()
        })
        .collect()
}

fn uniform(rng: &mut ChaCha8Rng, lb: f64, ub: f64) -> f64 {
    let t: f64 = rng.random();
    lb + (ub - lb) * t
}

impl Dataset {
    /// Number of pairs `(x_k, u_k, x_{k+1})` over all trajectories.
    pub fn num_pairs(&self) -> usize {
        self.trajectories
            .iter()
            .map(|t| t.states.len().saturating_sub(1))
            .sum()
    }

    /// Per-state minimum and maximum over every state of every trajectory
    /// (`None` without states).
    pub fn state_range(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        let mut states = self.trajectories.iter().flat_map(|t| &t.states);
        let first = states.next()?;
        let (mut lo, mut hi) = (first.clone(), first.clone());
        for x in states {
            for (i, &v) in x.iter().enumerate().take(lo.len()) {
                lo[i] = lo[i].min(v);
                hi[i] = hi[i].max(v);
            }
        }
        Some((lo, hi))
    }

    /// All pairs `(x_k, u_k, x_{k+1})`, trajectory by trajectory.
    pub fn pairs(&self) -> impl Iterator<Item = (&[f64], &[f64], &[f64])> + '_ {
        self.trajectories.iter().flat_map(|t| {
            t.inputs.iter().enumerate().map(move |(k, u)| {
                (
                    t.states[k].as_slice(),
                    u.as_slice(),
                    t.states[k + 1].as_slice(),
                )
            })
        })
    }

    /// Check shapes and finiteness (what [`Dataset::write_csv`] requires).
    pub fn validate(&self) -> Result<(), String> {
        for (j, t) in self.trajectories.iter().enumerate() {
            if t.states.len() < 2 {
                return Err(format!(
                    "trajectory {j} has {} states, need at least 2",
                    t.states.len()
                ));
            }
            if t.inputs.len() + 1 != t.states.len() {
                return Err(format!(
                    "trajectory {j} has {} states and {} inputs, expected one input fewer than states",
                    t.states.len(),
                    t.inputs.len()
                ));
            }
            for (k, x) in t.states.iter().enumerate() {
                if x.len() != self.n {
                    return Err(format!(
                        "trajectory {j}, state {k}: {} values, expected n = {}",
                        x.len(),
                        self.n
                    ));
                }
                if let Some(v) = x.iter().find(|v| !v.is_finite()) {
                    return Err(format!(
                        "trajectory {j}, state {k}: value {v} is not finite"
                    ));
                }
            }
            for (k, u) in t.inputs.iter().enumerate() {
                if u.len() != self.m {
                    return Err(format!(
                        "trajectory {j}, input {k}: {} values, expected m = {}",
                        u.len(),
                        self.m
                    ));
                }
                if let Some(v) = u.iter().find(|v| !v.is_finite()) {
                    return Err(format!(
                        "trajectory {j}, input {k}: value {v} is not finite"
                    ));
                }
            }
        }
        Ok(())
    }

    /// The CSV text (see the module docs for the format).
    pub fn to_csv_string(&self) -> String {
        let mut s = csv_header(self.n, self.m).join(",");
        s.push('\n');
        let zeros = vec![0.0; self.m];
        for (j, t) in self.trajectories.iter().enumerate() {
            for (k, x) in t.states.iter().enumerate() {
                let _ = write!(s, "{j}");
                let u = t.inputs.get(k).unwrap_or(&zeros);
                for v in x.iter().chain(u) {
                    let _ = write!(s, ",{v:?}");
                }
                s.push('\n');
            }
        }
        s
    }

    /// Write the CSV file atomically (temp file + rename). Refuses a data
    /// set with wrong shapes or non-finite values.
    pub fn write_csv(&self, path: &Path) -> Result<(), DataError> {
        let p = path.display().to_string();
        self.validate().map_err(|message| DataError::Invalid {
            path: p.clone(),
            message,
        })?;
        Ok(koopcert_io::write_atomic(
            path,
            self.to_csv_string().as_bytes(),
        )?)
    }

    /// Read and validate a CSV file for a system with `n` states and `m` inputs.
    pub fn read_csv(path: &Path, n: usize, m: usize) -> Result<Dataset, DataError> {
        let p = path.display().to_string();
        let text = koopcert_io::read_to_string(path)?;
        Self::from_csv_str(&text, &p, n, m)
    }

    /// Parse CSV text; `origin` names the file in errors.
    pub fn from_csv_str(
        text: &str,
        origin: &str,
        n: usize,
        m: usize,
    ) -> Result<Dataset, DataError> {
        let header = csv_header(n, m);
        let cols = header.len();
        let invalid = |message: String| DataError::Invalid {
            path: origin.to_string(),
            message,
        };
        let cell_err = |row: usize, column: usize, message: String| DataError::Csv {
            path: origin.to_string(),
            row,
            column,
            column_name: header.get(column - 1).cloned().unwrap_or_default(),
            message,
        };
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim_end_matches('\r')));
        let head = loop {
            match lines.next() {
                Some((_, l)) if l.trim().is_empty() => continue,
                Some((row, l)) => break (row, l),
                None => return Err(invalid("empty file: expected a header line".into())),
            }
        };
        let got: Vec<&str> = head.1.split(',').map(str::trim).collect();
        if got.len() != cols {
            return Err(invalid(format!(
                "row {}: header has {} columns, expected {cols} (`{}` for n = {n} states and m = {m} inputs)",
                head.0,
                got.len(),
                header.join(",")
            )));
        }
        for (c, (g, want)) in got.iter().zip(&header).enumerate() {
            if g != want {
                return Err(cell_err(
                    head.0,
                    c + 1,
                    format!("header is `{g}`, expected `{want}`"),
                ));
            }
        }

        struct Open {
            id: String,
            first_row: usize,
            states: Vec<Vec<f64>>,
            inputs: Vec<Vec<f64>>,
        }
        let mut done: Vec<Trajectory> = Vec::new();
        let mut seen: HashMap<String, usize> = HashMap::new(); // finished id -> its first row
        let mut cur: Option<Open> = None;
        let finish = |o: Open, done: &mut Vec<Trajectory>| -> Result<(), DataError> {
            if o.states.len() < 2 {
                return Err(invalid(format!(
                    "row {}: trajectory '{}' has only {} row(s); a trajectory needs at least 2 rows",
                    o.first_row,
                    o.id,
                    o.states.len()
                )));
            }
            let mut inputs = o.inputs;
            inputs.pop(); // the last row's input is unused
            done.push(Trajectory {
                states: o.states,
                inputs,
            });
            Ok(())
        };
        for (row, line) in lines {
            if line.trim().is_empty() {
                continue;
            }
            let cells: Vec<&str> = line.split(',').map(str::trim).collect();
            if cells.len() != cols {
                return Err(invalid(format!(
                    "row {row}: {} columns, expected {cols}",
                    cells.len()
                )));
            }
            let id = cells[0];
            if id.is_empty() {
                return Err(cell_err(row, 1, "empty trajectory id".into()));
            }
            let mut vals = Vec::with_capacity(n + m);
            for (c, cell) in cells[1..].iter().enumerate() {
                let v: f64 = cell.parse().map_err(|_| {
                    cell_err(row, c + 2, format!("cannot read '{cell}' as a number"))
                })?;
                if !v.is_finite() {
                    return Err(cell_err(row, c + 2, format!("value {v} is not finite")));
                }
                vals.push(v);
            }
            let u = vals.split_off(n);
            let same = cur.as_ref().is_some_and(|o| o.id == id);
            if !same {
                if let Some(&first) = seen.get(id) {
                    return Err(cell_err(
                        row,
                        1,
                        format!(
                            "trajectory '{id}' (first seen at row {first}) reappears after another trajectory; the rows of one trajectory must be contiguous"
                        ),
                    ));
                }
                if let Some(o) = cur.take() {
                    seen.insert(o.id.clone(), o.first_row);
                    finish(o, &mut done)?;
                }
                cur = Some(Open {
                    id: id.to_string(),
                    first_row: row,
                    states: Vec::new(),
                    inputs: Vec::new(),
                });
            }
            let o = cur.as_mut().expect("just set");
            o.states.push(vals);
            o.inputs.push(u);
        }
        match cur {
            Some(o) => finish(o, &mut done)?,
            None => return Err(invalid("no data rows after the header".into())),
        }
        Ok(Dataset {
            n,
            m,
            trajectories: done,
        })
    }

    /// Split by trajectory into `(train, held_out)`: `round(fraction × count)`
    /// trajectories (clamped to the count) are held out, chosen by a seeded
    /// ChaCha8 shuffle; both parts keep the original order.
    pub fn split(&self, held_out_fraction: f64, seed: u64) -> (Dataset, Dataset) {
        let count = self.trajectories.len();
        let k = ((held_out_fraction.clamp(0.0, 1.0) * count as f64).round() as usize).min(count);
        let mut idx: Vec<usize> = (0..count).collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        for i in (1..count).rev() {
            let j = rng.random_range(0..=i);
            idx.swap(i, j);
        }
        let mut held = vec![false; count];
        for &i in &idx[..k] {
            held[i] = true;
        }
        let part = |want: bool| Dataset {
            n: self.n,
            m: self.m,
            trajectories: self
                .trajectories
                .iter()
                .zip(&held)
                .filter(|(_, &h)| h == want)
                .map(|(t, _)| t.clone())
                .collect(),
        };
        (part(false), part(true))
    }
}
