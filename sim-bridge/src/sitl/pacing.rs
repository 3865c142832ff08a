//! The lockstep clock of the SITL: simulated time advances in fixed controller ticks of
//! integer microseconds ([`SimClock`]), and a [`Pacer`] holds the loop back so that simulated
//! time runs at a chosen multiple of wall time (or as fast as possible).
//!
//! Pacing: the first call anchors simulated time `s0` to the wall instant `w0`; tick `s` may
//! start at `w0 + (s - s0) / factor`. When the loop is early it waits for that instant. When it
//! is late by at most [`Pacer::max_lag`] (default [`DEFAULT_MAX_LAG`], wall time) it runs
//! the next ticks without waiting until it has caught up. When it is later than that (a slow
//! machine, a debugger, a suspended process) it does **not** catch up in a burst: the anchor is
//! moved to now (resync), the event is counted in [`Pacer::lag_events`] and the wall time
//! given up in [`Pacer::lag_skipped`]. Simulated time itself never jumps: the simulation only
//! runs slower than asked for a while, and [`Pacer::achieved_speed`] reports it.

use crate::simulated::CONTROL_PERIOD_US;
use std::fmt;
use std::str::FromStr;
use std::time::{Duration, Instant};

/// How late (wall time) the loop may be before the pacer resyncs instead of catching up.
pub const DEFAULT_MAX_LAG: Duration = Duration::from_millis(50);

/// Simulated time in integer microseconds, advanced one tick at a time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SimClock {
    now_us: u64,
    tick_us: u64,
}

impl SimClock {
    /// A clock at 0 with a tick of `tick_us` (at least 1 us).
    pub fn new(tick_us: u64) -> Self {
        SimClock {
            now_us: 0,
            tick_us: tick_us.max(1),
        }
    }

    pub fn now_us(&self) -> u64 {
        self.now_us
    }

    pub fn tick_us(&self) -> u64 {
        self.tick_us
    }

    /// Seconds, for the plant.
    pub fn now_s(&self) -> f64 {
        self.now_us as f64 * 1e-6
    }

    /// Advances one tick and returns the new time.
    pub fn tick(&mut self) -> u64 {
        self.now_us += self.tick_us;
        self.now_us
    }
}

impl Default for SimClock {
    /// The controller tick, [`CONTROL_PERIOD_US`] (the same as the offline runs').
    fn default() -> Self {
        SimClock::new(CONTROL_PERIOD_US)
    }
}

/// How fast simulated time runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Speed {
    /// `factor` times wall time (1.0 = real time); positive and finite.
    RealTime(f64),
    /// As fast as the machine goes (no waiting).
    Max,
}

impl Speed {
    /// The factor, `None` for [`Speed::Max`].
    pub fn factor(&self) -> Option<f64> {
        match *self {
            Speed::RealTime(f) => Some(f),
            Speed::Max => None,
        }
    }
}

impl Default for Speed {
    fn default() -> Self {
        Speed::RealTime(1.0)
    }
}

impl FromStr for Speed {
    type Err = String;

    /// `max`, or a positive finite number (`1`, `2.5`, `0.5`); the error names the value.
    fn from_str(s: &str) -> Result<Self, String> {
        let t = s.trim();
        if t.eq_ignore_ascii_case("max") {
            return Ok(Speed::Max);
        }
        match t.parse::<f64>() {
            Ok(f) if f.is_finite() && f > 0.0 => Ok(Speed::RealTime(f)),
            _ => Err(format!(
                "invalid --speed {s:?}: expected a positive number (1 = real time) or \"max\""
            )),
        }
    }
}

impl fmt::Display for Speed {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Speed::RealTime(x) => write!(f, "{x}x"),
            Speed::Max => f.write_str("max"),
        }
    }
}

/// Holds a tick loop to a [`Speed`] (see the module docs).
#[derive(Clone, Debug)]
pub struct Pacer {
    speed: Speed,
    max_lag: Duration,
    /// `(wall, sim_us)` anchor of the pacing schedule.
    anchor: Option<(Instant, u64)>,
    /// First call, for [`Pacer::achieved_speed`].
    first: Option<(Instant, u64)>,
    last_sim_us: u64,
    lag_events: u64,
    lag_skipped: Duration,
}

impl Pacer {
    pub fn new(speed: Speed) -> Self {
        Pacer::with_max_lag(speed, DEFAULT_MAX_LAG)
    }

    pub fn with_max_lag(speed: Speed, max_lag: Duration) -> Self {
        Pacer {
            speed,
            max_lag,
            anchor: None,
            first: None,
            last_sim_us: 0,
            lag_events: 0,
            lag_skipped: Duration::ZERO,
        }
    }

    pub fn speed(&self) -> Speed {
        self.speed
    }

    pub fn max_lag(&self) -> Duration {
        self.max_lag
    }

    /// The wall instant at which the tick at `sim_time_us` may start, `None` for
    /// [`Speed::Max`]. Resyncs (and counts the lag) if that instant lies more than
    /// [`Pacer::max_lag`] in the past. For loops that serve sockets while they wait: call it
    /// again for the same tick after each wake-up (it is idempotent unless late), e.g.
    /// `while let Some(d) = pacer.deadline(t) { let now = Instant::now(); if d <= now { break; }
    /// links.wait_readable(d - now)?; links.recv(&mut buf, ..); }`.
    pub fn deadline(&mut self, sim_time_us: u64) -> Option<Instant> {
        self.deadline_at(sim_time_us, Instant::now())
    }

    /// [`Pacer::deadline`] with the current wall time given (for tests).
    pub fn deadline_at(&mut self, sim_time_us: u64, now: Instant) -> Option<Instant> {
        self.first.get_or_insert((now, sim_time_us));
        self.last_sim_us = sim_time_us;
        let factor = self.speed.factor()?;
        let (w0, s0) = *self.anchor.get_or_insert((now, sim_time_us));
        let ahead_us = sim_time_us.saturating_sub(s0) as f64 / factor;
        // Durations beyond ~584 years would overflow; such a speed is not a pace anyway.
        let target = w0.checked_add(Duration::from_secs_f64((ahead_us * 1e-6).min(1e10)));
        let target = match target {
            Some(t) => t,
            None => return Some(now),
        };
        if let Some(late) = now.checked_duration_since(target) {
            if late > self.max_lag {
                self.lag_events += 1;
                self.lag_skipped += late;
                self.anchor = Some((now, sim_time_us));
                return Some(now);
            }
        }
        Some(target)
    }

    /// Sleeps until wall time has caught up with `sim_time_us / factor` (no sleep for
    /// [`Speed::Max`] or when late; see the module docs for the resync).
    pub fn pace(&mut self, sim_time_us: u64) {
        if let Some(target) = self.deadline(sim_time_us) {
            let now = Instant::now();
            if target > now {
                std::thread::sleep(target - now);
            }
        }
    }

    /// Simulated seconds per wall second since the first call (0 before two calls).
    pub fn achieved_speed(&self) -> f64 {
        self.achieved_speed_at(Instant::now())
    }

    pub fn achieved_speed_at(&self, now: Instant) -> f64 {
        match self.first {
            Some((w0, s0)) if self.last_sim_us > s0 => {
                let wall = now.saturating_duration_since(w0).as_secs_f64().max(1e-9);
                (self.last_sim_us - s0) as f64 * 1e-6 / wall
            }
            _ => 0.0,
        }
    }

    /// How many times the loop fell behind by more than [`Pacer::max_lag`] and was resynced.
    pub fn lag_events(&self) -> u64 {
        self.lag_events
    }

    /// Wall time given up by those resyncs.
    pub fn lag_skipped(&self) -> Duration {
        self.lag_skipped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);

    #[test]
    fn parse_speed() {
        assert_eq!("max".parse::<Speed>().unwrap(), Speed::Max);
        assert_eq!("MAX".parse::<Speed>().unwrap(), Speed::Max);
        assert_eq!("1".parse::<Speed>().unwrap(), Speed::RealTime(1.0));
        assert_eq!(" 2.5 ".parse::<Speed>().unwrap(), Speed::RealTime(2.5));
        for bad in ["0", "-1", "nan", "inf", "fast", ""] {
            let e = bad.parse::<Speed>().unwrap_err();
            assert!(e.contains(&format!("{bad:?}")), "{e}");
        }
    }

    #[test]
    fn clock_ticks_in_integer_microseconds() {
        let mut c = SimClock::default();
        for _ in 0..100 {
            c.tick();
        }
        assert_eq!(c.now_us(), 1_000_000);
        assert_eq!(c.now_s(), 1.0);
    }

    #[test]
    fn schedule_follows_factor() {
        let t0 = Instant::now();
        let mut p = Pacer::new(Speed::RealTime(2.0));
        assert_eq!(p.deadline_at(0, t0), Some(t0));
        // 10 ms of sim at 2x: 5 ms of wall.
        assert_eq!(p.deadline_at(10_000, t0), Some(t0 + 5 * MS));
        assert_eq!(p.deadline_at(1_000_000, t0 + MS), Some(t0 + 500 * MS));
        assert_eq!(p.lag_events(), 0);
    }

    #[test]
    fn small_lag_is_caught_up_large_lag_resyncs() {
        let t0 = Instant::now();
        let mut p = Pacer::new(Speed::RealTime(1.0));
        p.deadline_at(0, t0);
        // 30 ms late: the deadline stays in the past, no resync (catch up).
        assert_eq!(p.deadline_at(10_000, t0 + 40 * MS), Some(t0 + 10 * MS));
        assert_eq!(p.lag_events(), 0);
        // 980 ms late: resync to now, count it; the next tick is 10 ms after now.
        let now = t0 + 1000 * MS;
        assert_eq!(p.deadline_at(20_000, now), Some(now));
        assert_eq!(p.lag_events(), 1);
        assert_eq!(p.lag_skipped(), 980 * MS);
        assert_eq!(p.deadline_at(30_000, now), Some(now + 10 * MS));
    }

    #[test]
    fn max_never_waits() {
        let t0 = Instant::now();
        let mut p = Pacer::new(Speed::Max);
        assert_eq!(p.deadline_at(0, t0), None);
        assert_eq!(p.deadline_at(1_000_000, t0 + MS), None);
        assert!((p.achieved_speed_at(t0 + MS) - 1000.0).abs() < 1e-6);
    }

    #[test]
    fn pace_sleeps_to_wall_time() {
        let mut p = Pacer::new(Speed::RealTime(10.0));
        let start = Instant::now();
        let mut clock = SimClock::default();
        p.pace(clock.now_us());
        for _ in 0..20 {
            p.pace(clock.tick());
        }
        // 200 ms of sim at 10x: 20 ms of wall, give or take the scheduler.
        let wall = start.elapsed();
        assert!(wall >= 20 * MS, "{wall:?}");
        assert!(wall < 2000 * MS, "{wall:?}");
        let s = p.achieved_speed();
        assert!(s > 0.5 && s <= 10.5, "{s}");
    }
}
