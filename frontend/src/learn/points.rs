//! The trainer's training sets: Lyapunov points and trajectory pairs added
//! between rounds, the S-step windows over the pairs, and the minibatches
//! built from them.

use crate::data::Dataset;

use super::loss::Batch;
use super::Trainer;

impl Trainer {
    /// Add states (original coordinates, e.g. the verifier's counterexamples)
    /// to the Lyapunov sample set; the next [`Trainer::train`] uses them.
    pub fn add_lyapunov_points(&mut self, points: &[Vec<f64>]) {
        for p in points {
            if p.len() == self.n {
                self.lyap
                    .push(p.iter().zip(&self.scale).map(|(a, s)| a * s).collect());
            }
        }
    }

    /// Add trajectories (e.g. closed-loop runs of the plant from CEGIS
    /// counterexamples) to the pairs of L_dyn and EDMD, so that the next
    /// fits see the states the controller visits. Pair weights are recomputed
    /// over all pairs when `dyn_weight = "relative"`.
    pub fn add_trajectories(&mut self, data: &Dataset) {
        if data.n != self.n || data.m != self.m {
            return;
        }
        let sc =
            |x: &[f64], s: &[f64]| -> Vec<f64> { x.iter().zip(s).map(|(a, b)| a * b).collect() };
        for tr in &data.trajectories {
            let steps = tr.inputs.len().min(tr.states.len().saturating_sub(1));
            let first = self.pairs_x.len();
            for k in 0..steps {
                if tr.states[k]
                    .iter()
                    .chain(&tr.states[k + 1])
                    .any(|v| !v.is_finite())
                {
                    break;
                }
                self.pairs_x.push(sc(&tr.states[k], &self.scale));
                self.pairs_u.push(tr.inputs[k].clone());
                self.pairs_xn.push(sc(&tr.states[k + 1], &self.scale));
                self.pairs_next.push(None);
            }
            let last = self.pairs_x.len();
            for i in first..last.saturating_sub(1) {
                self.pairs_next[i] = Some(i + 1);
            }
        }
        if !self.pairs_w.is_empty() {
            let n = self.n as f64;
            let d2 = self.scale.iter().map(|s| (self.r * s).powi(2)).sum::<f64>() / n;
            let raw: Vec<f64> = self
                .pairs_x
                .iter()
                .map(|x| 1.0 / (x.iter().map(|v| v * v).sum::<f64>() + d2.max(1e-12)))
                .collect();
            let mean = raw.iter().sum::<f64>() / raw.len() as f64;
            self.pairs_w = raw.iter().map(|w| w / mean).collect();
        }
    }

    /// The S − 1 pairs after pair `i` in its trajectory, if all exist.
    fn window(&self, i: usize) -> Option<Vec<usize>> {
        let mut out = Vec::with_capacity(self.opts.dyn_steps.saturating_sub(1));
        let mut cur = i;
        for _ in 1..self.opts.dyn_steps.max(1) {
            cur = self.pairs_next[cur]?;
            out.push(cur);
        }
        Some(out)
    }

    /// Pairs that start a full S-step window (all pairs when S = 1).
    pub fn window_starts(&self) -> Vec<usize> {
        (0..self.pairs_x.len())
            .filter(|&i| self.window(i).is_some())
            .collect()
    }

    /// The minibatch of the given pairs (those without a full S-step window
    /// are skipped) and Lyapunov points.
    pub(super) fn batch(&self, pairs: &[usize], lyap: &[usize]) -> Batch {
        let rows: Vec<(usize, Vec<usize>)> = pairs
            .iter()
            .filter_map(|&i| self.window(i).map(|w| (i, w)))
            .collect();
        let steps = self.opts.dyn_steps.max(1);
        Batch {
            x: rows.iter().map(|(i, _)| self.pairs_x[*i].clone()).collect(),
            u: rows.iter().map(|(i, _)| self.pairs_u[*i].clone()).collect(),
            x_next: rows
                .iter()
                .map(|(i, _)| self.pairs_xn[*i].clone())
                .collect(),
            w: rows
                .iter()
                .map(|(i, _)| self.pairs_w.get(*i).copied().unwrap_or(1.0))
                .collect(),
            later: (0..steps - 1)
                .map(|j| {
                    (
                        rows.iter()
                            .map(|(_, w)| self.pairs_u[w[j]].clone())
                            .collect(),
                        rows.iter()
                            .map(|(_, w)| self.pairs_xn[w[j]].clone())
                            .collect(),
                    )
                })
                .collect(),
            lyap: lyap.iter().map(|&i| self.lyap[i].clone()).collect(),
            level: if self.opts.loss.alpha_level > 0.0 || self.opts.loss.lyap_in_level {
                self.level.clone()
            } else {
                Vec::new()
            },
            plant: if self.needs_plant_tangents() && self.lyap_plant.len() == self.lyap.len() {
                lyap.iter().map(|&i| self.lyap_plant[i].clone()).collect()
            } else {
                Vec::new()
            },
        }
    }
}
