//! The links' clock beside the flight clock, and the freshness rule the offboard and GCS-link
//! watchdogs share.

/// When something arrived: on the flight clock, and on the link clock if one is kept.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Stamp {
    pub flight_us: u64,
    pub link_us: Option<u64>,
}

/// The links' own clock [us], if the caller keeps one apart from the flight clock (SITL
/// faster than real time: the wall clock). See [`FlightManager::set_link_clock`].
///
/// [`FlightManager::set_link_clock`]: super::FlightManager::set_link_clock
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct LinkClock {
    now_us: Option<u64>,
}

impl LinkClock {
    #[inline(always)]
    pub(super) const fn blank() -> Self {
        LinkClock { now_us: None }
    }

    pub(super) fn reset(&mut self) {
        *self = Self::blank();
    }

    pub(super) fn set(&mut self, link_now_us: u64) {
        self.now_us = Some(link_now_us);
    }

    /// Something arriving now (`now_us` on the flight clock).
    pub(super) fn stamp(&self, now_us: u64) -> Stamp {
        Stamp {
            flight_us: now_us,
            link_us: self.now_us,
        }
    }

    /// Whether something stamped `at` is at most `limit_us` old on either clock. A client
    /// streaming on the wall clock into a simulation running N times faster than real time
    /// must not trip a watchdog (PX4 had that bug), and a client pacing itself on the
    /// vehicle's clock must not either.
    pub(super) fn fresh(&self, now_us: u64, at: Stamp, limit_us: u64) -> bool {
        let on_flight_clock = now_us.saturating_sub(at.flight_us) <= limit_us;
        let on_link_clock = match (self.now_us, at.link_us) {
            (Some(now), Some(t)) => now.saturating_sub(t) <= limit_us,
            _ => false,
        };
        on_flight_clock || on_link_clock
    }
}

/// The step [s] of a per-tick integrator (offboard body rates, STABILIZED's heading) from the
/// tick it last ran at to `now_us`, at most 50 ms: after a gap (a mode entered again, a late
/// tick) the demand does not jump by what a long interval would integrate.
pub(super) fn integration_step_s(since_us: u64, now_us: u64) -> f32 {
    now_us.saturating_sub(since_us).min(50_000) as f32 * 1e-6
}
