//! The battery monitor, as PX4's `battery` library: the power module's voltage and current in,
//! the remaining charge out (from the load-compensated cell voltage, linear between
//! `BAT1_V_EMPTY` and `BAT1_V_CHARGED`; from the consumed charge too when `BAT1_CAPACITY` is
//! set), and a warning level against `BAT_LOW_THR`, `BAT_CRIT_THR`, `BAT_EMERGEN_THR` that only
//! rises (PX4 never lowers it while powered: a sagging pack recovers its voltage at rest).

use crate::control::clampf;
pub use crate::flight::BatteryWarning;

/// The battery parameters (PX4's names).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatterySettings {
    /// `BAT1_N_CELLS`. PX4 default 3.
    pub cells: u32,
    /// `BAT1_V_EMPTY` [V per cell]. PX4 default 3.6.
    pub v_empty: f32,
    /// `BAT1_V_CHARGED` [V per cell]. PX4 default 4.05.
    pub v_charged: f32,
    /// `BAT1_R_INTERNAL` [Ohm per cell] for the load compensation (PX4's -1, an online estimate,
    /// is not implemented: 0 turns the compensation off). Default 0.005.
    pub r_internal: f32,
    /// `BAT1_CAPACITY` [mAh]; -1: unknown, the charge comes from the voltage only.
    pub capacity_mah: f32,
    /// `BAT_LOW_THR`, `BAT_CRIT_THR`, `BAT_EMERGEN_THR` (fractions). PX4 0.15, 0.07, 0.05.
    pub low_thr: f32,
    pub crit_thr: f32,
    pub emergen_thr: f32,
}

impl Default for BatterySettings {
    fn default() -> Self {
        BatterySettings {
            cells: 3,
            v_empty: 3.6,
            v_charged: 4.05,
            r_internal: 0.005,
            capacity_mah: -1.0,
            low_thr: 0.15,
            crit_thr: 0.07,
            emergen_thr: 0.05,
        }
    }
}

/// What the monitor knows.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BatteryState {
    /// Filtered terminal voltage [V] and current [A].
    pub voltage_v: f32,
    pub current_a: f32,
    /// Charge drawn since the first sample [mAh].
    pub consumed_mah: f32,
    /// Remaining charge (0..1).
    pub remaining: f32,
    /// Seconds left at the mean current, when the capacity is known.
    pub time_remaining_s: Option<f32>,
    pub warning: BatteryWarning,
}

/// The monitor: one battery, fed by [`BatteryMonitor::push`].
#[derive(Clone, Copy, Debug, Default)]
pub struct BatteryMonitor {
    state: Option<BatteryState>,
    last_us: u64,
    /// Low-passed current for the time-remaining estimate [A].
    mean_current: f32,
}

/// Time constant of the voltage and current filters [s] (PX4 filters the voltage with about 1 s).
const FILTER_S: f32 = 1.0;

impl BatteryMonitor {
    pub fn state(&self) -> Option<&BatteryState> {
        self.state.as_ref()
    }

    /// One sample at `t_us`; a non-finite or negative voltage, or a sample not after the last, is
    /// ignored (false).
    pub fn push(&mut self, t_us: u64, voltage: f32, current: f32, p: &BatterySettings) -> bool {
        if !(voltage.is_finite() && voltage >= 0.0 && current.is_finite()) {
            return false;
        }
        let (v, i, consumed, dt) = match self.state {
            None => (voltage, current, 0.0, 0.0),
            Some(s) => {
                if t_us <= self.last_us {
                    return false;
                }
                let dt = ((t_us - self.last_us) as f32 * 1e-6).min(1.0);
                let a = dt / (FILTER_S + dt);
                (
                    s.voltage_v + (voltage - s.voltage_v) * a,
                    s.current_a + (current - s.current_a) * a,
                    s.consumed_mah + current.max(0.0) * dt / 3.6,
                    dt,
                )
            }
        };
        self.last_us = t_us;
        let cells = p.cells.max(1) as f32;
        let cell = (v + i.max(0.0) * p.r_internal.max(0.0) * cells) / cells;
        let span = (p.v_charged - p.v_empty).max(0.01);
        let mut remaining = clampf((cell - p.v_empty) / span, 0.0, 1.0);
        let mut time_remaining_s = None;
        if p.capacity_mah > 0.0 {
            // The lower of the two estimates: the voltage one reads high under no load.
            let by_charge = clampf(1.0 - consumed / p.capacity_mah, 0.0, 1.0);
            remaining = remaining.min(by_charge);
            self.mean_current += (i - self.mean_current) * (dt / (10.0 + dt));
            if self.state.is_none() {
                self.mean_current = i;
            }
            if self.mean_current > 0.1 {
                time_remaining_s = Some(remaining * p.capacity_mah * 3.6 / self.mean_current);
            }
        }
        let level = if remaining <= p.emergen_thr {
            BatteryWarning::Emergency
        } else if remaining <= p.crit_thr {
            BatteryWarning::Critical
        } else if remaining <= p.low_thr {
            BatteryWarning::Low
        } else {
            BatteryWarning::None
        };
        let warning = self.state.map_or(level, |s| s.warning.max(level));
        self.state = Some(BatteryState {
            voltage_v: v,
            current_a: i,
            consumed_mah: consumed,
            remaining,
            time_remaining_s,
            warning,
        });
        true
    }
}

/// One power-module sample to `battery`, its warning level to `flight` (the node's fields, apart
/// so a frame handler can feed them while it holds the outbox).
pub(super) fn feed(
    battery: &mut BatteryMonitor,
    flight: &mut crate::flight::FlightManager,
    settings: &BatterySettings,
    now_us: u64,
    (voltage, current): (f32, f32),
    failed: bool,
) -> bool {
    // `failed`: an injected battery failure, the pack reads empty (PX4's battery simulator's
    // "battery empty"), empty as the monitor sees it (the load compensation adds back `I R`);
    // a NaN stays a NaN, refused below.
    let voltage = if failed && voltage.is_finite() {
        let cells = settings.cells.max(1) as f32;
        (cells * settings.v_empty - current.max(0.0) * settings.r_internal.max(0.0) * cells)
            .max(0.0)
    } else {
        voltage
    };
    let ok = battery.push(now_us, voltage, current, settings);
    if let Some(b) = battery.state() {
        flight.set_battery_warning(b.warning);
    }
    ok
}
