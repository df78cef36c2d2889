//! The trained model in memory: the system it was trained for, the networks
//! (encoder Φ, decoder, CLF V), the lifted model, and the training record
//! (seed, metrics, history). Plain Rust data; the network builders
//! ([`crate::controller`], [`crate::artifact`], [`crate::plant`]) and the
//! verifier, emitter and frontend take a [`Model`].
//!
//! The file format (`model.json`, its format tag, serde, and the check that
//! the summary agrees with the spec text it records) is `koopcert-io`'s
//! (`koopcert_io::model`); this crate knows no file format.

use std::collections::BTreeMap;

use crate::names::{check_state_input_names, check_system_name};
use crate::nn::{mismatch, Clf, Encoder, LiftedModel, Mlp, ShapeError};

/// What the model needs to know of the system (the verifier and emitter
/// read this, not the spec parser).
#[derive(Clone, Debug, PartialEq)]
pub struct SystemSummary {
    /// System name.
    pub name: String,
    /// State names (n).
    pub states: Vec<String>,
    /// Input names (m).
    pub inputs: Vec<String>,
    /// Sample time T.
    pub t: f64,
    /// State box lower corner.
    pub x_lb: Vec<f64>,
    /// State box upper corner.
    pub x_ub: Vec<f64>,
    /// Certified input bound ū (‖u‖₂ ≤ ū).
    pub u_bar: f64,
    /// Radius of the excluded ball around the origin.
    pub r: f64,
    /// The spec file's full text (so the true plant can be rebuilt).
    pub spec_toml: String,
}

impl SystemSummary {
    /// Check the system name (a slug) and the state and input names
    /// (distinct identifiers) with the spec parser's rules ([`crate::names`]).
    pub fn validate_names(&self) -> Result<(), ShapeError> {
        check_system_name(&self.name).map_err(|rule| ShapeError::Name {
            field: "system.name".into(),
            rule,
        })?;
        check_state_input_names(&self.states, &self.inputs).map_err(|(field, rule)| {
            ShapeError::Name {
                field: format!("system.{field}"),
                rule,
            }
        })
    }
}

/// One epoch of training history.
#[derive(Clone, Debug, PartialEq)]
pub struct EpochRecord {
    /// Epoch number (global, across CEGIS rounds).
    pub epoch: usize,
    /// Loss terms by name (`total`, `recons`, `dyn`, `lyap`, `roa`, `edmd_residual`).
    pub losses: BTreeMap<String, f64>,
}

/// A trained model (what `model.json` holds, without the file's format tag).
#[derive(Clone, Debug, PartialEq)]
pub struct Model {
    /// The system.
    pub system: SystemSummary,
    /// Encoder Φ.
    pub encoder: Encoder,
    /// Decoder Φ⁻¹ (N → n).
    pub decoder: Mlp,
    /// The CLF V.
    pub clf: Clf,
    /// The lifted model.
    pub lifted: LiftedModel,
    /// Seed used for training.
    pub seed: u64,
    /// Named quality metrics (prediction NRMSE, sampled CLF violation rate, EDMD rank...).
    pub metrics: BTreeMap<String, f64>,
    /// Training history.
    pub history: Vec<EpochRecord>,
}

impl Model {
    /// Validate the names ([`SystemSummary::validate_names`]) and every
    /// shape against n, m and N: what the builders rely on. An error names
    /// the field (`system.x_lb/x_ub`, `lifted.k_d`, ...). The file-level
    /// checks (the format tag, and the summary's agreement with the spec it
    /// records) are `koopcert_io::model::validate`'s, which calls this last.
    pub fn validate(&self) -> Result<(), ShapeError> {
        let n = self.system.states.len();
        let m = self.system.inputs.len();
        self.system.validate_names()?;
        if self.system.x_lb.len() != n || self.system.x_ub.len() != n {
            return Err(mismatch(
                "system.x_lb/x_ub",
                format!("expected {n} entries"),
            ));
        }
        for (i, (lo, hi)) in self.system.x_lb.iter().zip(&self.system.x_ub).enumerate() {
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(mismatch(
                    "system.x_lb/x_ub",
                    format!("entry {i}: lower {lo} must be finite and below upper {hi}"),
                ));
            }
        }
        if !(self.system.t > 0.0 && self.system.t.is_finite()) {
            return Err(mismatch(
                "system.t",
                format!("{} must be positive", self.system.t),
            ));
        }
        if !(self.system.u_bar >= 0.0 && self.system.u_bar.is_finite()) {
            return Err(mismatch(
                "system.u_bar",
                format!("{} must be finite and >= 0", self.system.u_bar),
            ));
        }
        if !(self.system.r >= 0.0 && self.system.r.is_finite()) {
            return Err(mismatch(
                "system.r",
                format!("{} must be finite and >= 0", self.system.r),
            ));
        }
        if !(self.lifted.t > 0.0 && self.lifted.t.is_finite()) {
            return Err(mismatch(
                "lifted.t",
                format!("{} must be positive", self.lifted.t),
            ));
        }
        let nz = self.encoder.lifted_dim();
        self.encoder.net.validate("encoder.net", n, nz)?;
        if self.encoder.input_scale.len() != n
            || self
                .encoder
                .input_scale
                .iter()
                .any(|s| s.is_nan() || *s <= 0.0)
        {
            return Err(mismatch(
                "encoder.input_scale",
                format!("expected {n} positive entries"),
            ));
        }
        self.decoder.validate("decoder", nz, n)?;
        match &self.clf {
            Clf::Quadratic {
                gamma,
                n_w,
                net,
                origin,
            } => {
                if gamma.is_nan() || *gamma <= 0.0 {
                    return Err(mismatch("clf.gamma", "must be > 0".into()));
                }
                net.validate("clf.net", nz, n_w * nz)?;
                if let Some(o) = origin {
                    if o.m
                        .iter()
                        .any(|r| r.len() != nz || r.iter().any(|v| !v.is_finite()))
                    {
                        return Err(mismatch(
                            "clf.origin.m",
                            format!("expected finite rows of length {nz}"),
                        ));
                    }
                }
            }
            Clf::Mlp { net } => net.validate("clf.net", nz, 1)?,
        }
        let square = |what: &str, mat: &Vec<Vec<f64>>| -> Result<(), ShapeError> {
            if mat.len() != nz
                || mat
                    .iter()
                    .any(|r| r.len() != nz || r.iter().any(|v| !v.is_finite()))
            {
                return Err(mismatch(
                    what,
                    format!("expected a finite {nz}×{nz} matrix"),
                ));
            }
            Ok(())
        };
        square("lifted.k_d", &self.lifted.k_d)?;
        if self.lifted.b.len() != m {
            return Err(mismatch(
                "lifted.b",
                format!("{} matrices, expected {m}", self.lifted.b.len()),
            ));
        }
        for (i, bi) in self.lifted.b.iter().enumerate() {
            square(&format!("lifted.b[{i}]"), bi)?;
        }
        if self.lifted.is_input_affine() {
            if self.lifted.c.len() != m {
                return Err(mismatch(
                    "lifted.c",
                    format!("{} vectors, expected {m}", self.lifted.c.len()),
                ));
            }
            for (i, ci) in self.lifted.c.iter().enumerate() {
                if ci.len() != nz || ci.iter().any(|v| !v.is_finite()) {
                    return Err(mismatch(
                        &format!("lifted.c[{i}]"),
                        format!("expected {nz} finite entries"),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// Where a state lies in X, for the reports of counterexamples (the run's
/// rounds, the diagnosis): within 2r of the origin, within [`BOUNDARY_BAND`]
/// of X's width from a face, or elsewhere.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Place {
    /// Within 2r of the origin.
    NearBall,
    /// Within [`BOUNDARY_BAND`] of the width of X from a face.
    NearBoundary,
    /// Elsewhere.
    Interior,
}

/// Fraction of the width of X, per coordinate, counted as "near the boundary".
pub const BOUNDARY_BAND: f64 = 0.05;

/// The [`Place`] of `x` in `X = [lb, ub]` with the excluded ball of radius `r`.
pub fn place(x: &[f64], lb: &[f64], ub: &[f64], r: f64) -> Place {
    let norm = x.iter().map(|v| v * v).sum::<f64>().sqrt();
    if norm <= 2.0 * r {
        return Place::NearBall;
    }
    let near = x.iter().zip(lb.iter().zip(ub)).any(|(&v, (&l, &u))| {
        (v - l) <= BOUNDARY_BAND * (u - l) || (u - v) <= BOUNDARY_BAND * (u - l)
    });
    if near {
        Place::NearBoundary
    } else {
        Place::Interior
    }
}

/// How many of `points` lie near the ball, near ∂X and inside ([`place`]).
pub fn places<'a>(
    points: impl IntoIterator<Item = &'a [f64]>,
    lb: &[f64],
    ub: &[f64],
    r: f64,
) -> [usize; 3] {
    let mut out = [0; 3];
    for x in points {
        out[match place(x, lb, ub, r) {
            Place::NearBall => 0,
            Place::NearBoundary => 1,
            Place::Interior => 2,
        }] += 1;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// 2r around the origin first, then 5 % of X's width from any face, else inside.
    #[test]
    fn places_of_points_in_x() {
        let (lb, ub, r) = ([-1.0, -2.0], [1.0, 2.0], 0.1);
        assert_eq!(place(&[0.19, 0.0], &lb, &ub, r), Place::NearBall);
        assert_eq!(place(&[0.21, 0.0], &lb, &ub, r), Place::Interior);
        // 5 % of the widths: 0.1 in x, 0.2 in y
        assert_eq!(place(&[0.91, 0.0], &lb, &ub, r), Place::NearBoundary);
        assert_eq!(place(&[0.0, -1.81], &lb, &ub, r), Place::NearBoundary);
        assert_eq!(place(&[0.0, -1.7], &lb, &ub, r), Place::Interior);
        let pts = [
            vec![0.0, 0.1],
            vec![1.0, 0.0],
            vec![0.5, 0.5],
            vec![0.5, -0.5],
        ];
        assert_eq!(
            places(pts.iter().map(|p| p.as_slice()), &lb, &ub, r),
            [1, 1, 2]
        );
    }
}
