//! PX4's failure detector, attitude part (`FD_FAIL_R`, `FD_FAIL_P`, `FD_FAIL_R_TTRI`,
//! `FD_FAIL_P_TTRI`): a roll or pitch beyond its limit for its trigger time, in the air, is an
//! attitude failure. The SMH cannot recover from one (its swash masses give at most
//! `beta T1 L` of torque), so the flight manager terminates: the rotors stop. PX4 terminates
//! only with `CBRK_FLIGHTTERM` off; here it is the default (set a limit to 0 to switch it off).

use super::params::FlightParams;

/// How long each angle has been beyond its limit.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub(super) struct AttitudeFailureDetector {
    roll_since_us: Option<u64>,
    pitch_since_us: Option<u64>,
}

impl AttitudeFailureDetector {
    #[inline(always)]
    pub(super) const fn blank() -> Self {
        AttitudeFailureDetector {
            roll_since_us: None,
            pitch_since_us: None,
        }
    }

    pub(super) fn reset(&mut self) {
        *self = Self::blank();
    }

    /// One tick in the air with the measured roll and pitch [rad]; true when either has been
    /// beyond its limit for its trigger time.
    pub(super) fn update(&mut self, now_us: u64, roll: f32, pitch: f32, p: &FlightParams) -> bool {
        let beyond = |angle: f32, limit_deg: f32| {
            limit_deg > 0.0 && angle.abs() > limit_deg * (core::f32::consts::PI / 180.0)
        };
        let held = |since: &mut Option<u64>, on: bool, ttri_us: u64| {
            if on {
                let t0 = *since.get_or_insert(now_us);
                now_us.saturating_sub(t0) >= ttri_us
            } else {
                *since = None;
                false
            }
        };
        let roll_failed = held(
            &mut self.roll_since_us,
            beyond(roll, p.fd_fail_roll_deg),
            p.fd_fail_roll_ttri_us,
        );
        let pitch_failed = held(
            &mut self.pitch_since_us,
            beyond(pitch, p.fd_fail_pitch_deg),
            p.fd_fail_pitch_ttri_us,
        );
        roll_failed || pitch_failed
    }
}
