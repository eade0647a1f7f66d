//! Tests of the wire format: round trips, golden bytes, strictness, and the
//! agreement of docs/protocol.md with the code.

mod docs;
mod golden;
mod roundtrip;
mod strict;

use crate::*;

/// The example state of the documentation (cart-pole, 4 states).
pub(crate) fn golden_state() -> StateMsg {
    StateMsg {
        seq: 42,
        t: 2.5,
        x: vec![0.25, -0.5, 3.0, 1.5],
        q: 0,
    }
}

/// The example action of the documentation, answering [`golden_state`].
pub(crate) fn golden_action() -> ActionMsg {
    ActionMsg {
        seq: 42,
        t0: 2.5,
        status: ActionStatus::Applied,
        u: vec![-3.5],
        tau: 2.5625,
        lambda: 0.0625,
        tau_m: 2.5625,
        j_init: 12.5,
        j_pred: 11.75,
        dj_dlambda: -24.0,
        t_calc: 0.015625,
        compute_us: 850,
    }
}

/// An action of the terminal controller: NaN costs.
pub(crate) fn terminal_action() -> ActionMsg {
    ActionMsg {
        seq: 43,
        t0: 2.5625,
        status: ActionStatus::Terminal,
        u: vec![1.25],
        tau: 2.59375,
        lambda: 0.0625,
        tau_m: f64::NAN,
        j_init: f64::NAN,
        j_pred: f64::NAN,
        dj_dlambda: f64::NAN,
        t_calc: 0.015625,
        compute_us: 12,
    }
}

/// Lower-case hex of `bytes`, no separators.
pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
