//! The budget of a whole run, shared by every long step: a wall-clock limit
//! and an interrupt flag (Ctrl-C) behind one cheap, cloneable handle.
//!
//! The trainer checks it between epochs, the CEGIS loop between steps and
//! rounds, and both branch-and-bound searches between boxes, so a stop is seen
//! within one epoch or one box. A search that sees the budget stopped ends
//! `unknown`, never `proved`.
//!
//! The first cause observed wins and stays: a run interrupted after its
//! deadline passed is reported as stopped by the time limit, and the other
//! way round.

use std::fmt;
use std::sync::atomic::{AtomicU64, AtomicU8, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// Why a budget stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopCause {
    /// The wall-clock limit of the run was reached.
    TimeLimit(Duration),
    /// The run was interrupted (Ctrl-C / SIGINT).
    Interrupted,
}

impl StopCause {
    /// `time-limit` or `interrupted` (the certificate's `stopped.cause`).
    pub fn name(&self) -> &'static str {
        match self {
            StopCause::TimeLimit(_) => "time-limit",
            StopCause::Interrupted => "interrupted",
        }
    }
}

impl fmt::Display for StopCause {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            StopCause::TimeLimit(d) => {
                write!(f, "time limit of {} reached", format_duration(*d))
            }
            StopCause::Interrupted => write!(f, "interrupted (Ctrl-C)"),
        }
    }
}

const RUNNING: u8 = 0;
const TIMED_OUT: u8 = 1;
const INTERRUPTED: u8 = 2;

#[derive(Debug)]
struct Inner {
    start: Instant,
    limit: Option<Duration>,
    state: AtomicU8,
    work: AtomicU64,
}

/// A shared run budget (clones share the same limit and flag).
#[derive(Clone, Debug)]
pub struct Budget {
    inner: Arc<Inner>,
}

impl Default for Budget {
    /// No limit and not interrupted.
    fn default() -> Self {
        Budget::new(None)
    }
}

impl PartialEq for Budget {
    /// The same handle (clones of one budget).
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.inner, &other.inner)
    }
}

impl Budget {
    /// A budget that starts now and ends after `limit` (`None`: only an interrupt ends it).
    pub fn new(limit: Option<Duration>) -> Self {
        Budget {
            inner: Arc::new(Inner {
                start: Instant::now(),
                limit,
                state: AtomicU8::new(RUNNING),
                work: AtomicU64::new(0),
            }),
        }
    }

    /// A budget without a limit.
    pub fn unlimited() -> Self {
        Budget::new(None)
    }

    /// The wall-clock limit.
    pub fn limit(&self) -> Option<Duration> {
        self.inner.limit
    }

    /// Time since the budget started.
    pub fn elapsed(&self) -> Duration {
        self.inner.start.elapsed()
    }

    /// Time left before the limit (`None` without a limit; zero once passed).
    pub fn remaining(&self) -> Option<Duration> {
        self.inner.limit.map(|l| l.saturating_sub(self.elapsed()))
    }

    /// Stop the budget as interrupted (from a signal handler's thread, say).
    /// Returns `false` if it had already stopped.
    pub fn interrupt(&self) -> bool {
        self.inner
            .state
            .compare_exchange(RUNNING, INTERRUPTED, Ordering::SeqCst, Ordering::SeqCst)
            .is_ok()
    }

    /// Why the budget stopped, or `None` while it runs. Cheap (one atomic
    /// load and one clock read), so hot loops may call it per item.
    pub fn stop_cause(&self) -> Option<StopCause> {
        let mut s = self.inner.state.load(Ordering::SeqCst);
        if s == RUNNING {
            if let Some(l) = self.inner.limit {
                if self.elapsed() >= l {
                    s = match self.inner.state.compare_exchange(
                        RUNNING,
                        TIMED_OUT,
                        Ordering::SeqCst,
                        Ordering::SeqCst,
                    ) {
                        Ok(_) => TIMED_OUT,
                        Err(other) => other,
                    };
                }
            }
        }
        match s {
            RUNNING => None,
            TIMED_OUT => Some(StopCause::TimeLimit(self.inner.limit.unwrap_or_default())),
            _ => Some(StopCause::Interrupted),
        }
    }

    /// `true` once the limit has passed or the run was interrupted.
    pub fn is_stopped(&self) -> bool {
        self.stop_cause().is_some()
    }

    /// Count `units` of work done (`koopcert run` counts the boxes of its
    /// closed-loop searches), for budgets that must give the same result on
    /// any machine, unlike the wall-clock limit.
    pub fn add_work(&self, units: u64) {
        self.inner.work.fetch_add(units, Ordering::SeqCst);
    }

    /// The work counted so far ([`Budget::add_work`]).
    pub fn work(&self) -> u64 {
        self.inner.work.load(Ordering::SeqCst)
    }
}

/// A bad `--time-limit` value.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error(
    "invalid duration '{input}': {why} (expected a positive number with a unit, e.g. 90s, 15m, \
     1h30m, 500ms; a plain number is seconds)"
)]
pub struct DurationError {
    /// The text given.
    pub input: String,
    /// What is wrong with it.
    pub why: String,
}

/// Parse a duration such as `90s`, `15m`, `1h30m`, `2.5m`, `500ms` or `90`
/// (seconds). Units: `ms`, `s`, `m`, `h`, `d`; terms add up. Zero, negative,
/// non-finite and unit-less multi-term values are refused.
pub fn parse_duration(input: &str) -> Result<Duration, DurationError> {
    let err = |why: &str| DurationError {
        input: input.to_string(),
        why: why.to_string(),
    };
    let s = input.trim();
    if s.is_empty() {
        return Err(err("empty"));
    }
    let mut total = 0.0f64;
    let mut rest = s;
    let mut terms = 0;
    while !rest.is_empty() {
        let num_len = rest
            .find(|c: char| !(c.is_ascii_digit() || c == '.'))
            .unwrap_or(rest.len());
        if num_len == 0 {
            return Err(err(&format!("expected a number at '{rest}'")));
        }
        let value: f64 = rest[..num_len]
            .parse()
            .map_err(|_| err(&format!("'{}' is not a number", &rest[..num_len])))?;
        rest = &rest[num_len..];
        let unit_len = rest
            .find(|c: char| !c.is_ascii_alphabetic())
            .unwrap_or(rest.len());
        let unit = &rest[..unit_len];
        rest = rest[unit_len..].trim_start();
        let scale = match unit {
            "" if terms == 0 && rest.is_empty() => 1.0,
            "" => return Err(err("every term of a sum needs a unit")),
            "ms" => 1e-3,
            "s" | "sec" => 1.0,
            "m" | "min" => 60.0,
            "h" => 3600.0,
            "d" => 86_400.0,
            other => return Err(err(&format!("unknown unit '{other}'"))),
        };
        total += value * scale;
        terms += 1;
    }
    if !total.is_finite() || total > 1e12 {
        return Err(err("too large"));
    }
    if total <= 0.0 {
        return Err(err("must be greater than zero"));
    }
    Ok(Duration::from_secs_f64(total))
}

/// A duration as people write it: `850ms`, `42s`, `1.5s`, `15m`, `1h30m`,
/// `2m05s`.
pub fn format_duration(d: Duration) -> String {
    let secs = d.as_secs_f64();
    if secs < 1.0 {
        return format!("{}ms", d.as_millis());
    }
    if secs < 9.95 {
        let s = format!("{secs:.1}");
        return format!("{}s", s.trim_end_matches(".0"));
    }
    let total = secs.round() as u64;
    if total < 60 {
        return format!("{total}s");
    }
    let (h, m, s) = (total / 3600, (total / 60) % 60, total % 60);
    match (h, m, s) {
        (0, m, 0) => format!("{m}m"),
        (0, m, s) => format!("{m}m{s:02}s"),
        (h, 0, 0) => format!("{h}h"),
        (h, m, 0) => format!("{h}h{m:02}m"),
        (h, m, s) => format!("{h}h{m:02}m{s:02}s"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clones_count_the_same_work() {
        let b = Budget::unlimited();
        let c = b.clone();
        assert_eq!(b.work(), 0);
        b.add_work(7);
        c.add_work(5);
        assert_eq!((b.work(), c.work()), (12, 12));
        // a budget of its own counts apart
        assert_eq!(Budget::unlimited().work(), 0);
    }

    #[test]
    fn durations_parse() {
        let secs = |s: &str| parse_duration(s).map(|d| d.as_secs_f64());
        assert_eq!(secs("90s"), Ok(90.0));
        assert_eq!(secs("15m"), Ok(900.0));
        assert_eq!(secs("1h30m"), Ok(5400.0));
        assert_eq!(secs("1h 30m"), Ok(5400.0));
        assert_eq!(secs("2.5m"), Ok(150.0));
        assert_eq!(secs("500ms"), Ok(0.5));
        assert_eq!(secs("90"), Ok(90.0));
        assert_eq!(secs(" 7s "), Ok(7.0));
        for bad in [
            "", "s", "15x", "-5s", "0s", "0", "1.2.3s", "1h30", "abc", "5 m s",
        ] {
            let e = parse_duration(bad).expect_err(bad);
            assert!(e.to_string().contains("e.g. 90s"), "{bad}: {e}");
        }
        assert!(parse_duration("15x")
            .unwrap_err()
            .to_string()
            .contains("unknown unit 'x'"));
    }

    #[test]
    fn durations_format() {
        let f = |s: f64| format_duration(Duration::from_secs_f64(s));
        assert_eq!(f(0.25), "250ms");
        assert_eq!(f(42.0), "42s");
        assert_eq!(f(1.5), "1.5s");
        assert_eq!(f(900.0), "15m");
        assert_eq!(f(125.0), "2m05s");
        assert_eq!(f(5400.0), "1h30m");
        assert_eq!(f(3600.0), "1h");
        assert_eq!(f(9.97), "10s");
        assert_eq!(f(59.99), "1m");
        assert_eq!(f(12.4), "12s");
    }

    #[test]
    fn the_first_cause_wins() {
        let b = Budget::new(Some(Duration::from_millis(1)));
        let c = b.clone();
        std::thread::sleep(Duration::from_millis(5));
        assert_eq!(
            c.stop_cause(),
            Some(StopCause::TimeLimit(Duration::from_millis(1)))
        );
        assert!(!b.interrupt(), "already stopped by the limit");
        assert_eq!(b.stop_cause().map(|c| c.name()), Some("time-limit"));

        let u = Budget::unlimited();
        assert!(!u.is_stopped());
        assert_eq!(u.remaining(), None);
        let v = u.clone();
        assert!(v.interrupt());
        assert_eq!(u.stop_cause(), Some(StopCause::Interrupted));
        assert_eq!(u, v);
        assert_ne!(u, Budget::unlimited());
    }
}
