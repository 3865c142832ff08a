//! The lag of a delayed fix: the first-order error-state transition from its time to now.

use super::dims::{BA, BG, N, PO, TH, VE};
use super::hrow::HRow;
use super::nominal::Nominal;
use crate::math::{Quat, V3};
use nalgebra::Matrix3;

/// The error-state transition from a fix's time to now, first order: `Phi = I + G` with the
/// blocks of the predict (`dvw`: world specific-force velocity change over the lag).
#[derive(Clone, Copy, Debug)]
pub(super) struct Lag {
    pub(super) dt: f32,
    pub(super) dvw: V3,
    pub(super) rdt: Matrix3<f32>,
}

impl Lag {
    pub(super) const NONE: Lag = Lag {
        dt: 0.0,
        dvw: V3::new(0.0, 0.0, 0.0),
        rdt: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// The lag from `t` to `t_cur`, of a state with velocity `v` and attitude `rq` against
    /// the current state `cur`.
    pub(super) fn between(t: u64, t_cur: u64, cur: &Nominal, v: &V3, rq: &Quat, g: f32) -> Lag {
        let dt = t_cur.saturating_sub(t) as f32 * 1.0e-6;
        Lag {
            dt,
            dvw: cur.v - v + V3::new(0.0, 0.0, g * dt),
            rdt: rq.rot() * dt,
        }
    }

    /// `H Phi^-1`, `Phi^-1 = I - G`: the fix's row expressed in the CURRENT error state
    /// (a position at `t_m` sees `dp - lag dv`, a velocity `dv + [dvw]x dtheta + R lag dba`,
    /// an attitude `dtheta + R lag dbg`).
    pub(super) fn transport(&self, h: &HRow) -> HRow {
        if self.dt <= 0.0 {
            return *h;
        }
        let mut o = *h;
        let sk = crate::math::skew(&self.dvw);
        for a in 0..h.n.min(8) {
            let (c, v) = (h.idx[a], h.val[a]);
            let i = c % 3;
            match c / 3 {
                2 => o.add(VE + i, -self.dt * v),
                1 => {
                    for k in 0..3 {
                        o.add(TH + k, v * sk[(i, k)]);
                        o.add(BA + k, v * self.rdt[(i, k)]);
                    }
                }
                0 => {
                    for k in 0..3 {
                        o.add(BG + k, v * self.rdt[(i, k)]);
                    }
                }
                _ => {}
            }
        }
        o
    }

    /// `Phi^-1 dx`: the current-time correction mapped back to the historical state, so
    /// that re-propagating lands on `dx` now.
    pub(super) fn back(&self, dx: &[f32; N]) -> [f32; N] {
        let mut o = *dx;
        if self.dt <= 0.0 {
            return o;
        }
        let sk = crate::math::skew(&self.dvw);
        for i in 0..3 {
            let mut th = 0.0;
            let mut ve = 0.0;
            for k in 0..3 {
                th += self.rdt[(i, k)] * dx[BG + k];
                ve += sk[(i, k)] * dx[TH + k] + self.rdt[(i, k)] * dx[BA + k];
            }
            o[TH + i] += th;
            o[VE + i] += ve;
            o[PO + i] -= self.dt * dx[VE + i];
        }
        o
    }
}
