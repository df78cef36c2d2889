//! The frontend trainer as the CEGIS loop's learner: training calls with
//! progress bars and the run's budget, counterexamples as Lyapunov points,
//! and closed-loop runs of the plant from closed-loop counterexamples.

use std::collections::BTreeMap;
use std::time::Instant;

use frontend::data::Dataset;
use frontend::learn::Trainer;
use frontend::spec::SystemSpec;
use symbolic::budget::Budget;
use symbolic::model::Model;
use symbolic::plant::ControlLaw;
use verify::cegis::Learner;

/// The frontend trainer as a CEGIS learner.
pub(super) struct TrainerLearner {
    pub(super) trainer: Trainer,
    /// Training calls made so far.
    pub(super) calls: usize,
    /// The plant and the spec (closed-loop runs from counterexamples), when known.
    pub(super) plant: Option<(frontend::sim::Plant, SystemSpec)>,
    /// Seed of the exploration noise of those runs.
    pub(super) seed: u64,
    /// The deployed law, which drives those runs.
    pub(super) law: ControlLaw,
    /// The run's budget: training stops between epochs once it has.
    pub(super) budget: Budget,
    /// The progress bars.
    pub(super) progress: crate::progress::RunProgress,
    /// Wall-clock seconds spent training, and running the plant from
    /// closed-loop counterexamples.
    pub(super) seconds: (f64, f64),
}

/// Steps of a closed-loop run from a counterexample added to the data.
const CEX_RUN_STEPS: usize = 100;
/// Exploration noise of those runs, as a fraction of U's half-width.
const CEX_RUN_NOISE: f64 = 0.2;

impl Learner for TrainerLearner {
    fn train(&mut self, epochs: usize) -> Result<BTreeMap<String, f64>, String> {
        if self.calls == 1 {
            // CEGIS rounds fine-tune: they continue at the first call's final
            // learning rate instead of restarting the decay at the full rate,
            // which would re-train (and move) the converged lifted model.
            let o = self.trainer.options_mut();
            o.learning_rate *= o.lr_final;
            o.lr_final = 1.0;
        }
        let label = if self.calls == 0 {
            "first training".to_string()
        } else {
            format!("round {} train", self.calls)
        };
        self.calls += 1;
        let t = Instant::now();
        let bar = self.progress.training(epochs, &label);
        let rep = self
            .trainer
            .train_within(
                epochs,
                &mut |rec| {
                    if let Some(l) = rec.losses.get("total") {
                        bar.set_message(format!("L {l:.3e}"));
                    }
                    bar.inc(1);
                    self.progress.refresh();
                },
                &self.budget,
            )
            .map_err(|e| e.to_string())?;
        bar.finish_and_clear();
        self.seconds.0 += t.elapsed().as_secs_f64();
        let mut l = BTreeMap::new();
        l.insert("L".to_string(), rep.last.total);
        l.insert("dyn".to_string(), rep.last.dyn_);
        l.insert("lyap".to_string(), rep.last.lyap);
        l.insert("roa".to_string(), rep.last.roa);
        l.insert("epochs".to_string(), rep.epochs as f64);
        Ok(l)
    }

    fn add_points(&mut self, points: &[Vec<f64>]) {
        self.trainer.add_lyapunov_points(points);
    }

    fn model(&self) -> Model {
        self.trainer.model_file()
    }

    fn add_closed_loop_starts(&mut self, starts: &[Vec<f64>]) {
        use rand::{RngExt, SeedableRng};
        let Some((plant, spec)) = &self.plant else {
            return;
        };
        let t = Instant::now();
        let model = self.trainer.model_file();
        // the deployed law drives the runs, so the data go where the shipped controller goes
        let Ok(ctrl) = frontend::closed_loop::Controller::for_law(&model, self.law) else {
            return;
        };
        self.seed = self.seed.wrapping_add(1);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(self.seed);
        let mut data = Dataset {
            n: spec.n(),
            m: spec.m(),
            trajectories: Vec::new(),
        };
        for x0 in starts {
            let mut x = x0.clone();
            let mut states = vec![x.clone()];
            let mut inputs = Vec::new();
            for _ in 0..CEX_RUN_STEPS {
                let (mut u, _) = ctrl.eval(&x);
                for (i, ui) in u.iter_mut().enumerate() {
                    let half = 0.5 * (spec.u_ub[i] - spec.u_lb[i]);
                    let e: f64 = rng.random_range(-1.0..=1.0);
                    *ui = (*ui + CEX_RUN_NOISE * half * e).clamp(spec.u_lb[i], spec.u_ub[i]);
                }
                let xn = plant.step(&x, &u, spec.t);
                let inside = xn
                    .iter()
                    .zip(spec.x_lb.iter().zip(&spec.x_ub))
                    .all(|(v, (l, h))| v.is_finite() && *l <= *v && *v <= *h);
                if !inside {
                    break;
                }
                inputs.push(u);
                states.push(xn.clone());
                x = xn;
            }
            if !inputs.is_empty() {
                data.trajectories
                    .push(frontend::data::Trajectory { states, inputs });
            }
        }
        self.trainer.add_trajectories(&data);
        self.seconds.1 += t.elapsed().as_secs_f64();
    }
}
