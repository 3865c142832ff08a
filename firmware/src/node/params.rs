//! The parameter protocol: PARAM_REQUEST_LIST (answered a few values per tick),
//! PARAM_REQUEST_READ and PARAM_SET over the table of [`crate::params`].

use super::outbox::Outbox;
use crate::link::Frame;
use crate::params::{self, ParamError, ParamKind, Settings, PARAMS};
use smh_dialect::smh::{
    MavParamError, MavParamType, MavSeverity, PARAM_ERROR_DATA, PARAM_REQUEST_LIST_DATA,
    PARAM_REQUEST_READ_DATA, PARAM_SET_DATA, PARAM_VALUE_DATA,
};
use smh_dialect::MessageData;

/// PARAM_VALUE messages sent per tick while answering PARAM_REQUEST_LIST.
const PARAMS_PER_TICK: usize = 8;

/// The parameter table, through one function that is not generic: read directly in the
/// methods of `Node<Q>` (generic, instantiated in the crate that picks `Q`), the `PARAMS`
/// constant is emitted again in that crate (2.1 KB of flash per copy).
#[inline(never)]
pub(crate) fn param_table() -> &'static [params::ParamDef] {
    PARAMS
}

/// The parameter protocol's state: where a running listing is.
#[derive(Clone, Copy, Debug, Default)]
pub(super) struct ParamProtocol {
    /// Next parameter index to send for PARAM_REQUEST_LIST, if a listing is running.
    cursor: Option<usize>,
}

impl ParamProtocol {
    pub(super) const fn new() -> Self {
        ParamProtocol { cursor: None }
    }

    /// Handles a PARAM_* frame; true when `settings` changed (the node applies them).
    pub(super) fn handle(&mut self, f: &Frame, out: &mut Outbox, settings: &mut Settings) -> bool {
        match f.msg_id {
            PARAM_REQUEST_LIST_DATA::ID => {
                if let Some(m) = f.decode::<PARAM_REQUEST_LIST_DATA>() {
                    if out.for_us(m.target_system, m.target_component) {
                        self.cursor = Some(0);
                    }
                }
                false
            }
            PARAM_REQUEST_READ_DATA::ID => {
                if let Some(m) = f.decode::<PARAM_REQUEST_READ_DATA>() {
                    if out.for_us(m.target_system, m.target_component) {
                        read(&m, f, out, settings);
                    }
                }
                false
            }
            PARAM_SET_DATA::ID => match f.decode::<PARAM_SET_DATA>() {
                Some(m) if out.for_us(m.target_system, m.target_component) => {
                    set(&m, f, out, settings)
                }
                _ => false,
            },
            _ => false,
        }
    }

    /// Once per tick: the next values of a running listing.
    pub(super) fn send_batch(&mut self, out: &mut Outbox, settings: &Settings) {
        let Some(start) = self.cursor else {
            return;
        };
        let end = (start + PARAMS_PER_TICK).min(PARAMS.len());
        for i in start..end {
            send_value(out, settings, i);
        }
        self.cursor = if end >= PARAMS.len() { None } else { Some(end) };
    }
}

fn read(m: &PARAM_REQUEST_READ_DATA, f: &Frame, out: &mut Outbox, settings: &Settings) {
    let index = if m.param_index >= 0 {
        Some(m.param_index as usize).filter(|i| *i < PARAMS.len())
    } else {
        params::find(&m.param_id[..])
    };
    match index {
        Some(i) => send_value(out, settings, i),
        None => send_error(
            out,
            &m.param_id[..],
            m.param_index,
            MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
            f,
        ),
    }
}

/// PARAM_SET: the new value echoed, or PARAM_ERROR and the unchanged value; true if changed.
fn set(m: &PARAM_SET_DATA, f: &Frame, out: &mut Outbox, settings: &mut Settings) -> bool {
    let Some(index) = params::find(&m.param_id[..]) else {
        out.stats.params_rejected = out.stats.params_rejected.wrapping_add(1);
        send_error(
            out,
            &m.param_id[..],
            -1,
            MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
            f,
        );
        return false;
    };
    match settings.set(index, m.param_value, m.param_type as u8) {
        Ok(_) => {
            // PX4 broadcasts the new value on every link: the queue goes to all of them.
            // Queued before the change is applied, as the value it reports is already set.
            send_value(out, settings, index);
            true
        }
        Err(e) => {
            out.stats.params_rejected = out.stats.params_rejected.wrapping_add(1);
            let error = match e {
                ParamError::UnknownName => MavParamError::MAV_PARAM_ERROR_DOES_NOT_EXIST,
                ParamError::WrongType => MavParamError::MAV_PARAM_ERROR_TYPE_MISMATCH,
                _ => MavParamError::MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE,
            };
            send_error(out, &m.param_id[..], index as i16, error, f);
            // The unchanged value, so a client waiting for an echo sees the refusal.
            send_value(out, settings, index);
            out.status_text(MavSeverity::MAV_SEVERITY_WARNING, "Parameter value refused");
            false
        }
    }
}

fn value_msg(settings: &Settings, index: usize) -> Option<PARAM_VALUE_DATA> {
    let def = param_table().get(index)?;
    let value = settings.get(index)?;
    let mut id = [0u8; 16];
    id[..def.name.len()].copy_from_slice(def.name.as_bytes());
    Some(PARAM_VALUE_DATA {
        param_value: params::to_wire(def, value),
        param_count: PARAMS.len() as u16,
        param_index: index as u16,
        param_id: id.into(),
        param_type: param_type(def.kind),
    })
}

fn send_value(out: &mut Outbox, settings: &Settings, index: usize) {
    if let Some(m) = value_msg(settings, index) {
        out.push(&m);
    }
}

fn send_error(out: &mut Outbox, name: &[u8], index: i16, error: MavParamError, f: &Frame) {
    let mut id = [0u8; 16];
    let n = name.len().min(16);
    id[..n].copy_from_slice(&name[..n]);
    out.push(&PARAM_ERROR_DATA {
        param_index: index,
        target_system: f.sysid,
        target_component: f.compid,
        param_id: id.into(),
        error,
    });
}

fn param_type(kind: ParamKind) -> MavParamType {
    match kind {
        ParamKind::Real => MavParamType::MAV_PARAM_TYPE_REAL32,
        ParamKind::Int => MavParamType::MAV_PARAM_TYPE_INT32,
    }
}
