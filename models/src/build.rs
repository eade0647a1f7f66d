//! Turning a dimension-free [`Preset`] into statically sized `sac-core` objects,
//! and erasing their types for the registry.

use std::sync::Arc;

use sac_core::{
    Bounds, Cost, DynController, DynPlant, Matrix, Model, Plant, PlantConfig, Problem, Reference, Sac, SacConfig,
    TerminalController, Vector,
};

use crate::preset::{Preset, PresetError, ReferenceSpec};

/// A model the registry can build controllers and plants of: a `sac-core`
/// model plus the named extra costs and reference paths a preset may ask for.
pub trait RegistryModel<const N: usize, const M: usize>: Model<N, M> + Clone + 'static {
    /// A named extra running cost with its parameters, if the model defines one.
    fn penalty(&self, name: &str, _params: &[f64]) -> Result<sac_core::Penalty<N>, PresetError> {
        Err(PresetError::BadValue {
            key: "cost.penalty".into(),
            reason: format!("this model has no penalty {name:?}"),
        })
    }

    /// A named reference path with its parameters, if the model defines one.
    fn path(&self, name: &str, _params: &[f64]) -> Result<Reference<N>, PresetError> {
        Err(PresetError::BadValue {
            key: "reference".into(),
            reason: format!("this model has no path {name:?}"),
        })
    }
}

/// A compiled-in model, made from a preset's physical parameters.
pub(crate) trait FromPreset<const N: usize, const M: usize>: RegistryModel<N, M> {
    /// The model with the preset's physical parameters (each checked).
    fn from_preset(p: &Preset) -> Result<Self, PresetError>;
}

/// The metric a simulated plant integrates: ∫ ½(eᵀQe + uᵀRu) dt toward the goal.
/// Empty lists mean "the preset's own Q and R".
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Metric {
    /// Q: n or n² entries, or empty.
    pub q: Vec<f64>,
    /// R: m or m² entries, or empty.
    pub r: Vec<f64>,
}

/// A D×D matrix from D (diagonal) or D² (row-major) finite entries, errors naming `key`.
pub fn square<const D: usize>(key: &str, v: &[f64]) -> Result<Matrix<D, D>, PresetError> {
    check_finite(key, v)?;
    if v.len() == D {
        Ok(Matrix::<D, D>::from_diagonal(&Vector::<D>::from_column_slice(v)))
    } else if v.len() == D * D {
        Ok(Matrix::<D, D>::from_row_slice(v))
    } else {
        Err(PresetError::Dimension {
            key: key.into(),
            expected: format!("{D} (diagonal) or {}", D * D),
            got: v.len(),
        })
    }
}

/// A D-vector from exactly D entries, errors naming `key`.
pub fn vector<const D: usize>(key: &str, v: &[f64]) -> Result<Vector<D>, PresetError> {
    if v.len() != D {
        return Err(PresetError::Dimension {
            key: key.into(),
            expected: D.to_string(),
            got: v.len(),
        });
    }
    Ok(Vector::<D>::from_column_slice(v))
}

fn check_finite(key: &str, v: &[f64]) -> Result<(), PresetError> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(PresetError::BadValue {
            key: key.into(),
            reason: "entries must be finite".into(),
        })
    }
}

/// Checks that a physical parameter is finite and positive.
pub(crate) fn positive(p: &Preset, name: &str) -> Result<f64, PresetError> {
    let v = p.param(name);
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(PresetError::BadValue {
            key: format!("params.{name}"),
            reason: format!("must be finite and positive, got {v}"),
        })
    }
}

fn cost<P: RegistryModel<N, M>, const N: usize, const M: usize>(
    model: &P,
    p: &Preset,
    q: &[f64],
    r: &[f64],
) -> Result<Cost<N, M>, PresetError> {
    let goal = vector::<N>("goal", &p.goal)?;
    check_finite("goal", &p.goal)?;
    let reference = match &p.reference {
        ReferenceSpec::Constant => Reference::Constant(goal),
        ReferenceSpec::Samples(flat) => {
            if flat.is_empty() || flat.len() % (N + 1) != 0 {
                return Err(PresetError::Dimension {
                    key: "reference.samples".into(),
                    expected: format!("a multiple of {} (t then the state)", N + 1),
                    got: flat.len(),
                });
            }
            check_finite("reference.samples", flat)?;
            let samples: Vec<(f64, Vector<N>)> = flat
                .chunks(N + 1)
                .map(|c| (c[0], Vector::<N>::from_column_slice(&c[1..])))
                .collect();
            Reference::Samples(Arc::from(samples))
        }
        ReferenceSpec::Path(name, params) => model.path(name, params)?,
    };
    Ok(Cost {
        q: square::<N>("cost.q", q)?,
        barriers: p.barriers.clone(),
        p1: square::<N>("cost.p1", &p.p1)?,
        r: square::<M>("cost.r", r)?,
        reference,
        penalty: match &p.penalty {
            Some(spec) => {
                check_finite("cost.penalty_params", &spec.params)?;
                Some(model.penalty(&spec.name, &spec.params)?)
            }
            None => None,
        },
        angles: model.angles(),
        q_diag: None,
    })
}

/// The typed problem of `model` (already holding the preset's physical
/// parameters) and the preset's configuration, fully validated.
pub fn problem_with<P: RegistryModel<N, M>, const N: usize, const M: usize>(
    model: P,
    p: &Preset,
) -> Result<(Problem<P, N, M>, SacConfig), PresetError> {
    let cost = cost(&model, p, &p.q, &p.r)?;
    let bounds = Bounds {
        min: vector::<M>("bounds.min", &p.bounds_min)?,
        max: vector::<M>("bounds.max", &p.bounds_max)?,
    };
    let terminal = match &p.terminal {
        None => None,
        Some(t) => {
            if t.gain.len() != M * N {
                return Err(PresetError::Dimension {
                    key: "terminal.gain".into(),
                    expected: (M * N).to_string(),
                    got: t.gain.len(),
                });
            }
            check_finite("terminal.gain", &t.gain)?;
            Some(TerminalController {
                gain: Matrix::<M, N>::from_row_slice(&t.gain),
                enter: vector::<N>("terminal.enter", &t.enter)?,
                exit: vector::<N>("terminal.exit", &t.exit)?,
            })
        }
    };
    let problem = Problem {
        model,
        cost,
        bounds,
        terminal,
    };
    p.sac.validate()?;
    problem.validate(&p.sac)?;
    if p.x0.len() != N {
        return Err(PresetError::Dimension {
            key: "x0".into(),
            expected: N.to_string(),
            got: p.x0.len(),
        });
    }
    Ok((problem, p.sac))
}

pub(crate) fn controller<P: FromPreset<N, M>, const N: usize, const M: usize>(
    p: &Preset,
) -> Result<Box<dyn DynController>, PresetError> {
    controller_with(P::from_preset(p)?, p)
}

/// A type-erased controller of `model` (holding the preset's physical
/// parameters) configured by the rest of `p`.
pub fn controller_with<P: RegistryModel<N, M>, const N: usize, const M: usize>(
    model: P,
    p: &Preset,
) -> Result<Box<dyn DynController>, PresetError> {
    let (problem, config) = problem_with::<P, N, M>(model, p)?;
    Ok(Box::new(Sac::new(problem, config)?))
}

pub(crate) fn dyn_model<P: FromPreset<N, M>, const N: usize, const M: usize>(
    p: &Preset,
) -> Result<Box<dyn sac_core::DynModel>, PresetError> {
    Ok(Box::new(sac_core::ErasedModel::<P, N, M>(P::from_preset(p)?)))
}

pub(crate) fn plant<P: FromPreset<N, M>, const N: usize, const M: usize>(
    p: &Preset,
    metric: &Metric,
) -> Result<Box<dyn DynPlant>, PresetError> {
    plant_with(P::from_preset(p)?, p, metric)
}

/// A type-erased simulated plant of `model` from `p` (its `x0`, `q0`,
/// `plant.dt`), integrating `metric`.
pub fn plant_with<P: RegistryModel<N, M>, const N: usize, const M: usize>(
    model: P,
    p: &Preset,
    metric: &Metric,
) -> Result<Box<dyn DynPlant>, PresetError> {
    let q = if metric.q.is_empty() { &p.q } else { &metric.q };
    let r = if metric.r.is_empty() { &p.r } else { &metric.r };
    let mut m = cost(&model, p, q, r)?;
    m.barriers.clear();
    m.penalty = None;
    let x0 = vector::<N>("x0", &p.x0)?;
    check_finite("x0", &p.x0)?;
    if !(p.plant_dt.is_finite() && p.plant_dt > 0.0) {
        return Err(PresetError::BadValue {
            key: "plant.dt".into(),
            reason: "must be finite and positive".into(),
        });
    }
    if p.q0 as usize >= model.locations() {
        return Err(PresetError::BadValue {
            key: "q0".into(),
            reason: format!("the model has {} locations", model.locations()),
        });
    }
    let config = PlantConfig {
        dt: p.plant_dt,
        metric: m,
        max_events: 10_000,
    };
    Ok(Box::new(Plant::new(model, config, 0.0, x0, p.q0)))
}
