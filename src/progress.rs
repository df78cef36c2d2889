//! Progress of `koopcert run` on a terminal: one line for the CEGIS rounds
//! (rounds done, an ETA from the mean round time, the time left before
//! `--time-limit`) and one for the step in progress (training epochs with
//! indicatif's ETA, or the boxes of a search with its time bound). Nothing is
//! drawn when stderr is not a terminal; the one-line-per-round summaries are
//! printed either way.

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use symbolic::budget::{format_duration, Budget};

/// Template of the rounds line.
pub const ROUNDS_TEMPLATE: &str = "{prefix:>14} [{bar:10}] {pos}/{len} rounds {elapsed} {msg}";
/// Template of a training bar.
pub const TRAIN_TEMPLATE: &str =
    "{prefix:>14} [{bar:30}] {pos}/{len} epochs, {per_sec}, ETA {eta} {msg}";
/// Template of a search spinner.
pub const SEARCH_TEMPLATE: &str = "{prefix:>14} {spinner} {elapsed} {msg}";

fn style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template)
        .expect("valid template")
        .progress_chars("=> ")
}

/// The bars of one run (cheap to clone: the clones draw the same lines).
#[derive(Clone)]
pub struct RunProgress {
    multi: MultiProgress,
    rounds: ProgressBar,
    budget: Budget,
    max_rounds: usize,
    /// The round in progress: its start, the step running, and the
    /// finished rounds' durations.
    state: Arc<Mutex<RoundsState>>,
}

struct RoundsState {
    round_start: Instant,
    step: String,
    durations: Vec<Duration>,
}

impl RunProgress {
    /// The bars of a loop of at most `max_rounds` rounds under `budget`.
    pub fn new(max_rounds: usize, budget: &Budget) -> Self {
        let multi = MultiProgress::with_draw_target(ProgressDrawTarget::stderr());
        let rounds = multi.add(ProgressBar::new(max_rounds as u64));
        rounds.set_style(style(ROUNDS_TEMPLATE));
        rounds.set_prefix("CEGIS");
        let p = RunProgress {
            multi,
            rounds,
            budget: budget.clone(),
            max_rounds,
            state: Arc::new(Mutex::new(RoundsState {
                round_start: Instant::now(),
                step: "round 0: first training".into(),
                durations: Vec::new(),
            })),
        };
        p.refresh();
        p
    }

    /// The time left before the run's limit, as a message suffix.
    fn limit_note(&self) -> String {
        match self.budget.remaining() {
            Some(r) => format!(" · limit in {}", format_duration(r)),
            None => String::new(),
        }
    }

    /// Set the step shown on the rounds line.
    fn set_step(&self, step: String) {
        self.state.lock().expect("progress lock").step = step;
        self.refresh();
    }

    /// Update the rounds line: the step running, the ETA of the loop (the
    /// rounds left at the mean round time, at most the time left before the
    /// limit; the loop may end sooner) and the time left before the limit.
    pub fn refresh(&self) {
        let t = self.state.lock().expect("progress lock");
        let done = t.durations.len();
        let eta = if done == 0 {
            "ETA after round 0".to_string()
        } else {
            let mean = t.durations.iter().sum::<Duration>() / done as u32;
            let left = mean * (self.max_rounds.saturating_sub(done)) as u32;
            let left = match self.budget.remaining() {
                Some(r) => left.min(r),
                None => left,
            };
            format!(
                "ETA ≤ {} ({}/round)",
                format_duration(left),
                format_duration(mean)
            )
        };
        self.rounds
            .set_message(format!("· {} · {eta}{}", t.step, self.limit_note()));
    }

    /// A round ended: print its line and move the rounds bar on.
    pub fn round_done(&self, line: &str, next_round: usize) {
        {
            let mut t = self.state.lock().expect("progress lock");
            let d = t.round_start.elapsed();
            t.durations.push(d);
            t.round_start = Instant::now();
        }
        self.multi.suspend(|| eprintln!("{line}"));
        self.rounds.inc(1);
        self.set_step(format!("round {next_round}: training"));
    }

    /// Print one line above the bars (a step's result that the round line
    /// does not show).
    pub fn note(&self, line: &str) {
        self.multi.suspend(|| eprintln!("{line}"));
    }

    /// A bar for a training call of `epochs` epochs.
    pub fn training(&self, epochs: usize, label: &str) -> ProgressBar {
        self.refresh();
        let bar = self.multi.add(ProgressBar::new(epochs as u64));
        bar.set_style(style(TRAIN_TEMPLATE));
        bar.set_prefix(label.to_string());
        bar
    }

    /// A spinner for a search bounded by `limit` (its own time limit).
    pub fn search(&self, label: &str, limit: Duration) -> SearchProgress {
        let bar = self.multi.add(ProgressBar::new_spinner());
        bar.set_style(style(SEARCH_TEMPLATE));
        bar.set_prefix(label.to_string());
        bar.enable_steady_tick(Duration::from_millis(200));
        let round = self.state.lock().expect("progress lock").durations.len();
        self.set_step(format!("round {round}: {label}"));
        SearchProgress {
            bar,
            limit,
            run: self.clone(),
        }
    }

    /// Remove the bars (the loop has ended).
    pub fn finish(&self) {
        self.rounds.finish_and_clear();
        let _ = self.multi.clear();
    }
}

/// The spinner of one search; cleared when dropped.
pub struct SearchProgress {
    bar: ProgressBar,
    limit: Duration,
    run: RunProgress,
}

impl SearchProgress {
    /// Show the boxes processed and waiting, and the time bound of the search
    /// (its own limit, or the run's remaining time if that is sooner).
    pub fn update(&self, boxes: usize, queue: usize, elapsed: f64) {
        let bound = self.limit.saturating_sub(Duration::from_secs_f64(elapsed));
        let bound = match self.run.budget.remaining() {
            Some(r) => bound.min(r),
            None => bound,
        };
        self.bar.set_message(format!(
            "{boxes} boxes, {queue} waiting, ends within {}",
            format_duration(bound)
        ));
        self.run.refresh();
    }
}

impl Drop for SearchProgress {
    fn drop(&mut self) {
        self.bar.finish_and_clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn templates_are_valid() {
        for t in [ROUNDS_TEMPLATE, TRAIN_TEMPLATE, SEARCH_TEMPLATE] {
            assert!(ProgressStyle::with_template(t).is_ok(), "{t}");
        }
    }

    #[test]
    fn the_rounds_eta_is_capped_by_the_time_limit() {
        let budget = Budget::new(Some(Duration::from_secs(60)));
        let p = RunProgress::new(10, &budget);
        p.state
            .lock()
            .unwrap()
            .durations
            .push(Duration::from_secs(3600));
        p.set_step("round 1: training".into());
        let msg = p.rounds.message();
        assert!(msg.contains("(1h/round)"), "{msg}");
        assert!(
            msg.contains("ETA ≤ 1m") || msg.contains("ETA ≤ 59s"),
            "{msg}"
        );
        assert!(msg.contains("limit in"), "{msg}");
    }
}
