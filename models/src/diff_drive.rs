//! A differential-drive (unicycle) robot tracking a time-varying path, the
//! trajectory-tracking case of the paper's footnote 8.
//!
//! State (x, y, θ): position [m] and heading [rad, wrapped in errors].
//! Control (v, ω): forward speed [m/s] and turn rate [rad/s].
//! ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω.

use std::f64::consts::PI;
use std::sync::Arc;

use sac_core::{
    Alpha, ApplyWindow, Fallback, LineSearch, Location, Matrix, Model, Reference, SacConfig, TimeSearch, Vector,
};

use crate::build::RegistryModel;
use crate::preset::{Preset, PresetError, ReferenceSpec, base_config};

/// The unicycle kinematics.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct DiffDrive;

impl Model<3, 2> for DiffDrive {
    #[inline]
    fn affine(&self, _t: f64, _q: Location, x: &Vector<3>) -> (Vector<3>, Matrix<3, 2>) {
        let (s, c) = x[2].sin_cos();
        (Vector::<3>::zeros(), Matrix::<3, 2>::new(c, 0.0, s, 0.0, 0.0, 1.0))
    }
    #[inline]
    fn affine_jacobian(
        &self,
        _t: f64,
        _q: Location,
        x: &Vector<3>,
        u: &Vector<2>,
    ) -> (Vector<3>, Matrix<3, 2>, Matrix<3, 3>) {
        let (s, c) = x[2].sin_cos();
        let h = Matrix::<3, 2>::new(c, 0.0, s, 0.0, 0.0, 1.0);
        let a = Matrix::<3, 3>::new(0.0, 0.0, -u[0] * s, 0.0, 0.0, u[0] * c, 0.0, 0.0, 0.0);
        (Vector::<3>::zeros(), h, a)
    }
    #[inline]
    fn jacobian(&self, _t: f64, _q: Location, x: &Vector<3>, u: &Vector<2>) -> Matrix<3, 3> {
        let (s, c) = x[2].sin_cos();
        Matrix::<3, 3>::new(0.0, 0.0, -u[0] * s, 0.0, 0.0, u[0] * c, 0.0, 0.0, 0.0)
    }
    fn state_names(&self) -> [&'static str; 3] {
        ["x", "y", "heading"]
    }
    fn control_names(&self) -> [&'static str; 2] {
        ["v", "omega"]
    }
    fn angles(&self) -> [bool; 3] {
        [false, false, true]
    }
}

/// A circle of radius r traversed counter-clockwise at speed v from angle 0,
/// centred at (cx, cy): x_d(t) = (cx + r cos ωt, cy + r sin ωt, ωt + π/2), ω = v/r.
pub fn circle(r: f64, v: f64, cx: f64, cy: f64) -> Reference<3> {
    let w = v / r;
    Reference::Function(Arc::new(move |t: f64| {
        let a = w * t;
        Vector::<3>::new(cx + r * a.cos(), cy + r * a.sin(), a + PI / 2.0)
    }))
}

impl crate::build::FromPreset<3, 2> for DiffDrive {
    fn from_preset(_p: &Preset) -> Result<Self, PresetError> {
        Ok(DiffDrive)
    }
}

impl RegistryModel<3, 2> for DiffDrive {
    fn path(&self, name: &str, params: &[f64]) -> Result<Reference<3>, PresetError> {
        match name {
            "circle" => {
                let [r, v, cx, cy] = params else {
                    return Err(PresetError::Dimension {
                        key: "reference.params".into(),
                        expected: "4 (radius, speed, cx, cy)".into(),
                        got: params.len(),
                    });
                };
                if !(r.is_finite() && *r > 0.0 && v.is_finite() && cx.is_finite() && cy.is_finite()) {
                    return Err(PresetError::BadValue {
                        key: "reference.params".into(),
                        reason: "radius must be positive and everything finite".into(),
                    });
                }
                Ok(circle(*r, *v, *cx, *cy))
            }
            other => Err(PresetError::BadValue {
                key: "reference".into(),
                reason: format!("diff-drive paths are \"circle\", got {other:?}"),
            }),
        }
    }
}

/// Tracking a 1 m circle at 0.5 m/s from the centre, facing +x, at 20 Hz.
/// Nothing here is in the paper (it leaves the case out for space); the
/// weights were chosen so the tracking error settles within a few seconds.
pub(crate) fn preset_circle() -> Preset {
    Preset {
        name: "circle".into(),
        description: "footnote 8: track a 1 m circle at 0.5 m/s (weights ours)".into(),
        params: vec![],
        sac: SacConfig {
            horizon: 1.0,
            dt: 0.02,
            sample_time: 0.05,
            t_calc: 0.0,
            alpha: Alpha::Relative(-10.0),
            time_search: TimeSearch::Off,
            // Whole actions: cut to one sample, the duty-cycled speed lags the path.
            apply: ApplyWindow::Full,
            line_search: LineSearch {
                dt_init: 0.2,
                omega: 0.5,
                k_max: 5,
                dj_min: 0.0,
                dj_min_frac: 0.0,
                fallback: Fallback::LastIfNoWorse,
            },
            ..base_config()
        },
        q: vec![20.0, 20.0, 2.0],
        p1: vec![5.0, 5.0, 0.5],
        r: vec![0.1, 0.1],
        barriers: vec![],
        penalty: None,
        reference: ReferenceSpec::Path("circle".into(), vec![1.0, 0.5, 0.0, 0.0]),
        goal: vec![0.0; 3],
        bounds_min: vec![-1.0, -2.0],
        bounds_max: vec![1.0, 2.0],
        terminal: None,
        x0: vec![0.0, 0.0, 0.0],
        q0: 0,
        plant_dt: 0.005,
    }
}
