//! The diagnosis section of the run report: the headline certificate's
//! re-checked counterexamples and the leaf that limits the certified level.

use std::path::Path;

use anyhow::Context as _;
use frontend::sim::Plant;
use symbolic::model::Model;

/// The diagnosis of a run's headline certificate: its re-checked
/// counterexamples (the closed-loop ones when the certificate has a
/// closed-loop section, else the lifted model's), with whether the headline
/// is proved. `None` when the headline is proved with no counterexample on
/// record, or there is no certificate.
pub(super) fn run_diagnosis(
    model: &Model,
    controller: Option<&symbolic::controller::ControllerIr>,
    spec: &frontend::spec::SystemSpec,
    cert: Option<(&Path, &serde_json::Value)>,
    closed: Option<&verify::closed_loop::ClosedLoopCertificate>,
) -> anyhow::Result<Option<(bool, frontend::diagnosis::Diagnosis)>> {
    use frontend::diagnosis::{diagnose, Failure, FailurePoint, Probe};
    let Some((path, json)) = cert else {
        return Ok(None);
    };
    let (proved, points): (bool, Vec<FailurePoint>) = match closed {
        Some(cl) => (
            cl.verdict == verify::VerdictKind::Proved,
            cl.counterexamples
                .iter()
                .map(|c| FailurePoint {
                    x: c.x.clone(),
                    failure: if c.positivity_fails {
                        Failure::ClosedLoopPositivity
                    } else {
                        Failure::ClosedLoopDecrease
                    },
                })
                .collect(),
        ),
        None => {
            let verdict: verify::VerdictKind =
                serde_json::from_value(json.get("verdict").cloned().unwrap_or_default())
                    .with_context(|| format!("{}: field `verdict`", path.display()))?;
            let cex: Vec<verify::prover::Counterexample> = serde_json::from_value(
                json.get("counterexamples")
                    .cloned()
                    .unwrap_or(serde_json::Value::Array(Vec::new())),
            )
            .with_context(|| format!("{}: field `counterexamples`", path.display()))?;
            (
                verdict == verify::VerdictKind::Proved,
                cex.iter()
                    .map(|c| FailurePoint {
                        x: c.x.clone(),
                        failure: if c.positivity_fails {
                            Failure::LiftedPositivity
                        } else {
                            Failure::LiftedDecrease
                        },
                    })
                    .collect(),
            )
        }
    };
    // the unproved leaf that sets the level (lowest proved lower bound of W)
    // the leaf that sets the level: the search's own rule (`leaf_bound`)
    let limiting_leaf = closed
        .and_then(|cl| {
            cl.leaves
                .iter()
                .filter(|l| verify::closed_loop::leaf_bound(l).is_finite())
                .min_by(|a, b| {
                    verify::closed_loop::leaf_bound(a)
                        .total_cmp(&verify::closed_loop::leaf_bound(b))
                })
        })
        .map(|l| {
            let reason = match l.status {
                verify::closed_loop::ClLeafStatus::Bounding { reason }
                    if l.w_lo <= verify::closed_loop::leaf_bound(l) =>
                {
                    serde_json::to_value(reason)
                        .ok()
                        .and_then(|v| v.as_str().map(str::to_string))
                        .unwrap_or_default()
                }
                _ => frontend::diagnosis::ON_BOUNDARY.to_string(),
            };
            (l, reason)
        });
    if proved && points.is_empty() && limiting_leaf.is_none() {
        return Ok(None);
    }
    let law = closed.map_or(symbolic::plant::ControlLaw::LinSontag, |c| c.law);
    let built;
    let ir = match controller {
        Some(ir) => ir,
        None => {
            built = frontend::closed_loop::controller_ir_for(model, law)
                .context("cannot build the controller IR for the diagnosis")?;
            &built
        }
    };
    let plant = spec.plant.as_ref().map(Plant::new);
    let probe = Probe::new(model, ir, law.bounded(), plant.as_ref());
    let mut d = diagnose(model, &probe, &points, model.seed ^ 0xd1a9);
    let limiting = limiting_leaf.and_then(|(l, reason)| {
        frontend::diagnosis::probe_box(
            &probe,
            &l.lo,
            &l.hi,
            verify::closed_loop::leaf_bound(l),
            &reason,
        )
    });
    d.set_limit(&probe, model, limiting);
    if let Some(cl) = closed.filter(|cl| cl.verdict != verify::VerdictKind::Proved) {
        d.set_ball(&probe, model, cl.r, cl.c_r);
    }
    Ok(Some((proved, d)))
}
