//! The control core of the swash mass helicopter: the per-tick maths that `smh-firmware`
//! re-exports (`smh_firmware::{control, model, trajectory, trig}`). See `smh-firmware`'s crate
//! documentation and `docs/model.md`.
//!
//! - [`model`]: parameters, `J(l)`, `I_dag = E^T J E` and its derivative, `Mc`; generic over the
//!   float type so the f64 simulator integrates exactly the model the f32 controller inverts.
//! - [`control`]: the per-tick cascaded PD+ / IDA-PBC controller with the robust PI loop.
//! - [`trajectory`]: reference generators (hold, quintic rest-to-rest, scenario B's curve).
//! - [`trig`]: f32 sine and cosine for the single-precision FPU.
#![no_std]
#![forbid(unsafe_code)]

pub mod control;
pub mod model;
pub mod trajectory;
pub mod trig;
