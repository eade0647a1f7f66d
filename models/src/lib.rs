//! # sac-models: the model registry
//!
//! The paper's plants with analytic Jacobians, each registered by name with a
//! description (states, controls, units, bounds, physical parameters) and
//! presets that hold the paper's parameters plus the ones it leaves unstated.
//!
//! ```
//! let entry = sac_models::model("cart-pendulum-reduced").unwrap();
//! let preset = entry.preset("paper-1khz").unwrap();
//! let mut sac = entry.controller(&preset).unwrap();
//! let mut out = sac_core::DynOutcome::default();
//! sac.step(0.0, &preset.x0, 0, &mut out).unwrap();
//! assert!(out.j_init > 0.0);
//! ```
//!
//! The registry is the boundary where static sizes end: a caller picks a model
//! by name at run time and gets a `Box<dyn DynController>` and a
//! `Box<dyn DynPlant>`.
//!
//! ## Layout
//! - [`cart_pendulum`], [`two_link`], [`diff_drive`]: the models and their presets.
//! - [`preset`]: the dimension-free parameter record and its flat field view.
//! - `build`: preset → typed `sac-core` objects.

#![deny(missing_docs)]

pub mod bouncing;
mod build;
pub mod cart_pendulum;
pub mod diff_drive;
pub mod preset;
pub mod slip;
pub mod two_link;
pub mod walker;

use std::sync::{Arc, OnceLock};

use sac_core::{DynController, DynModel, DynPlant, Model};

pub use build::{Metric, RegistryModel, controller_with, plant_with, problem_with, square, vector};
pub use preset::{FIELDS, PenaltySpec, Preset, PresetError, ReferenceSpec, TerminalSpec, Value, base_config};

/// One state component.
#[derive(Clone, Debug, PartialEq)]
pub struct StateInfo {
    /// Name.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// Whether tracking errors on it wrap to [-π, π].
    pub angle: bool,
}

/// One control component.
#[derive(Clone, Debug, PartialEq)]
pub struct ControlInfo {
    /// Name.
    pub name: String,
    /// Unit.
    pub unit: String,
    /// The default preset's lower bound.
    pub min: f64,
    /// The default preset's upper bound.
    pub max: f64,
}

/// One physical parameter.
#[derive(Clone, Debug, PartialEq)]
pub struct ParamInfo {
    /// Name (the preset field is `params.<name>`).
    pub name: String,
    /// Unit.
    pub unit: String,
    /// What it is.
    pub description: String,
    /// The default preset's value.
    pub default: f64,
}

/// What a registry entry says about its model.
#[derive(Clone, Debug, PartialEq)]
pub struct ModelInfo {
    /// Registry name.
    pub name: String,
    /// One line on what it is, with its conventions.
    pub description: String,
    /// Whether it has guards and resets.
    pub hybrid: bool,
    /// State components.
    pub states: Vec<StateInfo>,
    /// Control components.
    pub controls: Vec<ControlInfo>,
    /// Physical parameters.
    pub params: Vec<ParamInfo>,
}

type ControllerFn = fn(&Preset) -> Result<Box<dyn DynController>, PresetError>;
type PlantFn = fn(&Preset, &Metric) -> Result<Box<dyn DynPlant>, PresetError>;
type DynModelFn = fn(&Preset) -> Result<Box<dyn DynModel>, PresetError>;

/// Where a registry entry came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Origin {
    /// Compiled into the program.
    BuiltIn,
    /// A model file loaded at start (its path).
    File(String),
    /// Registered over the wire by a client (its id).
    Registered(String),
    /// Sent inline with one session's create request; private to it.
    Inline,
}

impl std::fmt::Display for Origin {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Origin::BuiltIn => f.write_str("built-in"),
            Origin::File(p) => write!(f, "file {p}"),
            Origin::Registered(c) => write!(f, "registered by {c}"),
            Origin::Inline => f.write_str("inline"),
        }
    }
}

/// A model defined at run time (a model file): what the registry needs from it.
/// Built-ins are plain functions; this is the same three operations behind a
/// trait object, so both kinds live in one registry.
pub trait ModelSource: Send + Sync {
    /// All presets; the first is the default.
    fn presets(&self) -> Vec<Preset>;
    /// A controller built from `preset` (validated whole).
    fn controller(&self, preset: &Preset) -> Result<Box<dyn DynController>, PresetError>;
    /// A simulated plant built from `preset`, integrating `metric`.
    fn plant(&self, preset: &Preset, metric: &Metric) -> Result<Box<dyn DynPlant>, PresetError>;
    /// The model's functions with `preset`'s parameters, for tools and tests.
    fn model(&self, preset: &Preset) -> Result<Box<dyn DynModel>, PresetError>;
}

#[derive(Clone)]
enum Source {
    BuiltIn {
        presets: fn() -> Vec<Preset>,
        controller: ControllerFn,
        plant: PlantFn,
        model: DynModelFn,
    },
    Dynamic(Arc<dyn ModelSource>),
}

/// A registered model.
#[derive(Clone)]
pub struct ModelEntry {
    /// Its description.
    pub info: ModelInfo,
    /// Where it came from.
    pub origin: Origin,
    source: Source,
}

impl std::fmt::Debug for ModelEntry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ModelEntry")
            .field("info", &self.info)
            .field("origin", &self.origin)
            .finish_non_exhaustive()
    }
}

impl ModelEntry {
    /// An entry for a model defined at run time.
    pub fn dynamic(info: ModelInfo, origin: Origin, source: Arc<dyn ModelSource>) -> Self {
        ModelEntry {
            info,
            origin,
            source: Source::Dynamic(source),
        }
    }

    /// The same entry with another origin.
    pub fn with_origin(mut self, origin: Origin) -> Self {
        self.origin = origin;
        self
    }

    /// All presets; the first is the default.
    pub fn presets(&self) -> Vec<Preset> {
        match &self.source {
            Source::BuiltIn { presets, .. } => presets(),
            Source::Dynamic(s) => s.presets(),
        }
    }

    /// The preset called `name`.
    pub fn preset(&self, name: &str) -> Result<Preset, PresetError> {
        self.presets()
            .into_iter()
            .find(|p| p.name == name)
            .ok_or_else(|| PresetError::UnknownPreset {
                model: self.info.name.to_string(),
                preset: name.to_string(),
            })
    }

    /// The default preset.
    pub fn default_preset(&self) -> Preset {
        self.presets().remove(0)
    }

    /// A controller built from `preset` (validated whole).
    pub fn controller(&self, preset: &Preset) -> Result<Box<dyn DynController>, PresetError> {
        match &self.source {
            Source::BuiltIn { controller, .. } => controller(preset),
            Source::Dynamic(s) => s.controller(preset),
        }
    }

    /// A simulated plant built from `preset` (its `params.*`, `x0`, `q0`,
    /// `plant.dt`), integrating `metric`.
    pub fn plant(&self, preset: &Preset, metric: &Metric) -> Result<Box<dyn DynPlant>, PresetError> {
        match &self.source {
            Source::BuiltIn { plant, .. } => plant(preset, metric),
            Source::Dynamic(s) => s.plant(preset, metric),
        }
    }

    /// The model's functions (f, g, h, D_x f, guards, resets) with `preset`'s
    /// physical parameters, run-time sized: for tools and tests.
    pub fn model(&self, preset: &Preset) -> Result<Box<dyn DynModel>, PresetError> {
        match &self.source {
            Source::BuiltIn { model, .. } => model(preset),
            Source::Dynamic(s) => s.model(preset),
        }
    }

    /// Resolves an optional preset name and overrides into a preset of this model.
    pub fn resolve(&self, preset: Option<&str>, overrides: &[(String, Value)]) -> Result<Preset, PresetError> {
        let mut p = match preset {
            Some(name) => self.preset(name)?,
            None => self.default_preset(),
        };
        p.apply(overrides)?;
        Ok(p)
    }
}

fn info<P: Model<N, M>, const N: usize, const M: usize>(
    model: &P,
    name: &'static str,
    description: &'static str,
    units: ([&'static str; N], [&'static str; M]),
    default: &Preset,
    params: &[(&'static str, &'static str, &'static str)],
) -> ModelInfo {
    let angles = model.angles();
    ModelInfo {
        name: name.to_string(),
        description: description.to_string(),
        hybrid: P::HYBRID,
        states: model
            .state_names()
            .iter()
            .zip(units.0)
            .zip(angles)
            .map(|((n, u), a)| StateInfo {
                name: n.to_string(),
                unit: u.to_string(),
                angle: a,
            })
            .collect(),
        controls: model
            .control_names()
            .iter()
            .zip(units.1)
            .enumerate()
            .map(|(k, (n, u))| ControlInfo {
                name: n.to_string(),
                unit: u.to_string(),
                min: default.bounds_min[k],
                max: default.bounds_max[k],
            })
            .collect(),
        params: params
            .iter()
            .map(|(n, u, d)| ParamInfo {
                name: n.to_string(),
                unit: u.to_string(),
                description: d.to_string(),
                default: default.param(n),
            })
            .collect(),
    }
}

fn build_registry() -> Vec<ModelEntry> {
    use cart_pendulum::{CartPendulum, CartPendulumReduced};
    use two_link::{Acrobot, Pendubot};
    let cp_params = [("h", "m", "pendulum length"), ("g", "m/s^2", "gravity")];
    let tl_params = [
        ("m1", "kg", "mass of link 1"),
        ("m2", "kg", "mass of link 2"),
        ("l1", "m", "length of link 1"),
        ("l2", "m", "length of link 2 (not in the dynamics)"),
        ("lc1", "m", "base joint to link 1 centre of mass"),
        ("lc2", "m", "elbow to link 2 centre of mass"),
        ("I1", "kg m^2", "inertia of link 1 about its centre of mass"),
        ("I2", "kg m^2", "inertia of link 2 about its centre of mass"),
        ("g", "m/s^2", "gravity"),
    ];
    let cp = CartPendulum {
        length: 2.0,
        gravity: 9.81,
    };
    let cpr = CartPendulumReduced {
        length: 2.0,
        gravity: 9.81,
    };
    let pb = Pendubot(two_link::TwoLink::new(two_link::Actuation::Base, pb_default()));
    let ab = Acrobot(two_link::TwoLink::new(two_link::Actuation::Elbow, pb_default()));
    let dd = diff_drive::DiffDrive;
    let mass = bouncing::BouncingMass {
        gravity: 9.81,
        restitution: 1.0,
    };
    let ball = bouncing::BouncingBall {
        gravity: 9.81,
        restitution: 1.0,
        amplitude: 0.0,
        wavenumber: 0.0,
    };
    let slip = slip::Slip {
        mass: 1.0,
        stiffness: 100.0,
        rest_length: 1.0,
        gravity: 9.81,
        terrain: slip::Stairs {
            steps: 4,
            rise: 0.5,
            run: 0.7,
            sharpness: 75.0,
        },
        scuff: true,
    };
    vec![
        ModelEntry {
            info: info(
                &cp,
                "cart-pendulum",
                "Cart-pendulum of eq. 16 under cart acceleration; theta from upright (0 inverted, pi hanging)",
                (["rad", "rad/s", "m", "m/s"], ["m/s^2"]),
                &cart_pendulum::preset_10hz(),
                &cp_params,
            ),
            origin: Origin::BuiltIn,
            source: Source::BuiltIn {
                presets: || vec![cart_pendulum::preset_10hz()],
                controller: build::controller::<CartPendulum, 4, 1>,
                plant: build::plant::<CartPendulum, 4, 1>,
                model: build::dyn_model::<CartPendulum, 4, 1>,
            },
        },
        ModelEntry {
            info: info(
                &cpr,
                "cart-pendulum-reduced",
                "Pendulum half of eq. 16 (cart states dropped); theta from upright (0 inverted, pi hanging)",
                (["rad", "rad/s"], ["m/s^2"]),
                &cart_pendulum::preset_1khz(),
                &cp_params,
            ),
            origin: Origin::BuiltIn,
            source: Source::BuiltIn {
                presets: || vec![cart_pendulum::preset_1khz(), cart_pendulum::preset_ic()],
                controller: build::controller::<CartPendulumReduced, 2, 1>,
                plant: build::plant::<CartPendulumReduced, 2, 1>,
                model: build::dyn_model::<CartPendulumReduced, 2, 1>,
            },
        },
        ModelEntry {
            info: info(
                &pb,
                "pendubot",
                "Two-link pendulum, torque at the base joint; both angles absolute, each link from upright",
                (["rad", "rad/s", "rad", "rad/s"], ["N m"]),
                &two_link::pendubot_preset(),
                &tl_params,
            ),
            origin: Origin::BuiltIn,
            source: Source::BuiltIn {
                presets: || vec![two_link::pendubot_preset()],
                controller: build::controller::<Pendubot, 4, 1>,
                plant: build::plant::<Pendubot, 4, 1>,
                model: build::dyn_model::<Pendubot, 4, 1>,
            },
        },
        ModelEntry {
            info: info(
                &ab,
                "acrobot",
                "Two-link pendulum, torque at the elbow; both angles absolute, each link from upright",
                (["rad", "rad/s", "rad", "rad/s"], ["N m"]),
                &two_link::acrobot_preset(),
                &tl_params,
            ),
            origin: Origin::BuiltIn,
            source: Source::BuiltIn {
                presets: || vec![two_link::acrobot_preset()],
                controller: build::controller::<Acrobot, 4, 1>,
                plant: build::plant::<Acrobot, 4, 1>,
                model: build::dyn_model::<Acrobot, 4, 1>,
            },
        },
        ModelEntry {
            info: info(
                &dd,
                "diff-drive",
                "Differential-drive (unicycle) robot tracking a time-varying path",
                (["m", "m", "rad"], ["m/s", "rad/s"]),
                &diff_drive::preset_circle(),
                &[],
            ),
            origin: Origin::BuiltIn,
            source: Source::BuiltIn {
                presets: || vec![diff_drive::preset_circle()],
                controller: build::controller::<diff_drive::DiffDrive, 3, 2>,
                plant: build::plant::<diff_drive::DiffDrive, 3, 2>,
                model: build::dyn_model::<diff_drive::DiffDrive, 3, 2>,
            },
        },
        ModelEntry {
            info: info(
                &mass,
                "bouncing-mass",
                "1D point mass in gravity bouncing on z = 0 (hybrid: guard z, reset z_dot -> -e z_dot)",
                (["m", "m/s"], ["m/s^2"]),
                &bouncing::mass_preset(),
                &[("g", "m/s^2", "gravity"), ("e", "", "coefficient of restitution")],
            ),
            origin: Origin::BuiltIn,
            source: Source::BuiltIn {
                presets: || vec![bouncing::mass_preset()],
                controller: build::controller::<bouncing::BouncingMass, 2, 1>,
                plant: build::plant::<bouncing::BouncingMass, 2, 1>,
                model: build::dyn_model::<bouncing::BouncingMass, 2, 1>,
            },
        },
        ModelEntry {
            info: info(
                &ball,
                "bouncing-ball",
                "2D ball in gravity bouncing on the floor z = A cos(kx) (hybrid: reflection about the floor normal)",
                (["m", "m", "m/s", "m/s"], ["m/s^2", "m/s^2"]),
                &bouncing::ball_up_preset(),
                &[
                    ("g", "m/s^2", "gravity"),
                    ("e", "", "coefficient of restitution"),
                    ("amplitude", "m", "floor amplitude A (0: flat)"),
                    ("wavenumber", "rad/m", "floor wavenumber k"),
                ],
            ),
            origin: Origin::BuiltIn,
            source: Source::BuiltIn {
                presets: || {
                    vec![
                        bouncing::ball_up_preset(),
                        bouncing::ball_down_preset(),
                        bouncing::ball_wavy_preset(),
                    ]
                },
                controller: build::controller::<bouncing::BouncingBall, 4, 2>,
                plant: build::plant::<bouncing::BouncingBall, 4, 2>,
                model: build::dyn_model::<bouncing::BouncingBall, 4, 2>,
            },
        },
        ModelEntry {
            info: info(
                &walker::Walker {
                    mass: 80.0,
                    stiffness: 14000.0,
                    rest_length: 1.0,
                    gravity: 9.81,
                    swing_angle: 0.0,
                },
                "walker",
                "Geyer's double-spring biped (hybrid: left stance q=0 / double q=1 / right stance q=2; alpha from the ground ahead)",
                (["m", "m/s", "m", "m/s", "m", "m", "rad"], ["rad/s", "m/s^2"]),
                &walker::paper_preset(),
                &[
                    ("m", "kg", "body mass"),
                    ("k", "N/m", "leg stiffness"),
                    ("l0", "m", "leg rest length"),
                    ("g", "m/s^2", "gravity"),
                    (
                        "swing_angle",
                        "rad",
                        "swing angle after liftoff (0: the lifted leg's angle with the ground)",
                    ),
                ],
            ),
            origin: Origin::BuiltIn,
            source: Source::BuiltIn {
                presets: || vec![walker::walk_preset(), walker::paper_preset()],
                controller: build::controller::<walker::Walker, 7, 2>,
                plant: build::plant::<walker::Walker, 7, 2>,
                model: build::dyn_model::<walker::Walker, 7, 2>,
            },
        },
        ModelEntry {
            info: info(
                &slip,
                "slip",
                "3D spring-loaded inverted pendulum over logistic stairs (hybrid: stance q=0, flight q=1, scuff q=2; eq. 44-47)",
                (["m", "m/s", "m", "m/s", "m", "m/s", "m", "m"], ["m/s", "m/s", "N"]),
                &slip::stairs_preset(),
                &[
                    ("m", "kg", "body mass"),
                    ("k", "N/m", "leg stiffness"),
                    ("l0", "m", "leg rest length"),
                    ("g", "m/s^2", "gravity"),
                    ("steps", "", "number of stairs (0: flat floor)"),
                    ("rise", "m", "height of each stair"),
                    ("run", "m", "depth of each stair"),
                    ("sharpness", "1/m", "logistic sharpness of the stair edges"),
                    (
                        "scuff",
                        "",
                        "1: a third location where the toe slides along the terrain instead of chattering; 0: the paper's two",
                    ),
                ],
            ),
            origin: Origin::BuiltIn,
            source: Source::BuiltIn {
                presets: || vec![slip::stairs_preset(), slip::paper_preset(), slip::flat_preset()],
                controller: build::controller::<slip::Slip, 8, 3>,
                plant: build::plant::<slip::Slip, 8, 3>,
                model: build::dyn_model::<slip::Slip, 8, 3>,
            },
        },
    ]
}

fn pb_default() -> two_link::TwoLinkParams {
    two_link::TwoLinkParams {
        m1: 1.0,
        m2: 1.0,
        l1: 1.0,
        lc1: 0.5,
        lc2: 0.5,
        i1: 0.1,
        i2: 0.1,
        g: 9.81,
    }
}

/// Every registered model.
pub fn models() -> &'static [ModelEntry] {
    static REGISTRY: OnceLock<Vec<ModelEntry>> = OnceLock::new();
    REGISTRY.get_or_init(build_registry)
}

/// The model called `name`.
pub fn model(name: &str) -> Result<&'static ModelEntry, PresetError> {
    models()
        .iter()
        .find(|m| m.info.name == name)
        .ok_or_else(|| PresetError::UnknownModel(name.to_string()))
}

/// Resolves a model name, an optional preset name and overrides into a preset.
pub fn resolve(
    model_name: &str,
    preset: Option<&str>,
    overrides: &[(String, Value)],
) -> Result<(&'static ModelEntry, Preset), PresetError> {
    let entry = model(model_name)?;
    Ok((entry, entry.resolve(preset, overrides)?))
}
