//! The typed layer: a compiled [`Program`] specialized to one preset's
//! parameters ([`Bound`]: register tapes) behind `sac-core`'s `Model` trait,
//! so every part of the controller (hybrid events, the adjoint's jump,
//! terminal LQR, saturation) runs on a file model unchanged.
//!
//! Sizes are static inside `sac-core`; a file's (n, m) is known only at run
//! time, so [`entry`] dispatches to one instantiation per supported pair
//! (n = 1..=12, m = 1..=4).

use std::sync::{Arc, OnceLock};

use sac_core::{Location, Matrix, Model, Penalty, Reference, Vector};
use sac_models::{
    ControlInfo, Metric, ModelEntry, ModelInfo, ModelSource, Origin, ParamInfo, Preset, PresetError, RegistryModel,
    StateInfo,
};

use crate::compile::Program;
use crate::error::ModelError;
use crate::eval::{Backend, Job, Layout, Program as Code};
use crate::format::PathKind;
use crate::graph::{Graph, Id, TooLarge};

/// The control of functions that do not take one (g and h, guards, resets):
/// zeros, as many as any model has, read by no node.
const NO_U: &[f64] = &[0.0; crate::compile::MAX_CONTROLS];

/// One location's tapes.
#[derive(Debug)]
struct LocationTapes {
    dynamics: Code,
    affine: Code,
    jacobian: Code,
    affine_jacobian: Code,
    guards: Vec<GuardTapes>,
}

#[derive(Debug)]
struct GuardTapes {
    phi: Code,
    grad: Code,
    /// Ω then the branch conditions.
    reset: Code,
    reset_jac: Code,
    to: u16,
    branches: Vec<u16>,
}

/// Specialized programs kept for reuse, newest last (a few: a model's
/// sessions use a handful of parameter sets).
#[derive(Debug, Default)]
pub struct BoundCache(std::sync::Mutex<Vec<Cached>>);

/// One cached specialization: its backend, parameter bits and programs.
type Cached = (Backend, Vec<u64>, Arc<Bound>);

/// How many parameter sets a program keeps compiled.
const BOUND_CACHE: usize = 8;

/// A program specialized to parameter values: its programs.
///
/// With [`Backend::Tiered`] (the default when the JIT is built) the tapes
/// are built at once, so a session can step within a millisecond or so of its
/// create, and native code is compiled on a background thread and swapped
/// in when ready. Both compute the same bits (the JIT's tests compare them
/// on every built-in), so the switch changes no action, only the speed.
#[derive(Debug)]
pub struct Bound {
    /// The programs built before `Bound` returned.
    first: Vec<LocationTapes>,
    /// Native code that replaced them (tiered only; set once, by the
    /// thread that compiled it).
    native: Arc<OnceLock<Vec<LocationTapes>>>,
}

/// What the programs are built from: the specialized graph, where each
/// function's outputs are in it, and the guards' targets.
#[derive(Debug)]
struct Specialized {
    graph: Graph,
    map: Vec<Id>,
    n: usize,
    m: usize,
    /// Per location, per guard: its default target and branch targets.
    guards: Vec<Vec<(u16, Vec<u16>)>>,
}

impl Specialized {
    /// Every program of every location with `backend` (`Jit`: one native
    /// module for them all; `Tape`: tapes).
    fn build(&self, backend: Backend) -> Vec<LocationTapes> {
        let (n, m, map) = (self.n, self.m, &self.map);
        let layout = Layout::model(n, m);
        // `map` in the order `with_backend` filled its roots: per location
        // f, g, h, D_x f (so g, h, D_x f are one contiguous run), then per
        // guard φ, ∇φ, Ω, the branch conditions, D_x Ω.
        let mut jobs: Vec<(usize, usize, Vec<usize>)> = Vec::new();
        let mut at = 0;
        for guards in &self.guards {
            let (f, g, jac) = (at, at + n, at + 2 * n + n * m);
            at = jac + n * n;
            jobs.push((f, n, vec![n]));
            jobs.push((g, n + n * m, vec![n, n * m]));
            jobs.push((jac, n * n, vec![n * n]));
            jobs.push((g, n + n * m + n * n, vec![n, n * m, n * n]));
            for (_, branches) in guards {
                let nb = branches.len();
                jobs.push((at, 1, vec![1]));
                jobs.push((at + 1, n, vec![n]));
                jobs.push((at + 1 + n, n + nb, vec![n, nb]));
                jobs.push((at + 1 + 2 * n + nb, n * n, vec![n * n]));
                at += 1 + 2 * n + nb + n * n;
            }
        }
        let job_list: Vec<Job<'_>> = jobs
            .iter()
            .map(|(start, len, parts)| Job {
                outputs: &map[*start..start + len],
                parts,
            })
            .collect();
        // One program per job, in the jobs' order.
        let mut p = Code::compile_batch(&self.graph, &job_list, layout, backend).into_iter();
        let mut next = move || p.next();
        let mut locations = Vec::new();
        for guards in &self.guards {
            let (Some(dynamics), Some(affine), Some(jacobian), Some(affine_jacobian)) =
                (next(), next(), next(), next())
            else {
                break;
            };
            let mut tapes = Vec::new();
            for (to, branches) in guards {
                let (Some(phi), Some(grad), Some(reset), Some(reset_jac)) = (next(), next(), next(), next()) else {
                    break;
                };
                tapes.push(GuardTapes {
                    phi,
                    grad,
                    reset,
                    reset_jac,
                    to: *to,
                    branches: branches.clone(),
                });
            }
            locations.push(LocationTapes {
                dynamics,
                affine,
                jacobian,
                affine_jacobian,
                guards: tapes,
            });
        }
        for l in &locations {
            reserve(l);
        }
        locations
    }
}

/// Makes the first evaluations on this thread allocation-free.
fn reserve(l: &LocationTapes) {
    l.affine_jacobian.reserve();
    for g in &l.guards {
        g.reset.reserve();
        g.reset_jac.reserve();
    }
}

impl Bound {
    /// Specializes `program` to `params` (the model's parameters in file order).
    pub fn new(program: &Program, params: &[f64]) -> Result<Bound, TooLarge> {
        Self::with_backend(program, params, Backend::default_for_build())
    }

    /// The program specialized to `params` with `backend`, from the
    /// program's cache when these exact values were bound before.
    pub fn cached(program: &Program, params: &[f64], backend: Backend) -> Result<Arc<Bound>, TooLarge> {
        let key: Vec<u64> = params.iter().map(|v| v.to_bits()).collect();
        let lock = || program.bound_cache.0.lock().unwrap_or_else(|e| e.into_inner());
        if let Some((_, _, b)) = lock().iter().find(|(bk, k, _)| *bk == backend && *k == key) {
            return Ok(b.clone());
        }
        // Compiled outside the lock: two sessions binding at once both compile.
        let b = Arc::new(Self::with_backend(program, params, backend)?);
        let mut cache = lock();
        if cache.len() >= BOUND_CACHE {
            cache.remove(0);
        }
        cache.push((backend, key, b.clone()));
        Ok(b)
    }

    /// [`Bound::new`] with a chosen backend (the bench compares them).
    pub fn with_backend(program: &Program, params: &[f64], backend: Backend) -> Result<Bound, TooLarge> {
        let mut roots: Vec<Id> = Vec::new();
        let mut guards = Vec::new();
        for l in &program.locations {
            roots.extend(&l.f);
            roots.extend(&l.g);
            roots.extend(&l.h);
            roots.extend(&l.jac);
            for g in &l.guards {
                roots.push(g.phi);
                roots.extend(&g.grad);
                roots.extend(&g.reset);
                roots.extend(g.branches.iter().map(|b| b.0));
                roots.extend(&g.reset_jac);
            }
            guards.push(
                l.guards
                    .iter()
                    .map(|g| (g.to, g.branches.iter().map(|b| b.1).collect()))
                    .collect(),
            );
        }
        let mut graph = Graph::with_limit(crate::compile::MAX_NODES);
        let map = program.graph.specialize(&roots, params, &mut graph)?;
        let spec = Specialized {
            graph,
            map,
            n: program.n,
            m: program.m,
            guards,
        };
        let first = spec.build(if backend == Backend::Jit {
            Backend::Jit
        } else {
            Backend::Tape
        });
        let native = Arc::new(OnceLock::new());
        if backend == Backend::Tiered {
            // Compiled off the caller's thread, so a create returns in the
            // tapes' time; set when done (the Bound may be gone by then: the
            // code is then dropped with this thread's handle).
            let slot = native.clone();
            let spawned = std::thread::Builder::new().name("sac-jit".into()).spawn(move || {
                let code = spec.build(Backend::Jit);
                if code.first().is_some_and(|l| l.dynamics.is_native()) {
                    let _ = slot.set(code);
                }
            });
            // No thread (resource limits): the tapes stay, which is correct.
            drop(spawned);
        }
        Ok(Bound { first, native })
    }

    /// The programs in use: the native ones once they are ready.
    #[inline(always)]
    fn locations(&self) -> &[LocationTapes] {
        self.native.get().unwrap_or(&self.first)
    }

    /// Whether native code is in use (tiered: once the background compile
    /// finished; `Jit`: from the start, where Cranelift compiled it).
    pub fn is_native(&self) -> bool {
        self.locations().first().is_some_and(|l| l.dynamics.is_native())
    }

    /// Waits up to `limit` for a tiered bind's native code (for tests and
    /// benchmarks that measure it); whether it is in use.
    pub fn wait_native(&self, limit: std::time::Duration) -> bool {
        let start = std::time::Instant::now();
        while !self.is_native() && start.elapsed() < limit {
            std::thread::sleep(std::time::Duration::from_micros(200));
        }
        self.is_native()
    }

    /// Size of location `q`'s g, h and D_x f program, and its unit (for `sac model check`).
    pub fn flow_size(&self, q: usize) -> (usize, &'static str) {
        self.locations().get(q).map_or((0, ""), |l| l.affine_jacobian.size())
    }
}

fn bad(key: &str, reason: String) -> PresetError {
    PresetError::BadValue {
        key: key.into(),
        reason,
    }
}

fn too_large(key: &str) -> impl Fn(TooLarge) -> PresetError + '_ {
    move |_| bad(key, "the specialized expressions exceed the node limit".into())
}

/// The parameter values of `p` in the program's order, each checked finite.
pub fn param_values(program: &Program, p: &Preset) -> Result<Vec<f64>, PresetError> {
    program
        .doc
        .params
        .iter()
        .map(|d| {
            let v = p.param(&d.name);
            if v.is_finite() {
                Ok(v)
            } else {
                Err(bad(&format!("params.{}", d.name), format!("must be finite, got {v}")))
            }
        })
        .collect()
}

/// A model file's model with a preset's parameters: `sac-core`'s `Model`.
#[derive(Clone, Debug)]
pub struct FileModel<const N: usize, const M: usize> {
    program: Arc<Program>,
    params: Vec<f64>,
    bound: Arc<Bound>,
}

impl<const N: usize, const M: usize> FileModel<N, M> {
    /// The model of `program` with `preset`'s parameters.
    pub fn bind(program: &Arc<Program>, preset: &Preset) -> Result<Self, PresetError> {
        Self::bind_with(program, preset, Backend::default_for_build())
    }

    /// [`FileModel::bind`] with a chosen backend.
    pub fn bind_with(program: &Arc<Program>, preset: &Preset, backend: Backend) -> Result<Self, PresetError> {
        debug_assert!(program.n == N && program.m == M);
        let params = param_values(program, preset)?;
        let bound = Bound::cached(program, &params, backend).map_err(too_large("params"))?;
        bound.locations().iter().for_each(reserve);
        Ok(FileModel {
            program: program.clone(),
            params,
            bound,
        })
    }

    /// The specialized programs this model runs (to wait for a tiered
    /// bind's native code, or ask whether it is in use).
    pub fn bound(&self) -> &Bound {
        &self.bound
    }

    #[inline(always)]
    fn location(&self, q: Location) -> &LocationTapes {
        // Locations are checked where they enter (q0, resets); clamp rather than panic.
        let l = self.bound.locations();
        &l[(q as usize).min(l.len() - 1)]
    }
}

impl<const N: usize, const M: usize> Model<N, M> for FileModel<N, M> {
    // One instantiation per (n, m) serves smooth and hybrid files alike: a
    // smooth file has no guards, so the rollouts' event check is a loop over
    // none (a few ns a step beside a tape or JIT evaluation). A second,
    // smooth-only instantiation per pair was half of this crate's build.
    const HYBRID: bool = true;

    #[inline]
    fn affine(&self, t: f64, q: Location, x: &Vector<N>) -> (Vector<N>, Matrix<N, M>) {
        let mut g = Vector::<N>::zeros();
        let mut h = Matrix::<N, M>::zeros();
        self.location(q)
            .affine
            .eval_xut(x.as_slice(), NO_U, t, &mut [g.as_mut_slice(), h.as_mut_slice()]);
        (g, h)
    }

    #[inline]
    fn jacobian(&self, t: f64, q: Location, x: &Vector<N>, u: &Vector<M>) -> Matrix<N, N> {
        let mut a = Matrix::<N, N>::zeros();
        self.location(q)
            .jacobian
            .eval_xut(x.as_slice(), u.as_slice(), t, &mut [a.as_mut_slice()]);
        a
    }

    #[inline]
    fn affine_jacobian(
        &self,
        t: f64,
        q: Location,
        x: &Vector<N>,
        u: &Vector<M>,
    ) -> (Vector<N>, Matrix<N, M>, Matrix<N, N>) {
        let mut g = Vector::<N>::zeros();
        let mut h = Matrix::<N, M>::zeros();
        let mut a = Matrix::<N, N>::zeros();
        self.location(q).affine_jacobian.eval_xut(
            x.as_slice(),
            u.as_slice(),
            t,
            &mut [g.as_mut_slice(), h.as_mut_slice(), a.as_mut_slice()],
        );
        (g, h, a)
    }

    #[inline]
    fn dynamics(&self, t: f64, q: Location, x: &Vector<N>, u: &Vector<M>) -> Vector<N> {
        let mut f = Vector::<N>::zeros();
        self.location(q)
            .dynamics
            .eval_xut(x.as_slice(), u.as_slice(), t, &mut [f.as_mut_slice()]);
        f
    }

    fn state_names(&self) -> [&str; N] {
        std::array::from_fn(|i| self.program.doc.states[i].name.as_str())
    }

    fn control_names(&self) -> [&str; M] {
        std::array::from_fn(|k| self.program.doc.controls[k].name.as_str())
    }

    fn angles(&self) -> [bool; N] {
        std::array::from_fn(|i| self.program.doc.states[i].angle)
    }

    fn locations(&self) -> usize {
        self.bound.locations().len()
    }

    #[inline]
    fn guard_count(&self, q: Location) -> usize {
        self.location(q).guards.len()
    }

    #[inline]
    fn guard(&self, t: f64, q: Location, k: usize, x: &Vector<N>) -> f64 {
        let Some(g) = self.location(q).guards.get(k) else {
            return f64::INFINITY;
        };
        let mut v = [0.0];
        g.phi.eval_xut(x.as_slice(), NO_U, t, &mut [&mut v]);
        v[0]
    }

    fn guard_gradient(&self, t: f64, q: Location, k: usize, x: &Vector<N>) -> Vector<N> {
        let mut d = Vector::<N>::zeros();
        if let Some(g) = self.location(q).guards.get(k) {
            g.grad.eval_xut(x.as_slice(), NO_U, t, &mut [d.as_mut_slice()]);
        }
        d
    }

    fn reset(&self, t: f64, q: Location, k: usize, x: &Vector<N>) -> (Location, Vector<N>) {
        let Some(g) = self.location(q).guards.get(k) else {
            return (q, *x);
        };
        let mut next = Vector::<N>::zeros();
        // The compiler allows at most MAX_BRANCHES conditions.
        let mut conds = [0.0; crate::compile::MAX_BRANCHES];
        let nb = g.branches.len().min(crate::compile::MAX_BRANCHES);
        g.reset
            .eval_xut(x.as_slice(), NO_U, t, &mut [next.as_mut_slice(), &mut conds[..nb]]);
        let to = (0..nb).find(|&b| conds[b] > 0.0).map_or(g.to, |b| g.branches[b]);
        (to, next)
    }

    fn reset_jacobian(&self, t: f64, q: Location, k: usize, x: &Vector<N>) -> Matrix<N, N> {
        let mut d = Matrix::<N, N>::identity();
        if let Some(g) = self.location(q).guards.get(k) {
            g.reset_jac.eval_xut(x.as_slice(), NO_U, t, &mut [d.as_mut_slice()]);
        }
        d
    }
}

impl<const N: usize, const M: usize> FileModel<N, M> {
    /// A tape of `roots` with the model's parameters and `extra` after them.
    fn extra_tape(&self, key: &str, roots: &[Id], extra: &[f64], parts: &[usize]) -> Result<Code, PresetError> {
        let mut values = self.params.clone();
        values.extend_from_slice(extra);
        let mut s = Graph::with_limit(crate::compile::MAX_NODES);
        let ids = self
            .program
            .graph
            .specialize(roots, &values, &mut s)
            .map_err(too_large(key))?;
        let job = Job { outputs: &ids, parts };
        let tape = Code::compile_batch(&s, &[job], Layout::model(N, M), Backend::default_for_build())
            .pop()
            .ok_or_else(|| bad(key, "no program compiled".into()))?;
        tape.reserve();
        Ok(tape)
    }
}

fn check_count(key: &str, names: &[String], params: &[f64]) -> Result<(), PresetError> {
    if params.len() != names.len() {
        return Err(PresetError::Dimension {
            key: key.into(),
            expected: format!("{} ({})", names.len(), names.join(", ")),
            got: params.len(),
        });
    }
    if params.iter().any(|v| !v.is_finite()) {
        return Err(bad(key, "must be finite".into()));
    }
    Ok(())
}

impl<const N: usize, const M: usize> RegistryModel<N, M> for FileModel<N, M> {
    fn penalty(&self, name: &str, params: &[f64]) -> Result<Penalty<N>, PresetError> {
        let Some(p) = self.program.penalties.iter().find(|p| p.name == name) else {
            let known: Vec<&str> = self.program.penalties.iter().map(|p| p.name.as_str()).collect();
            return Err(bad(
                "cost.penalty",
                format!("this model's penalties are {known:?}, got {name:?}"),
            ));
        };
        check_count("cost.penalty_params", &p.params, params)?;
        let roots: Vec<Id> = std::iter::once(p.value).chain(p.grad.iter().copied()).collect();
        let tape = self.extra_tape("cost.penalty", &roots, params, &[1, N])?;
        Ok(Penalty(Arc::new(move |x: &Vector<N>| {
            let mut v = [0.0];
            let mut g = Vector::<N>::zeros();
            tape.eval_xut(x.as_slice(), NO_U, 0.0, &mut [&mut v, g.as_mut_slice()]);
            (v[0], g)
        })))
    }

    fn path(&self, name: &str, params: &[f64]) -> Result<Reference<N>, PresetError> {
        let Some(p) = self.program.paths.iter().find(|p| p.name == name) else {
            let known: Vec<&str> = self.program.paths.iter().map(|p| p.name.as_str()).collect();
            return Err(bad(
                "reference",
                format!("this model's paths are {known:?}, got {name:?}"),
            ));
        };
        check_count("reference.params", &p.params, params)?;
        // A path of time alone has no Jacobian to compute.
        let (roots, parts): (Vec<Id>, &[usize]) = match p.kind {
            PathKind::Time => (p.x.clone(), &[N]),
            PathKind::State | PathKind::Held => (p.x.iter().chain(&p.jac).copied().collect(), &[N, N * N]),
        };
        let tape = self.extra_tape("reference", &roots, params, parts)?;
        let eval = move |t: f64, x: &Vector<N>| {
            let mut xd = Vector::<N>::zeros();
            let mut d = Matrix::<N, N>::zeros();
            tape.eval_xut(x.as_slice(), NO_U, t, &mut [xd.as_mut_slice(), d.as_mut_slice()]);
            (xd, d)
        };
        Ok(match p.kind {
            PathKind::Time => Reference::Function(Arc::new(move |t| eval(t, &Vector::<N>::zeros()).0)),
            PathKind::State => Reference::OfState(Arc::new(eval)),
            PathKind::Held => Reference::Held {
                law: Arc::new(eval),
                value: Vector::<N>::zeros(),
            },
        })
    }
}

/// What the registry holds for a file model of n = N, m = M.
struct FileSource<const N: usize, const M: usize> {
    backend: Backend,
    program: Arc<Program>,
    presets: Vec<Preset>,
}

impl<const N: usize, const M: usize> ModelSource for FileSource<N, M> {
    fn presets(&self) -> Vec<Preset> {
        self.presets.clone()
    }

    fn controller(&self, preset: &Preset) -> Result<Box<dyn sac_core::DynController>, PresetError> {
        sac_models::controller_with(
            FileModel::<N, M>::bind_with(&self.program, preset, self.backend)?,
            preset,
        )
    }

    fn plant(&self, preset: &Preset, metric: &Metric) -> Result<Box<dyn sac_core::DynPlant>, PresetError> {
        sac_models::plant_with(
            FileModel::<N, M>::bind_with(&self.program, preset, self.backend)?,
            preset,
            metric,
        )
    }

    fn model(&self, preset: &Preset) -> Result<Box<dyn sac_core::DynModel>, PresetError> {
        Ok(Box::new(sac_core::ErasedModel::<_, N, M>(
            FileModel::<N, M>::bind_with(&self.program, preset, self.backend)?,
        )))
    }
}

/// The registry's description of a program.
pub fn info(program: &Program) -> ModelInfo {
    let d = &program.doc;
    ModelInfo {
        name: d.name.clone(),
        description: d.description.clone(),
        hybrid: program.hybrid,
        states: d
            .states
            .iter()
            .map(|s| StateInfo {
                name: s.name.clone(),
                unit: s.unit.clone(),
                angle: s.angle,
            })
            .collect(),
        controls: d
            .controls
            .iter()
            .map(|c| ControlInfo {
                name: c.name.clone(),
                unit: c.unit.clone(),
                min: c.min,
                max: c.max,
            })
            .collect(),
        params: d
            .params
            .iter()
            .map(|p| ParamInfo {
                name: p.name.clone(),
                unit: p.unit.clone(),
                description: p.description.clone(),
                default: p.default,
            })
            .collect(),
    }
}

fn typed_entry<const N: usize, const M: usize>(
    program: Arc<Program>,
    origin: Origin,
    backend: Backend,
) -> Result<ModelEntry, ModelError> {
    let mut presets = Vec::new();
    for spec in &program.presets {
        let mut p = spec.preset.clone();
        let fail = |error| ModelError::Preset {
            preset: p.name.clone(),
            error,
        };
        if spec.lqr {
            let model = FileModel::<N, M>::bind(&program, &p).map_err(fail)?;
            let goal = sac_models::vector::<N>("goal", &p.goal).map_err(fail)?;
            let q = sac_models::square::<N>("cost.q", &p.q).map_err(fail)?;
            let r = sac_models::square::<M>("cost.r", &p.r).map_err(fail)?;
            let (a, b) = sac_core::lqr::linearize(&model, 0.0, p.q0, &goal, &Vector::<M>::zeros());
            let (k, _) = sac_core::lqr::lqr(&a, &b, &q, &r).map_err(|e| {
                fail(PresetError::BadValue {
                    key: "terminal.gain".into(),
                    reason: format!("no LQR gain from the linearization at the goal: {e}"),
                })
            })?;
            let t = p.terminal.get_or_insert_with(|| sac_models::TerminalSpec {
                gain: vec![],
                enter: vec![],
                exit: vec![],
            });
            // Row-major m × n.
            t.gain = (0..M)
                .flat_map(|i| (0..N).map(move |j| (i, j)))
                .map(|(i, j)| k[(i, j)])
                .collect();
        }
        // Validated whole: every preset must build a controller and a plant.
        let fail = |error| ModelError::Preset {
            preset: p.name.clone(),
            error,
        };
        let model = FileModel::<N, M>::bind(&program, &p).map_err(fail)?;
        sac_models::controller_with(model.clone(), &p).map_err(fail)?;
        sac_models::plant_with(model, &p, &Metric::default()).map_err(fail)?;
        presets.push(p);
    }
    Ok(ModelEntry::dynamic(
        info(&program),
        origin,
        Arc::new(FileSource::<N, M> {
            program,
            presets,
            backend,
        }),
    ))
}

#[cfg(not(test))]
macro_rules! dispatch {
    ($n:expr, $m:expr, $f:ident($($arg:expr),*)) => {
        match ($n, $m) {
            (1, 1) => $f::<1, 1>($($arg),*),
            (1, 2) => $f::<1, 2>($($arg),*),
            (1, 3) => $f::<1, 3>($($arg),*),
            (1, 4) => $f::<1, 4>($($arg),*),
            (2, 1) => $f::<2, 1>($($arg),*),
            (2, 2) => $f::<2, 2>($($arg),*),
            (2, 3) => $f::<2, 3>($($arg),*),
            (2, 4) => $f::<2, 4>($($arg),*),
            (3, 1) => $f::<3, 1>($($arg),*),
            (3, 2) => $f::<3, 2>($($arg),*),
            (3, 3) => $f::<3, 3>($($arg),*),
            (3, 4) => $f::<3, 4>($($arg),*),
            (4, 1) => $f::<4, 1>($($arg),*),
            (4, 2) => $f::<4, 2>($($arg),*),
            (4, 3) => $f::<4, 3>($($arg),*),
            (4, 4) => $f::<4, 4>($($arg),*),
            (5, 1) => $f::<5, 1>($($arg),*),
            (5, 2) => $f::<5, 2>($($arg),*),
            (5, 3) => $f::<5, 3>($($arg),*),
            (5, 4) => $f::<5, 4>($($arg),*),
            (6, 1) => $f::<6, 1>($($arg),*),
            (6, 2) => $f::<6, 2>($($arg),*),
            (6, 3) => $f::<6, 3>($($arg),*),
            (6, 4) => $f::<6, 4>($($arg),*),
            (7, 1) => $f::<7, 1>($($arg),*),
            (7, 2) => $f::<7, 2>($($arg),*),
            (7, 3) => $f::<7, 3>($($arg),*),
            (7, 4) => $f::<7, 4>($($arg),*),
            (8, 1) => $f::<8, 1>($($arg),*),
            (8, 2) => $f::<8, 2>($($arg),*),
            (8, 3) => $f::<8, 3>($($arg),*),
            (8, 4) => $f::<8, 4>($($arg),*),
            (9, 1) => $f::<9, 1>($($arg),*),
            (9, 2) => $f::<9, 2>($($arg),*),
            (9, 3) => $f::<9, 3>($($arg),*),
            (9, 4) => $f::<9, 4>($($arg),*),
            (10, 1) => $f::<10, 1>($($arg),*),
            (10, 2) => $f::<10, 2>($($arg),*),
            (10, 3) => $f::<10, 3>($($arg),*),
            (10, 4) => $f::<10, 4>($($arg),*),
            (11, 1) => $f::<11, 1>($($arg),*),
            (11, 2) => $f::<11, 2>($($arg),*),
            (11, 3) => $f::<11, 3>($($arg),*),
            (11, 4) => $f::<11, 4>($($arg),*),
            (12, 1) => $f::<12, 1>($($arg),*),
            (12, 2) => $f::<12, 2>($($arg),*),
            (12, 3) => $f::<12, 3>($($arg),*),
            (12, 4) => $f::<12, 4>($($arg),*),
            (n, m) => Err(ModelError::TooLarge {
                at: crate::error::At { path: "states".into(), pos: None },
                message: format!("{n} states and {m} controls: supported are 1 to 12 states and 1 to 4 controls"),
            }),
        }
    };
}

// The crate's own unit tests (expr, graph, tape, jit) never build a model, and
// the 48 instantiations above are most of this crate's compile time: their test
// harness gets one. Everything that builds models (tests/, the other crates)
// links the full library.
#[cfg(test)]
macro_rules! dispatch {
    ($n:expr, $m:expr, $f:ident($($arg:expr),*)) => {
        match ($n, $m) {
            (2, 1) => $f::<2, 1>($($arg),*),
            (n, m) => Err(ModelError::TooLarge {
                at: crate::error::At { path: "states".into(), pos: None },
                message: format!("{n} states and {m} controls: this unit-test build has (2, 1) only"),
            }),
        }
    };
}

/// The registry entry of a compiled program: every preset built once
/// (validated whole), LQR gains computed.
pub fn entry(program: Arc<Program>, origin: Origin) -> Result<ModelEntry, ModelError> {
    entry_with(program, origin, Backend::default_for_build())
}

/// [`entry`] whose controllers evaluate with `backend`.
pub fn entry_with(program: Arc<Program>, origin: Origin, backend: Backend) -> Result<ModelEntry, ModelError> {
    let (n, m) = (program.n, program.m);
    dispatch!(n, m, typed_entry(program, origin, backend))
}
