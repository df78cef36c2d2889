//! The closed-loop studies of the run report: runs of the true plant under
//! the deployed controller from random starts, their summaries against the
//! certified level, the sampled-data check and the closed-loop figures.

use std::path::{Path, PathBuf};

use frontend::closed_loop::{
    simulate, simulate_summaries, Controller, LevelTrack, Run, RunSummary, Summary,
};
use frontend::sim::Plant;
use symbolic::model::Model;

use super::STOPPED_REPORT_SAMPLES;

/// The random starts of the closed-loop study that fit in `left` seconds at
/// `per_start` seconds each (the rate of a pilot of the first
/// [`STOPPED_REPORT_SAMPLES`] starts): at most `requested`, at least
/// [`STOPPED_REPORT_SAMPLES`] (or `requested`, if fewer).
pub fn starts_that_fit(requested: usize, per_start: f64, left: f64) -> usize {
    let fit = if per_start > 0.0 {
        (left.max(0.0) / per_start).floor().min(usize::MAX as f64) as usize
    } else {
        usize::MAX
    };
    requested.min(fit.max(STOPPED_REPORT_SAMPLES))
}

/// What a closed-loop study produced.
pub struct Study {
    /// The runs.
    pub runs: Vec<Run>,
    /// Their summary.
    pub summary: Summary,
}

/// Run the closed loop from each initial state.
pub fn study(
    plant: &Plant,
    ctrl: &Controller,
    x0s: &[Vec<f64>],
    steps: usize,
    dt: f64,
    r_goal: f64,
) -> Study {
    // one run per start, in parallel, collected in order (same runs whatever the threads)
    use rayon::prelude::*;
    let runs: Vec<Run> = x0s
        .par_iter()
        .map(|x0| simulate(plant, ctrl, x0, steps, dt, r_goal))
        .collect();
    let summary = Summary::of(&runs, dt, steps, r_goal);
    Study { runs, summary }
}

/// What a closed-loop study without trajectories produced.
pub struct SummaryStudy {
    /// One summary per start.
    pub runs: Vec<RunSummary>,
    /// Their summary.
    pub summary: Summary,
}

/// Run the closed loop from each initial state keeping only each run's
/// summary (`level = Some((c, c_r))`: W tracked against Ω_c), through
/// [`simulate_summaries`]' batched tapes (the same summaries as [`study`]'s
/// runs, whatever the threads).
pub fn study_summaries(
    plant: &Plant,
    ctrl: &Controller,
    x0s: &[Vec<f64>],
    steps: usize,
    dt: f64,
    r_goal: f64,
    level: Option<(f64, f64)>,
) -> SummaryStudy {
    let runs = simulate_summaries(plant, ctrl, x0s, steps, dt, r_goal, level);
    let summary = Summary::of_summaries(&runs, dt, steps, r_goal);
    SummaryStudy { runs, summary }
}

/// Draw the closed-loop figures of `runs` into `dir` (`closed_loop_states`,
/// `closed_loop_inputs`, and `phase_portrait` for n = 2, or for n > 2 the
/// 2-D slices through the origin `slice_A_B` of at most [`MAX_SLICES`] pairs
/// of states), with `failures` marked; returns the PNG paths.
#[allow(clippy::too_many_arguments)]
pub fn closed_loop_figures(
    dir: &Path,
    model: &Model,
    ctrl: &Controller,
    runs: &[Run],
    r_goal: f64,
    law: &str,
    roa_level: Option<f64>,
    failures: &[Vec<f64>],
) -> anyhow::Result<Vec<PathBuf>> {
    let sys = &model.system;
    let mut pngs = Vec::new();
    let title = format!("{}: closed loop under the {law} controller", sys.name);
    pngs.push(
        crate::plots::states_over_time(&dir.join("closed_loop_states"), &title, &sys.states, runs)?
            [0]
        .clone(),
    );
    pngs.push(
        crate::plots::inputs_over_time(&dir.join("closed_loop_inputs"), &title, &sys.inputs, runs)?
            [0]
        .clone(),
    );
    if sys.states.len() == 2 {
        let v = |x: &[f64]| ctrl.eval(x).1;
        pngs.push(
            crate::plots::phase_portrait(
                &dir.join("phase_portrait"),
                &format!("{}: phase portrait and level sets of V", sys.name),
                &sys.states,
                &sys.x_lb,
                &sys.x_ub,
                r_goal,
                runs,
                &v,
                roa_level,
                failures,
            )?[0]
                .clone(),
        );
    } else if sys.states.len() > 2 {
        // 2-D slices through the origin (the other states 0): level sets of
        // W and Ω_c's boundary in the slice, trajectories and
        // counterexamples projected onto the plane
        let n = sys.states.len();
        let pairs: Vec<(usize, usize)> = (0..n)
            .flat_map(|i| ((i + 1)..n).map(move |j| (i, j)))
            .take(MAX_SLICES)
            .collect();
        for (i, j) in pairs {
            let v = |p: &[f64]| {
                let mut x = vec![0.0; n];
                x[i] = p[0];
                x[j] = p[1];
                ctrl.eval(&x).1
            };
            let projected: Vec<Run> = runs
                .iter()
                .map(|r| Run {
                    x: r.x.iter().map(|x| vec![x[i], x[j]]).collect(),
                    ..r.clone()
                })
                .collect();
            let marks: Vec<Vec<f64>> = failures
                .iter()
                .filter(|x| x.len() == n)
                .map(|x| vec![x[i], x[j]])
                .collect();
            let names = [sys.states[i].clone(), sys.states[j].clone()];
            pngs.push(
                crate::plots::phase_portrait(
                    &dir.join(format!("slice_{}_{}", names[0], names[1])),
                    &format!(
                        "{}: slice {}-{} through 0 (other states 0; runs and counterexamples projected)",
                        sys.name, names[0], names[1]
                    ),
                    &names,
                    &[sys.x_lb[i], sys.x_lb[j]],
                    &[sys.x_ub[i], sys.x_ub[j]],
                    r_goal,
                    &projected,
                    &v,
                    roa_level,
                    &marks,
                )?[0]
                    .clone(),
            );
        }
    }
    Ok(pngs)
}

/// At most this many 2-D slices (pairs of states) for n > 2.
pub const MAX_SLICES: usize = 6;

/// How the sampled closed-loop runs that start inside Ω_c behave.
pub struct RoaStudy {
    /// Runs starting with `W(x0) ≤ c`.
    pub inside: usize,
    /// Of those, runs that settle in the goal ball.
    pub converged: usize,
    /// Of those, runs that reach `W ≤ c_r` and stay there to the horizon.
    pub reached: usize,
    /// Of those, runs that leave Ω_c (W > c at a sample; this would contradict the claim
    /// for the continuous-time loop, so under ZOH it measures the sampled-data effect).
    pub left: usize,
}

/// How much faster the hold of the report's sampled-data check is than T.
pub const FINER_HOLD: usize = 10;

/// At most this many starts go into the sampled-data check.
pub const FINER_HOLD_MAX_STARTS: usize = 200;

/// How many times longer than the spec's horizon the slow runs are continued.
pub const LONGER_HORIZON: usize = 10;

/// The two re-runs of the closed-loop study, each of the starts inside Ω_c
/// whose runs did not do what the claim says by the horizon (at most
/// [`FINER_HOLD_MAX_STARTS`] of them, in order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Recheck {
    /// The sampled-data check: the runs that left Ω_c or did not reach and
    /// stay in Ω_{c_r}, again with the hold [`FINER_HOLD`]× faster over the
    /// same horizon. A start that behaves with the finer hold shows the
    /// misbehaviour was the hold's, which the continuous-time claim does not
    /// cover.
    FinerHold,
    /// The slow runs: those that stayed in Ω_c but had not reached and stayed
    /// in Ω_{c_r}, again at the same hold for [`LONGER_HORIZON`]× the steps.
    /// The claim gives no rate, so this only shows whether they get there
    /// later.
    LongerHorizon,
}

impl Recheck {
    /// Whether this re-run takes the run `r` (from inside Ω_c, level track `t`).
    fn picks(self, r: &RunSummary, t: &LevelTrack) -> bool {
        match self {
            Recheck::FinerHold => !r.arrived(),
            Recheck::LongerHorizon => !r.diverged && !t.left && !t.reached_goal(),
        }
    }

    /// The re-run's steps and hold, from the study's.
    fn steps_and_hold(self, steps: usize, dt: f64) -> (usize, f64) {
        match self {
            Recheck::FinerHold => (steps * FINER_HOLD, dt / FINER_HOLD as f64),
            Recheck::LongerHorizon => (steps * LONGER_HORIZON, dt),
        }
    }
}

/// Run the `kind` re-run of a study (`runs` from `x0s` over `steps` at the
/// hold `dt`): how many starts it took and their study. `None` when there is
/// no level or no such start.
#[allow(clippy::too_many_arguments)]
pub fn recheck(
    kind: Recheck,
    plant: &Plant,
    ctrl: &Controller,
    x0s: &[Vec<f64>],
    runs: &[RunSummary],
    steps: usize,
    dt: f64,
    r_goal: f64,
    level: Option<(f64, f64)>,
) -> Option<(usize, RoaStudy)> {
    level?;
    let chosen: Vec<Vec<f64>> = x0s
        .iter()
        .zip(runs)
        .filter(|(_, r)| {
            r.level
                .is_some_and(|t| t.started_inside() && kind.picks(r, &t))
        })
        .map(|(x, _)| x.clone())
        .take(FINER_HOLD_MAX_STARTS)
        .collect();
    if chosen.is_empty() {
        return None;
    }
    let (steps, dt) = kind.steps_and_hold(steps, dt);
    let st = study_summaries(plant, ctrl, &chosen, steps, dt, r_goal, level);
    Some((chosen.len(), roa_study(&st.runs)))
}

/// Count the runs from inside Ω_c that converge and that do what the
/// certificate claims (runs summarised with the level, [`study_summaries`];
/// a run summarised without one counts nowhere).
pub fn roa_study(runs: &[RunSummary]) -> RoaStudy {
    let mut st = RoaStudy {
        inside: 0,
        converged: 0,
        reached: 0,
        left: 0,
    };
    for r in runs {
        let Some(t) = r.level.filter(|t| t.started_inside()) else {
            continue;
        };
        st.inside += 1;
        if r.converged() {
            st.converged += 1;
        }
        if r.diverged || t.left {
            st.left += 1;
        }
        if !r.diverged && t.reached_goal() {
            st.reached += 1;
        }
    }
    st
}

/// The law's short name in figure titles and the report.
pub fn law_short_name(law: symbolic::plant::ControlLaw) -> &'static str {
    use symbolic::plant::ControlLaw;
    match law {
        ControlLaw::Sontag => "Sontag",
        ControlLaw::LinSontag => "Lin–Sontag",
        ControlLaw::PlantSontag => "plant Sontag",
        ControlLaw::PlantLinSontag => "plant Lin–Sontag",
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_starts_that_fit_the_time_left() {
        use super::{starts_that_fit, STOPPED_REPORT_SAMPLES};
        // 0.02 s per start: 1000 fit in 25 s, 500 in 10 s, the floor with none left
        assert_eq!(starts_that_fit(1000, 0.02, 25.0), 1000);
        assert_eq!(starts_that_fit(1000, 0.02, 10.0), 500);
        assert_eq!(starts_that_fit(1000, 0.02, 0.0), STOPPED_REPORT_SAMPLES);
        assert_eq!(starts_that_fit(1000, 0.02, -3.0), STOPPED_REPORT_SAMPLES);
        assert_eq!(starts_that_fit(10, 0.02, 0.0), 10);
        assert_eq!(starts_that_fit(1000, 0.0, 0.0), 1000);
    }

    use super::*;
    use frontend::closed_loop::sample_states;

    /// The pendulum fixture under the plant law, 24 seeded starts over X and
    /// the short horizon of the re-run tests: (plant, controller, starts,
    /// steps, dt, r).
    fn fixture() -> (Plant, Controller, Vec<Vec<f64>>, usize, f64, f64) {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("verify/benches/fixtures/pendulum/model.json");
        let (model, _) = koopcert_io::load_model(&path).unwrap();
        let (spec, plant) = frontend::closed_loop::plant_of_model(&model).unwrap();
        let ctrl =
            Controller::for_law(&model, symbolic::plant::ControlLaw::PlantLinSontag).unwrap();
        let x0s = sample_states(&spec.x_lb, &spec.x_ub, 24, 7);
        (plant, ctrl, x0s, 60, spec.t, model.system.r)
    }

    /// Check the `kind` re-run on the fixture with the goal level `c_r`:
    /// it takes exactly the starts inside Ω_c that `pick` selects
    /// (independently of the code under test), and its study is that of
    /// those starts simulated one by one over `(steps, dt)` of the re-run
    /// (`rerun`, from the study's). No level, no re-run. Returns how many of
    /// them then enter and stay in the goal level.
    fn check_rerun(
        kind: Recheck,
        c_r: f64,
        pick: impl Fn(&RunSummary, &LevelTrack) -> bool,
        rerun: impl Fn(usize, f64) -> (usize, f64),
    ) -> usize {
        let (plant, ctrl, x0s, steps, dt, r) = fixture();
        let level = Some((1e6, c_r));
        let wide = study_summaries(&plant, &ctrl, &x0s, steps, dt, r, level);
        let run = |level| recheck(kind, &plant, &ctrl, &x0s, &wide.runs, steps, dt, r, level);
        let (k, st) = run(level).expect("some start is not in the goal level after 0.3 s");
        let starts: Vec<Vec<f64>> = x0s
            .iter()
            .zip(&wide.runs)
            .filter(|(_, run)| {
                let t = run.level.unwrap();
                t.started_inside() && pick(run, &t)
            })
            .map(|(x, _)| x.clone())
            .collect();
        assert!(
            k > 0 && k == starts.len(),
            "k = {k}, independent {}",
            starts.len()
        );
        let (steps, dt) = rerun(steps, dt);
        let reached = starts
            .iter()
            .filter(|x| {
                let one = simulate(&plant, &ctrl, x, steps, dt, r);
                assert_eq!(one.x.len(), steps + 1, "the re-run's steps");
                let sum = RunSummary::of_run(&one, level);
                !sum.diverged && sum.level.unwrap().reached_goal()
            })
            .count();
        assert_eq!(st.inside, k);
        assert_eq!(st.reached, reached);
        assert!(run(None).is_none(), "no level, no re-run");
        reached
    }

    /// The sampled-data check re-runs exactly the starts inside Ω_c that
    /// misbehaved (here: not yet in a tiny goal level after a short horizon),
    /// with the hold 10× faster over the same horizon; checked against a
    /// run-by-run re-simulation of an independently selected list.
    #[test]
    fn finer_hold_reruns_exactly_the_misbehaving_starts() {
        check_rerun(
            Recheck::FinerHold,
            1e-4,
            |run, t| run.diverged || t.left || !t.reached_goal(),
            |steps, dt| (steps * FINER_HOLD, dt / FINER_HOLD as f64),
        );
    }

    /// The slow-run check re-runs exactly the starts inside Ω_c that stayed
    /// in Ω_c but had not reached the goal level by the horizon, at the same
    /// hold for 10× the steps; checked against a run-by-run re-simulation of
    /// an independently selected list. Some of them get there later.
    #[test]
    fn longer_horizon_reruns_exactly_the_slow_starts() {
        // W's value at the ball is about 1e-2: a goal level of 1e-3 is slow to reach
        let reached = check_rerun(
            Recheck::LongerHorizon,
            1e-3,
            |run, t| !run.diverged && !t.left && !t.reached_goal(),
            |steps, dt| (steps * LONGER_HORIZON, dt),
        );
        assert!(reached > 0, "some slow start reaches the goal level later");
    }
}
