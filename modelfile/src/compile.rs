//! From a model file's text to a [`Program`]: the document read, every
//! expression parsed and resolved, definitions ordered (cycles refused),
//! functions inlined, controls checked to enter affinely, and the Jacobians
//! D_x f, D_x Φ, D_x Ω and the penalties' gradients derived symbolically, all
//! in one hash-consed graph so that f and its derivatives share their
//! subexpressions.

use std::collections::HashMap;
use std::sync::Arc;

use sac_models::{Preset, ReferenceSpec, Value};

use crate::error::{At, ModelError, Pos, nearest};
use crate::expr::{self, Ast, AstKind, BinOp};
use crate::format::{Document, DynamicsDoc, Expr, FieldValue, Ordered, PathKind};
use crate::graph::{Bin, Graph, Id, TooLarge, Un};

/// Longest model file accepted, in bytes.
pub const MAX_FILE_BYTES: usize = 256 * 1024;
/// Most states (the controllers are compiled for n = 1..=12).
pub const MAX_STATES: usize = 12;
/// Most controls (m = 1..=4).
pub const MAX_CONTROLS: usize = 4;
/// Most parameters.
pub const MAX_PARAMS: usize = 256;
/// Most definitions (global and per location together).
pub const MAX_DEFS: usize = 1024;
/// Most functions.
pub const MAX_FUNCTIONS: usize = 64;
/// Deepest nesting of function calls inside function bodies.
pub const MAX_CALL_DEPTH: usize = 8;
/// Most locations.
pub const MAX_LOCATIONS: usize = 16;
/// Most guards per location.
pub const MAX_GUARDS: usize = 16;
/// Most presets.
pub const MAX_PRESETS: usize = 64;
/// Most branches of one guard.
pub const MAX_BRANCHES: usize = 16;
/// Most nodes of the derived graph (values and derivatives together).
pub const MAX_NODES: usize = 200_000;
/// Most expression nodes lowered, counting every inlined call again: bounds
/// the compile time of a file that nests functions exponentially.
pub const MAX_LOWERED: usize = 1_000_000;

/// A guard and its reset, compiled.
#[derive(Clone, Debug)]
pub struct GuardProgram {
    /// Name.
    pub name: String,
    /// Φ.
    pub phi: Id,
    /// D_x Φ (n).
    pub grad: Vec<Id>,
    /// Ω (n).
    pub reset: Vec<Id>,
    /// D_x Ω, column-major (n·n).
    pub reset_jac: Vec<Id>,
    /// The default target location.
    pub to: u16,
    /// Alternative targets: (condition, location), first positive wins.
    pub branches: Vec<(Id, u16)>,
}

/// One location's flow, compiled.
#[derive(Clone, Debug)]
pub struct LocationProgram {
    /// Name.
    pub name: String,
    /// f (n).
    pub f: Vec<Id>,
    /// g (n).
    pub g: Vec<Id>,
    /// h, column-major (n·m).
    pub h: Vec<Id>,
    /// D_x f, column-major (n·n).
    pub jac: Vec<Id>,
    /// Guards leaving the location.
    pub guards: Vec<GuardProgram>,
}

/// A penalty, compiled (its own parameters are the program's parameters
/// `params.len()..`).
#[derive(Clone, Debug)]
pub struct PenaltyProgram {
    /// Name.
    pub name: String,
    /// Parameter names.
    pub params: Vec<String>,
    /// p(x).
    pub value: Id,
    /// D_x p (n).
    pub grad: Vec<Id>,
}

/// A path, compiled.
#[derive(Clone, Debug)]
pub struct PathProgram {
    /// Name.
    pub name: String,
    /// Parameter names.
    pub params: Vec<String>,
    /// Kind.
    pub kind: PathKind,
    /// x_d (n).
    pub x: Vec<Id>,
    /// D_x x_d, column-major (n·n).
    pub jac: Vec<Id>,
}

/// A compiled model file: everything a controller is specialized from.
#[derive(Debug)]
pub struct Program {
    /// The document as read.
    pub doc: Document,
    /// The file's text.
    pub text: Arc<str>,
    /// n.
    pub n: usize,
    /// m.
    pub m: usize,
    /// Whether the model has locations with guards.
    pub hybrid: bool,
    /// The graph every output lives in (parameters symbolic).
    pub graph: Graph,
    /// Locations (one, unnamed "flow", for a smooth model).
    pub locations: Vec<LocationProgram>,
    /// Penalties.
    pub penalties: Vec<PenaltyProgram>,
    /// Paths.
    pub paths: Vec<PathProgram>,
    /// The presets, in order, with `terminal.gain = "lqr"` still to compute.
    pub presets: Vec<PresetSpec>,
    /// Programs already specialized, by backend and parameter values: most
    /// sessions of a model share a preset's parameters, so they share one
    /// compiled set of programs (see `model::Bound::cached`).
    pub bound_cache: crate::model::BoundCache,
}

/// A preset before its LQR gain is computed.
#[derive(Clone, Debug)]
pub struct PresetSpec {
    /// The preset (its terminal gain empty when `lqr`).
    pub preset: Preset,
    /// Whether `terminal.gain` is "lqr": computed from the linearization at
    /// the goal (u = 0, location q0) with the preset's Q and R.
    pub lqr: bool,
}

/// Compiles a model file.
pub fn compile(text: &str) -> Result<Program, ModelError> {
    if text.len() > MAX_FILE_BYTES {
        return Err(ModelError::TooLarge {
            at: at_root(),
            message: format!("the file is {} bytes, at most {MAX_FILE_BYTES}", text.len()),
        });
    }
    let doc: Document = json5::from_str(text).map_err(json_error)?;
    Compiler::new(text, doc).run()
}

fn at_root() -> At {
    At {
        path: "(file)".into(),
        pos: None,
    }
}

fn json_error(e: json5::Error) -> ModelError {
    let json5::Error::Message { msg, location } = e;
    let pos = location.map(|l| Pos {
        line: l.line,
        column: l.column,
    });
    let at = At {
        path: "(file)".into(),
        pos,
    };
    // pest's messages for bad syntax start with the position arrow.
    if msg.contains("-->") || msg.contains("expected") && pos.is_some() && !msg.contains("field") {
        ModelError::Syntax {
            at,
            message: msg.lines().last().unwrap_or(&msg).trim().to_string(),
        }
    } else {
        ModelError::Schema { at, message: msg }
    }
}

/// Finds where `needle` is in `text` when it occurs exactly once, offset by
/// `offset` bytes into it: the position of an expression's error.
fn locate(text: &str, needle: &str, offset: usize) -> Option<Pos> {
    if needle.is_empty() {
        return None;
    }
    let first = text.find(needle)?;
    if text[first + 1..].contains(needle) {
        return None;
    }
    let at = first + offset.min(needle.len());
    let line = text[..at].matches('\n').count() + 1;
    let col = text[..at].rsplit('\n').next().map(|l| l.chars().count()).unwrap_or(0) + 1;
    Some(Pos { line, column: col })
}

const FUNCS1: &[(&str, Un)] = &[
    ("sin", Un::Sin),
    ("cos", Un::Cos),
    ("tan", Un::Tan),
    ("asin", Un::Asin),
    ("acos", Un::Acos),
    ("atan", Un::Atan),
    ("sinh", Un::Sinh),
    ("cosh", Un::Cosh),
    ("tanh", Un::Tanh),
    ("exp", Un::Exp),
    ("ln", Un::Ln),
    ("log", Un::Ln),
    ("sqrt", Un::Sqrt),
    ("abs", Un::Abs),
    ("sign", Un::Sign),
];
const FUNCS2: &[(&str, Bin)] = &[
    ("atan2", Bin::Atan2),
    ("min", Bin::Min),
    ("max", Bin::Max),
    ("pow", Bin::Pow),
];
/// Functions taking other counts of arguments.
const FUNCS_OTHER: &[&str] = &["if", "clamp", "hypot"];
/// Names an expression may use without declaring them.
const RESERVED: &[&str] = &["t", "pi"];

fn is_ident(s: &str) -> bool {
    let mut c = s.chars();
    c.next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_') && c.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

fn builtin_function(name: &str) -> bool {
    FUNCS1.iter().any(|(n, _)| *n == name) || FUNCS2.iter().any(|(n, _)| *n == name) || FUNCS_OTHER.contains(&name)
}

/// What a name resolves to.
#[derive(Clone, Copy)]
enum Sym {
    Node(Id),
}

struct Compiler<'t> {
    text: &'t str,
    doc: Document,
    g: Graph,
    n: usize,
    m: usize,
    /// Global names: states, controls, t, params (and later global defs).
    globals: HashMap<String, Sym>,
    functions: HashMap<String, (Vec<String>, Ast, String)>,
    lowered: usize,
}

/// The scope an expression is read in.
struct Scope<'s> {
    /// Innermost first: function arguments, then location definitions.
    layers: Vec<&'s HashMap<String, Sym>>,
    /// Whether globals (states, controls, definitions) are visible: not in
    /// function bodies, which see only their arguments and the parameters.
    globals: bool,
    /// Local parameter names (a penalty's or path's), mapped to parameter ids.
    local_params: &'s HashMap<String, Sym>,
    call_depth: usize,
}

fn mk(path: &str) -> At {
    At {
        path: path.to_string(),
        pos: None,
    }
}

impl<'t> Compiler<'t> {
    fn new(text: &'t str, doc: Document) -> Self {
        Compiler {
            text,
            n: doc.states.len(),
            m: doc.controls.len(),
            doc,
            g: Graph::with_limit(MAX_NODES),
            globals: HashMap::new(),
            functions: HashMap::new(),
            lowered: 0,
        }
    }

    fn at(&self, path: &str, expr: &str, offset: usize) -> At {
        At {
            path: path.to_string(),
            pos: locate(self.text, expr, offset),
        }
    }

    fn too_large(&self, path: &str) -> impl Fn(TooLarge) -> ModelError + '_ {
        let path = path.to_string();
        move |_| ModelError::TooLarge {
            at: mk(&path),
            message: format!("the derived expressions exceed {MAX_NODES} nodes"),
        }
    }

    fn declare(&mut self, path: &str, name: &str, sym: Sym) -> Result<(), ModelError> {
        if !is_ident(name) {
            return Err(ModelError::Invalid {
                at: self.at(path, name, 0),
                message: format!("{name:?} is not a name: letters, digits and _, not starting with a digit"),
            });
        }
        if RESERVED.contains(&name) || builtin_function(name) || self.functions.contains_key(name) {
            return Err(ModelError::Invalid {
                at: self.at(path, name, 0),
                message: format!("{name:?} is reserved (a constant, t or a function)"),
            });
        }
        if self.globals.insert(name.to_string(), sym).is_some() {
            return Err(ModelError::Duplicate {
                at: self.at(path, name, 0),
                name: name.to_string(),
            });
        }
        Ok(())
    }

    fn run(mut self) -> Result<Program, ModelError> {
        let (n, m) = (self.n, self.m);
        let count = |path: &str, what: &str, got: usize, lo: usize, hi: usize| {
            if got < lo || got > hi {
                Err(if got > hi {
                    ModelError::TooLarge {
                        at: mk(path),
                        message: format!("{got} {what}, at most {hi}"),
                    }
                } else {
                    ModelError::Count {
                        at: mk(path),
                        expected: format!("at least {lo} {what}"),
                        got,
                    }
                })
            } else {
                Ok(())
            }
        };
        count("states", "states", n, 1, MAX_STATES)?;
        count("controls", "controls", m, 1, MAX_CONTROLS)?;
        count("params", "parameters", self.doc.params.len(), 0, MAX_PARAMS)?;
        count("functions", "functions", self.doc.functions.0.len(), 0, MAX_FUNCTIONS)?;
        count("presets", "presets", self.doc.presets.len(), 1, MAX_PRESETS)?;
        count("locations", "locations", self.doc.locations.len(), 0, MAX_LOCATIONS)?;
        let ndefs = self.doc.defs.0.len() + self.doc.locations.iter().map(|l| l.defs.0.len()).sum::<usize>();
        count("defs", "definitions", ndefs, 0, MAX_DEFS)?;
        if !is_ident(&self.doc.name.replace('-', "_")) || self.doc.name.len() > 64 {
            return Err(ModelError::Invalid {
                at: self.at("name", &self.doc.name.clone(), 0),
                message: "a model name is 1 to 64 of A-Z a-z 0-9 _ -, starting with a letter".into(),
            });
        }

        // Functions first: names, arity, and their bodies parsed (inlined later).
        let fdocs = self.doc.functions.0.clone();
        for (name, f) in &fdocs {
            let path = format!("functions.{name}");
            if !is_ident(name) || builtin_function(name) || RESERVED.contains(&name.as_str()) {
                return Err(ModelError::Invalid {
                    at: self.at(&path, name, 0),
                    message: format!("{name:?} cannot name a function (not a name, or reserved)"),
                });
            }
            let ast = self.parse(&format!("{path}.expr"), &f.expr)?;
            self.functions.insert(name.clone(), (f.args.clone(), ast, path));
        }
        self.check_function_cycles()?;

        let states = self.doc.states.clone();
        for (i, s) in states.iter().enumerate() {
            let v = self.g.var(i as u32).map_err(self.too_large("states"))?;
            self.declare(&format!("states[{i}].name"), &s.name, Sym::Node(v))?;
        }
        let controls = self.doc.controls.clone();
        for (k, c) in controls.iter().enumerate() {
            let v = self.g.var((n + k) as u32).map_err(self.too_large("controls"))?;
            self.declare(&format!("controls[{k}].name"), &c.name, Sym::Node(v))?;
            if !(c.min.is_finite() && c.max.is_finite() && c.min <= 0.0 && 0.0 <= c.max && c.min < c.max) {
                return Err(ModelError::Invalid {
                    at: mk(&format!("controls[{k}]")),
                    message: format!(
                        "bounds must be finite with min <= 0 <= max and min < max (SAC's actions are relative to u = 0), got [{}, {}]",
                        c.min, c.max
                    ),
                });
            }
        }
        let params = self.doc.params.clone();
        for (j, p) in params.iter().enumerate() {
            let v = self.g.param(j as u32).map_err(self.too_large("params"))?;
            self.declare(&format!("params[{j}].name"), &p.name, Sym::Node(v))?;
            if !p.default.is_finite() {
                return Err(ModelError::Invalid {
                    at: mk(&format!("params[{j}].default")),
                    message: "must be finite".into(),
                });
            }
        }

        // Global definitions, in dependency order.
        let defs = self.doc.defs.clone();
        let global = self.lower_defs("defs", &defs, None)?;
        for (k, v) in global {
            self.globals.insert(k, v);
        }

        // Locations (a smooth model is one location).
        let locdocs: Vec<(String, Ordered<Expr>, DynamicsDoc, Vec<crate::format::GuardDoc>)> =
            match (&self.doc.dynamics, self.doc.locations.is_empty()) {
                (Some(d), true) => vec![("flow".into(), Ordered::default(), d.clone(), vec![])],
                (None, false) => self
                    .doc
                    .locations
                    .iter()
                    .map(|l| (l.name.clone(), l.defs.clone(), l.dynamics.clone(), l.guards.clone()))
                    .collect(),
                (Some(_), false) => {
                    return Err(ModelError::Schema {
                        at: mk("dynamics"),
                        message: "give either `dynamics` (a smooth model) or `locations` (a hybrid one), not both"
                            .into(),
                    });
                }
                (None, true) => {
                    return Err(ModelError::Schema {
                        at: mk("dynamics"),
                        message: "missing `dynamics` (or `locations` for a hybrid model)".into(),
                    });
                }
            };
        let hybrid = self.doc.dynamics.is_none();
        let locnames: Vec<String> = locdocs.iter().map(|l| l.0.clone()).collect();
        for (i, name) in locnames.iter().enumerate() {
            if locnames[..i].contains(name) {
                return Err(ModelError::Duplicate {
                    at: mk(&format!("locations[{i}].name")),
                    name: name.clone(),
                });
            }
        }
        let loc_index = |path: &str, name: &str| -> Result<u16, ModelError> {
            locnames
                .iter()
                .position(|l| l == name)
                .map(|i| i as u16)
                .ok_or_else(|| ModelError::UnknownSymbol {
                    at: mk(path),
                    name: name.to_string(),
                    nearest: nearest(name, locnames.iter().map(String::as_str)),
                })
        };

        /// A guard before derivation: name, Φ, Ω, target, branches.
        type RawGuard = (String, Id, Vec<Id>, u16, Vec<(Id, u16)>);
        struct RawLoc {
            name: String,
            f: Vec<Id>,
            g: Vec<Id>,
            h: Vec<Id>,
            guards: Vec<RawGuard>,
        }
        let mut raw = Vec::new();
        for (li, (lname, ldefs, dynamics, guards)) in locdocs.iter().enumerate() {
            let base = if hybrid {
                format!("locations[{li}]")
            } else {
                String::new()
            };
            let join = |s: &str| {
                if base.is_empty() {
                    s.to_string()
                } else {
                    format!("{base}.{s}")
                }
            };
            let local = self.lower_defs(&join("defs"), ldefs, Some(&self.globals.clone()))?;
            let empty = HashMap::new();
            let scope = || Scope {
                layers: vec![&local],
                globals: true,
                local_params: &empty,
                call_depth: 0,
            };
            let dpath = join("dynamics");
            let (f, g, h) = self.dynamics(&dpath, dynamics, &scope())?;
            if guards.len() > MAX_GUARDS {
                return Err(ModelError::TooLarge {
                    at: mk(&join("guards")),
                    message: format!("{} guards, at most {MAX_GUARDS}", guards.len()),
                });
            }
            let mut gs = Vec::new();
            for (gi, gd) in guards.iter().enumerate() {
                let gpath = join(&format!("guards[{gi}]"));
                let phi = self.expr(&format!("{gpath}.guard"), &gd.guard, &scope())?;
                self.state_only(&format!("{gpath}.guard"), &gd.guard.0, &[phi], "a guard")?;
                let reset = match &gd.reset {
                    None => (0..n)
                        .map(|i| self.g.var(i as u32))
                        .collect::<Result<Vec<_>, _>>()
                        .map_err(self.too_large(&gpath))?,
                    Some(r) => {
                        if r.len() != n {
                            return Err(ModelError::Count {
                                at: mk(&format!("{gpath}.reset")),
                                expected: format!("{n} expressions (one per state)"),
                                got: r.len(),
                            });
                        }
                        let mut out = Vec::new();
                        for (i, e) in r.iter().enumerate() {
                            let p = format!("{gpath}.reset[{i}]");
                            let v = self.expr(&p, e, &scope())?;
                            self.state_only(&p, &e.0, &[v], "a reset")?;
                            out.push(v);
                        }
                        out
                    }
                };
                let to = loc_index(&format!("{gpath}.to"), &gd.to)?;
                if gd.branches.len() > MAX_BRANCHES {
                    return Err(ModelError::TooLarge {
                        at: mk(&format!("{gpath}.branches")),
                        message: format!("{} branches, at most {MAX_BRANCHES}", gd.branches.len()),
                    });
                }
                let mut branches = Vec::new();
                for (bi, b) in gd.branches.iter().enumerate() {
                    let p = format!("{gpath}.branches[{bi}]");
                    let c = self.expr(&format!("{p}.when"), &b.when, &scope())?;
                    self.state_only(&format!("{p}.when"), &b.when.0, &[c], "a branch condition")?;
                    branches.push((c, loc_index(&format!("{p}.to"), &b.to)?));
                }
                let name = if gd.name.is_empty() {
                    format!("guard {gi}")
                } else {
                    gd.name.clone()
                };
                gs.push((name, phi, reset, to, branches));
            }
            raw.push(RawLoc {
                name: lname.clone(),
                f,
                g,
                h,
                guards: gs,
            });
        }

        // Penalties and paths, their own parameters after the model's.
        let np = params.len();
        let mut pen_raw = Vec::new();
        for (name, pd) in self.doc.penalties.0.clone() {
            let path = format!("penalties.{name}");
            let locals = self.local_params(&path, &pd.params, np)?;
            let scope = Scope {
                layers: vec![],
                globals: true,
                local_params: &locals,
                call_depth: 0,
            };
            let v = self.expr(&format!("{path}.expr"), &pd.expr, &scope)?;
            self.state_only(&format!("{path}.expr"), &pd.expr.0, &[v], "a penalty")?;
            self.no_time(&format!("{path}.expr"), &pd.expr.0, &[v], "a penalty")?;
            pen_raw.push((name, pd.params.clone(), v));
        }
        let mut path_raw = Vec::new();
        for (name, pd) in self.doc.paths.0.clone() {
            let path = format!("paths.{name}");
            let locals = self.local_params(&path, &pd.params, np)?;
            let scope = Scope {
                layers: vec![],
                globals: true,
                local_params: &locals,
                call_depth: 0,
            };
            if pd.x.len() != n {
                return Err(ModelError::Count {
                    at: mk(&format!("{path}.x")),
                    expected: format!("{n} expressions (one per state)"),
                    got: pd.x.len(),
                });
            }
            let mut xs = Vec::new();
            for (i, e) in pd.x.iter().enumerate() {
                let p = format!("{path}.x[{i}]");
                let v = self.expr(&p, e, &scope)?;
                self.state_only(&p, &e.0, &[v], "a path")?;
                if pd.kind == PathKind::Time {
                    let dep = self.g.depends_on(|s| (s as usize) < n);
                    if dep[v as usize] {
                        return Err(ModelError::Invalid {
                            at: self.at(&p, &e.0, 0),
                            message: "a path of kind \"time\" depends on t only: use kind \"state\" or \"held\"".into(),
                        });
                    }
                }
                xs.push(v);
            }
            path_raw.push((name, pd.params.clone(), pd.kind, xs));
        }

        // Derivatives: one forward sweep per state covers every output.
        let mut d: Vec<Vec<Id>> = Vec::with_capacity(n);
        for j in 0..n {
            d.push(self.g.derivatives(j as u32).map_err(self.too_large("(derivatives)"))?);
        }
        let col = |ids: &[Id], d: &[Vec<Id>]| -> Vec<Id> {
            // Column-major: entry (i, j) at j·n + i.
            let mut out = Vec::with_capacity(n * n);
            for dj in d.iter().take(n) {
                for &i in ids {
                    out.push(dj[i as usize]);
                }
            }
            out
        };
        let locations = raw
            .into_iter()
            .map(|l| LocationProgram {
                jac: col(&l.f, &d),
                guards: l
                    .guards
                    .into_iter()
                    .map(|(name, phi, reset, to, branches)| GuardProgram {
                        grad: (0..n).map(|j| d[j][phi as usize]).collect(),
                        reset_jac: col(&reset, &d),
                        name,
                        phi,
                        reset,
                        to,
                        branches,
                    })
                    .collect(),
                name: l.name,
                f: l.f,
                g: l.g,
                h: l.h,
            })
            .collect();
        let penalties = pen_raw
            .into_iter()
            .map(|(name, params, v)| PenaltyProgram {
                grad: (0..n).map(|j| d[j][v as usize]).collect(),
                name,
                params,
                value: v,
            })
            .collect();
        let paths = path_raw
            .into_iter()
            .map(|(name, params, kind, xs)| PathProgram {
                jac: col(&xs, &d),
                name,
                params,
                kind,
                x: xs,
            })
            .collect();

        let presets = self.presets(&locnames)?;
        Ok(Program {
            text: Arc::from(self.text),
            n,
            m,
            hybrid,
            graph: self.g,
            locations,
            penalties,
            paths,
            presets,
            doc: self.doc,
            bound_cache: Default::default(),
        })
    }

    fn local_params(&mut self, path: &str, names: &[String], base: usize) -> Result<HashMap<String, Sym>, ModelError> {
        let mut out = HashMap::new();
        for (i, p) in names.iter().enumerate() {
            if !is_ident(p) || self.globals.contains_key(p) || RESERVED.contains(&p.as_str()) {
                return Err(ModelError::Invalid {
                    at: mk(&format!("{path}.params[{i}]")),
                    message: format!("{p:?} is not a free name (taken, reserved or not an identifier)"),
                });
            }
            let v = self.g.param((base + i) as u32).map_err(self.too_large(path))?;
            if out.insert(p.clone(), Sym::Node(v)).is_some() {
                return Err(ModelError::Duplicate {
                    at: mk(&format!("{path}.params[{i}]")),
                    name: p.clone(),
                });
            }
        }
        Ok(out)
    }

    fn parse(&self, path: &str, e: &Expr) -> Result<Ast, ModelError> {
        expr::parse(&e.0).map_err(|s| ModelError::Syntax {
            at: self.at(path, &e.0, s.span.start),
            message: format!(
                "{} (column {} of the expression {:?})",
                s.message,
                s.span.start + 1,
                e.0
            ),
        })
    }

    fn expr(&mut self, path: &str, e: &Expr, scope: &Scope<'_>) -> Result<Id, ModelError> {
        let ast = self.parse(path, e)?;
        self.lower(path, &e.0, &ast, scope)
    }

    /// Refuses an expression that depends on a control.
    fn state_only(&self, path: &str, text: &str, ids: &[Id], what: &str) -> Result<(), ModelError> {
        let (n, m) = (self.n, self.m);
        let dep = self.g.depends_on(|v| (n..n + m).contains(&(v as usize)));
        if ids.iter().any(|&i| dep[i as usize]) {
            return Err(ModelError::NotAffine {
                at: self.at(path, text, 0),
                message: format!("{what} depends on the state and time only, but this one depends on a control"),
            });
        }
        Ok(())
    }

    fn no_time(&self, path: &str, text: &str, ids: &[Id], what: &str) -> Result<(), ModelError> {
        let t = (self.n + self.m) as u32;
        let dep = self.g.depends_on(|v| v == t);
        if ids.iter().any(|&i| dep[i as usize]) {
            return Err(ModelError::Invalid {
                at: self.at(path, text, 0),
                message: format!("{what} depends on the state only, not on t"),
            });
        }
        Ok(())
    }

    /// f, g and h (h column-major) of one location, checking that f is affine in u.
    #[allow(clippy::type_complexity)]
    fn dynamics(
        &mut self,
        path: &str,
        d: &DynamicsDoc,
        scope: &Scope<'_>,
    ) -> Result<(Vec<Id>, Vec<Id>, Vec<Id>), ModelError> {
        let (n, m) = (self.n, self.m);
        let rows = |p: &str, got: usize| {
            if got == n {
                Ok(())
            } else {
                Err(ModelError::Count {
                    at: mk(p),
                    expected: format!("{n} expressions (one per state)"),
                    got,
                })
            }
        };
        let mut g = Vec::with_capacity(n);
        let mut h = vec![0 as Id; n * m];
        let f;
        match (&d.f, &d.g, &d.h) {
            (Some(fs), None, None) => {
                rows(&format!("{path}.f"), fs.len())?;
                let mut fv = Vec::new();
                for (i, e) in fs.iter().enumerate() {
                    fv.push(self.expr(&format!("{path}.f[{i}]"), e, scope)?);
                }
                let du: Vec<Vec<Id>> = (0..m)
                    .map(|k| self.g.derivatives((n + k) as u32))
                    .collect::<Result<_, _>>()
                    .map_err(self.too_large(path))?;
                let dep = self.g.depends_on(|v| (n..n + m).contains(&(v as usize)));
                // A control inside a comparison, a sign or an `if` condition has a
                // zero derivative but enters non-affinely: refuse it by structure.
                let live = self.g.reachable(&fv);
                for id in 0..self.g.len() {
                    if !live[id] {
                        continue;
                    }
                    let stepwise = match self.g.node(id as Id) {
                        crate::graph::Node::Bin(op, a, b) => {
                            matches!(op, Bin::Lt | Bin::Le | Bin::Gt | Bin::Ge | Bin::Eq | Bin::Ne)
                                && (dep[a as usize] || dep[b as usize])
                        }
                        crate::graph::Node::Un(Un::Sign, a) => dep[a as usize],
                        crate::graph::Node::Select(c, _, _) => dep[c as usize],
                        _ => false,
                    };
                    if stepwise {
                        let row = fv.iter().position(|&fi| self.g.reachable(&[fi])[id]).unwrap_or(0);
                        return Err(ModelError::NotAffine {
                            at: self.at(&format!("{path}.f[{row}]"), &fs[row].0, 0),
                            message: format!(
                                "the rate of {:?} switches on a control (a comparison, sign or if condition of u): SAC needs x_dot = g(x) + h(x) u",
                                self.doc.states[row].name
                            ),
                        });
                    }
                }
                for (i, &fi) in fv.iter().enumerate() {
                    for k in 0..m {
                        let hik = du[k][fi as usize];
                        if dep[hik as usize] {
                            return Err(ModelError::NotAffine {
                                at: self.at(&format!("{path}.f[{i}]"), &fs[i].0, 0),
                                message: format!(
                                    "the rate of {:?} is not affine in the control {:?}: SAC needs x_dot = g(x) + h(x) u, and d f / d {} still depends on the controls",
                                    self.doc.states[i].name, self.doc.controls[k].name, self.doc.controls[k].name
                                ),
                            });
                        }
                        h[k * n + i] = hik;
                    }
                }
                let zero_u = self.substitute_controls(&fv).map_err(self.too_large(path))?;
                g = zero_u;
                f = fv;
            }
            (None, Some(gs), Some(hs)) => {
                rows(&format!("{path}.g"), gs.len())?;
                rows(&format!("{path}.h"), hs.len())?;
                for (i, e) in gs.iter().enumerate() {
                    let p = format!("{path}.g[{i}]");
                    let v = self.expr(&p, e, scope)?;
                    self.state_only(&p, &e.0, &[v], "g")?;
                    g.push(v);
                }
                for (i, row) in hs.iter().enumerate() {
                    if row.len() != m {
                        return Err(ModelError::Count {
                            at: mk(&format!("{path}.h[{i}]")),
                            expected: format!("{m} expressions (one per control)"),
                            got: row.len(),
                        });
                    }
                    for (k, e) in row.iter().enumerate() {
                        let p = format!("{path}.h[{i}][{k}]");
                        let v = self.expr(&p, e, scope)?;
                        self.state_only(&p, &e.0, &[v], "h")?;
                        h[k * n + i] = v;
                    }
                }
                let mut fv = Vec::with_capacity(n);
                for i in 0..n {
                    let mut acc = g[i];
                    for k in 0..m {
                        let u = self.g.var((n + k) as u32).map_err(self.too_large(path))?;
                        let hu = self.g.bin(Bin::Mul, h[k * n + i], u).map_err(self.too_large(path))?;
                        acc = self.g.bin(Bin::Add, acc, hu).map_err(self.too_large(path))?;
                    }
                    fv.push(acc);
                }
                f = fv;
            }
            _ => {
                return Err(ModelError::Schema {
                    at: mk(path),
                    message:
                        "give either `f` (n expressions, affine in the controls) or both `g` (n) and `h` (n rows of m)"
                            .into(),
                });
            }
        }
        Ok((f, g, h))
    }

    /// The same expressions with every control set to 0 (g = f(x, 0)).
    fn substitute_controls(&mut self, roots: &[Id]) -> Result<Vec<Id>, TooLarge> {
        let (n, m) = (self.n, self.m);
        self.g
            .substitute_in_place(roots, |v| (n..n + m).contains(&(v as usize)).then_some(0.0))
    }

    fn lower_defs(
        &mut self,
        path: &str,
        defs: &Ordered<Expr>,
        outer: Option<&HashMap<String, Sym>>,
    ) -> Result<HashMap<String, Sym>, ModelError> {
        let mut asts = Vec::new();
        for (name, e) in &defs.0 {
            let p = format!("{path}.{name}");
            if !is_ident(name) {
                return Err(ModelError::Invalid {
                    at: self.at(&p, name, 0),
                    message: format!("{name:?} is not a name"),
                });
            }
            if self.globals.contains_key(name)
                || outer.is_some_and(|o| o.contains_key(name))
                || RESERVED.contains(&name.as_str())
                || builtin_function(name)
                || self.functions.contains_key(name)
            {
                return Err(ModelError::Duplicate {
                    at: self.at(&p, name, 0),
                    name: name.clone(),
                });
            }
            asts.push((name.clone(), self.parse(&p, e)?, e.0.clone()));
        }
        // Order by dependency (depth-first, iterative), refusing cycles.
        let index: HashMap<&str, usize> = asts.iter().enumerate().map(|(i, (n, _, _))| (n.as_str(), i)).collect();
        let deps: Vec<Vec<usize>> = asts
            .iter()
            .map(|(_, a, _)| {
                let mut names = Vec::new();
                names_in(a, &mut names);
                names.iter().filter_map(|n| index.get(n.as_str()).copied()).collect()
            })
            .collect();
        let order = topo(&deps).map_err(|cycle| ModelError::Cycle {
            at: self.at(&format!("{path}.{}", asts[cycle[0]].0), &asts[cycle[0]].0.clone(), 0),
            cycle: cycle.iter().map(|&i| asts[i].0.clone()).collect(),
        })?;
        let mut out: HashMap<String, Sym> = HashMap::new();
        let empty = HashMap::new();
        for i in order {
            let (name, ast, text) = &asts[i];
            let id = {
                let scope = Scope {
                    layers: vec![&out],
                    globals: true,
                    local_params: &empty,
                    call_depth: 0,
                };
                self.lower(&format!("{path}.{name}"), text, ast, &scope)?
            };
            out.insert(name.clone(), Sym::Node(id));
        }
        Ok(out)
    }

    fn check_function_cycles(&self) -> Result<(), ModelError> {
        let names: Vec<&String> = self.functions.keys().collect();
        let index: HashMap<&str, usize> = names.iter().enumerate().map(|(i, n)| (n.as_str(), i)).collect();
        let deps: Vec<Vec<usize>> = names
            .iter()
            .map(|n| {
                let mut calls = Vec::new();
                calls_in(&self.functions[*n].1, &mut calls);
                calls.iter().filter_map(|c| index.get(c.as_str()).copied()).collect()
            })
            .collect();
        topo(&deps).map(|_| ()).map_err(|cycle| ModelError::Cycle {
            at: mk(&format!("functions.{}", names[cycle[0]])),
            cycle: cycle.iter().map(|&i| names[i].clone()).collect(),
        })
    }

    fn lower(&mut self, path: &str, text: &str, ast: &Ast, scope: &Scope<'_>) -> Result<Id, ModelError> {
        self.lowered += 1;
        if self.lowered > MAX_LOWERED {
            return Err(ModelError::TooLarge {
                at: mk(path),
                message: format!("more than {MAX_LOWERED} expression nodes after inlining the functions"),
            });
        }
        let tl = |_| ModelError::TooLarge {
            at: mk(path),
            message: format!("the derived expressions exceed {MAX_NODES} nodes"),
        };
        let r = match &ast.kind {
            AstKind::Num(v) => self.g.konst(*v).map_err(tl)?,
            AstKind::Name(name) => self.name(path, text, ast, name, scope)?,
            AstKind::Neg(a) => {
                let a = self.lower(path, text, a, scope)?;
                self.g.neg(a).map_err(tl)?
            }
            AstKind::Bin(op, a, b) => {
                let a = self.lower(path, text, a, scope)?;
                let b = self.lower(path, text, b, scope)?;
                let op = match op {
                    BinOp::Add => Bin::Add,
                    BinOp::Sub => Bin::Sub,
                    BinOp::Mul => Bin::Mul,
                    BinOp::Div => Bin::Div,
                    BinOp::Pow => Bin::Pow,
                    BinOp::Lt => Bin::Lt,
                    BinOp::Le => Bin::Le,
                    BinOp::Gt => Bin::Gt,
                    BinOp::Ge => Bin::Ge,
                    BinOp::Eq => Bin::Eq,
                    BinOp::Ne => Bin::Ne,
                };
                self.g.bin(op, a, b).map_err(tl)?
            }
            AstKind::Call(fname, args) => self.call(path, text, ast, fname, args, scope)?,
        };
        Ok(r)
    }

    fn name(&mut self, path: &str, text: &str, ast: &Ast, name: &str, scope: &Scope<'_>) -> Result<Id, ModelError> {
        for layer in &scope.layers {
            if let Some(Sym::Node(id)) = layer.get(name) {
                return Ok(*id);
            }
        }
        if let Some(Sym::Node(id)) = scope.local_params.get(name) {
            return Ok(*id);
        }
        let tl = |_| ModelError::TooLarge {
            at: mk(path),
            message: format!("the derived expressions exceed {MAX_NODES} nodes"),
        };
        match name {
            "pi" => return self.g.konst(std::f64::consts::PI).map_err(tl),
            "t" if scope.globals => return self.g.var((self.n + self.m) as u32).map_err(tl),
            _ => {}
        }
        if let Some(Sym::Node(id)) = self.globals.get(name) {
            // Function bodies see parameters only (pure functions of their arguments).
            let is_param = matches!(self.g.node(*id), crate::graph::Node::Param(_));
            if scope.globals || is_param {
                return Ok(*id);
            }
            return Err(ModelError::Invalid {
                at: self.at(path, text, ast.span.start),
                message: format!(
                    "a function body sees its arguments, the parameters and constants; pass {name:?} as an argument"
                ),
            });
        }
        let mut known: Vec<&str> = self.globals.keys().map(String::as_str).collect();
        for l in &scope.layers {
            known.extend(l.keys().map(String::as_str));
        }
        known.extend(scope.local_params.keys().map(String::as_str));
        known.extend(RESERVED);
        Err(ModelError::UnknownSymbol {
            at: self.at(path, text, ast.span.start),
            name: name.to_string(),
            nearest: nearest(name, known.into_iter()),
        })
    }

    fn call(
        &mut self,
        path: &str,
        text: &str,
        ast: &Ast,
        fname: &str,
        args: &[Ast],
        scope: &Scope<'_>,
    ) -> Result<Id, ModelError> {
        let tl = |_| ModelError::TooLarge {
            at: mk(path),
            message: format!("the derived expressions exceed {MAX_NODES} nodes"),
        };
        let arity = |want: usize| {
            if args.len() == want {
                Ok(())
            } else {
                Err(ModelError::Count {
                    at: self.at(path, text, ast.span.start),
                    expected: format!("{want} argument{} for {fname}", if want == 1 { "" } else { "s" }),
                    got: args.len(),
                })
            }
        };
        if let Some((_, op)) = FUNCS1.iter().find(|(n, _)| *n == fname) {
            arity(1)?;
            let a = self.lower(path, text, &args[0], scope)?;
            return self.g.un(*op, a).map_err(tl);
        }
        if let Some((_, op)) = FUNCS2.iter().find(|(n, _)| *n == fname) {
            arity(2)?;
            let a = self.lower(path, text, &args[0], scope)?;
            let b = self.lower(path, text, &args[1], scope)?;
            return self.g.bin(*op, a, b).map_err(tl);
        }
        match fname {
            "if" => {
                arity(3)?;
                let c = self.lower(path, text, &args[0], scope)?;
                let a = self.lower(path, text, &args[1], scope)?;
                let b = self.lower(path, text, &args[2], scope)?;
                return self.g.select(c, a, b).map_err(tl);
            }
            "clamp" => {
                arity(3)?;
                let x = self.lower(path, text, &args[0], scope)?;
                let lo = self.lower(path, text, &args[1], scope)?;
                let hi = self.lower(path, text, &args[2], scope)?;
                let m = self.g.bin(Bin::Max, x, lo).map_err(tl)?;
                return self.g.bin(Bin::Min, m, hi).map_err(tl);
            }
            "hypot" => {
                arity(2)?;
                let a = self.lower(path, text, &args[0], scope)?;
                let b = self.lower(path, text, &args[1], scope)?;
                let a2 = self.g.bin(Bin::Mul, a, a).map_err(tl)?;
                let b2 = self.g.bin(Bin::Mul, b, b).map_err(tl)?;
                let s = self.g.bin(Bin::Add, a2, b2).map_err(tl)?;
                return self.g.un(Un::Sqrt, s).map_err(tl);
            }
            _ => {}
        }
        let Some((params, body, fpath)) = self.functions.get(fname).cloned() else {
            let mut known: Vec<&str> = FUNCS1.iter().map(|(n, _)| *n).collect();
            known.extend(FUNCS2.iter().map(|(n, _)| *n));
            known.extend(FUNCS_OTHER);
            known.extend(self.functions.keys().map(String::as_str));
            return Err(ModelError::UnknownSymbol {
                at: self.at(path, text, ast.span.start),
                name: format!("{fname}()"),
                nearest: nearest(fname, known.into_iter()).map(|n| format!("{n}()")),
            });
        };
        arity(params.len())?;
        if scope.call_depth >= MAX_CALL_DEPTH {
            return Err(ModelError::TooLarge {
                at: self.at(path, text, ast.span.start),
                message: format!("functions call functions more than {MAX_CALL_DEPTH} deep"),
            });
        }
        let mut env = HashMap::new();
        for (p, a) in params.iter().zip(args) {
            let v = self.lower(path, text, a, scope)?;
            env.insert(p.clone(), Sym::Node(v));
        }
        let no_locals = HashMap::new();
        let inner = Scope {
            layers: vec![&env],
            globals: false,
            local_params: &no_locals,
            call_depth: scope.call_depth + 1,
        };
        let body_text = self
            .doc
            .functions
            .0
            .iter()
            .find(|(n, _)| n == fname)
            .map(|(_, f)| f.expr.0.clone())
            .unwrap_or_default();
        self.lower(&format!("{fpath}.expr"), &body_text, &body, &inner)
    }

    fn presets(&self, locnames: &[String]) -> Result<Vec<PresetSpec>, ModelError> {
        let (n, m) = (self.n, self.m);
        let defaults = Preset {
            name: String::new(),
            description: String::new(),
            params: self.doc.params.iter().map(|p| (p.name.clone(), p.default)).collect(),
            sac: sac_models::base_config(),
            q: vec![1.0; n],
            p1: vec![0.0; n],
            r: vec![1.0; m],
            barriers: vec![],
            penalty: None,
            reference: ReferenceSpec::Constant,
            goal: vec![0.0; n],
            bounds_min: self.doc.controls.iter().map(|c| c.min).collect(),
            bounds_max: self.doc.controls.iter().map(|c| c.max).collect(),
            terminal: None,
            x0: vec![0.0; n],
            q0: 0,
            plant_dt: 0.001,
        };
        let mut out: Vec<PresetSpec> = Vec::new();
        for (pi, pd) in self.doc.presets.iter().enumerate() {
            if out.iter().any(|p| p.preset.name == pd.name) {
                return Err(ModelError::Duplicate {
                    at: mk(&format!("presets[{pi}].name")),
                    name: pd.name.clone(),
                });
            }
            let mut spec = match &pd.base {
                None => PresetSpec {
                    preset: defaults.clone(),
                    lqr: false,
                },
                Some(b) => {
                    out.iter()
                        .find(|p| p.preset.name == *b)
                        .cloned()
                        .ok_or_else(|| ModelError::UnknownSymbol {
                            at: mk(&format!("presets[{pi}].base")),
                            name: b.clone(),
                            nearest: nearest(b, out.iter().map(|p| p.preset.name.as_str())),
                        })?
                }
            };
            spec.preset.name = pd.name.clone();
            spec.preset.description = pd.description.clone();
            let mut flat = Vec::new();
            flatten("", &pd.fields, &mut flat);
            let fail = |error| ModelError::Preset {
                preset: pd.name.clone(),
                error,
            };
            for (key, v) in flat {
                let value = match (key.as_str(), v) {
                    ("q0", FieldValue::Text(name)) => match locnames.iter().position(|l| *l == name) {
                        Some(i) => Value::Num(i as f64),
                        None => {
                            return Err(ModelError::UnknownSymbol {
                                at: mk(&format!("presets[{pi}].q0")),
                                name,
                                nearest: nearest("", locnames.iter().map(String::as_str)),
                            });
                        }
                    },
                    ("terminal.gain", FieldValue::Text(t)) if t == "lqr" => {
                        spec.lqr = true;
                        spec.preset.set("terminal", &Value::Bool(true)).map_err(fail)?;
                        continue;
                    }
                    ("terminal", FieldValue::Bool(false)) => {
                        spec.lqr = false;
                        Value::Bool(false)
                    }
                    ("terminal.gain", FieldValue::List(l)) => {
                        spec.lqr = false;
                        Value::List(l)
                    }
                    (_, v) => field_value(v),
                };
                spec.preset.set(&key, &value).map_err(fail)?;
            }
            out.push(spec);
        }
        Ok(out)
    }
}

fn field_value(v: FieldValue) -> Value {
    match v {
        FieldValue::Bool(b) => Value::Bool(b),
        FieldValue::Num(x) => Value::Num(x),
        FieldValue::Text(s) => Value::Text(s),
        FieldValue::List(l) => Value::List(l),
        FieldValue::Table(_) => Value::Text("(table)".into()),
    }
}

fn flatten(prefix: &str, t: &Ordered<FieldValue>, out: &mut Vec<(String, FieldValue)>) {
    for (k, v) in &t.0 {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            FieldValue::Table(inner) => flatten(&key, inner, out),
            other => out.push((key, other.clone())),
        }
    }
}

fn names_in(a: &Ast, out: &mut Vec<String>) {
    match &a.kind {
        AstKind::Name(n) => out.push(n.clone()),
        AstKind::Num(_) => {}
        AstKind::Neg(x) => names_in(x, out),
        AstKind::Bin(_, x, y) => {
            names_in(x, out);
            names_in(y, out);
        }
        AstKind::Call(_, args) => args.iter().for_each(|x| names_in(x, out)),
    }
}

fn calls_in(a: &Ast, out: &mut Vec<String>) {
    match &a.kind {
        AstKind::Name(_) | AstKind::Num(_) => {}
        AstKind::Neg(x) => calls_in(x, out),
        AstKind::Bin(_, x, y) => {
            calls_in(x, out);
            calls_in(y, out);
        }
        AstKind::Call(f, args) => {
            out.push(f.clone());
            args.iter().for_each(|x| calls_in(x, out));
        }
    }
}

/// A dependency order (dependencies first), or a cycle.
fn topo(deps: &[Vec<usize>]) -> Result<Vec<usize>, Vec<usize>> {
    // 0 unvisited, 1 on the stack, 2 done.
    let mut state = vec![0u8; deps.len()];
    let mut order = Vec::with_capacity(deps.len());
    for root in 0..deps.len() {
        if state[root] != 0 {
            continue;
        }
        let mut stack = vec![(root, 0usize)];
        state[root] = 1;
        while let Some(&mut (node, ref mut next)) = stack.last_mut() {
            if *next < deps[node].len() {
                let d = deps[node][*next];
                *next += 1;
                match state[d] {
                    0 => {
                        state[d] = 1;
                        stack.push((d, 0));
                    }
                    1 => {
                        let from = stack.iter().position(|&(x, _)| x == d).unwrap_or(0);
                        let mut cycle: Vec<usize> = stack[from..].iter().map(|&(x, _)| x).collect();
                        cycle.push(d);
                        return Err(cycle);
                    }
                    _ => {}
                }
            } else {
                state[node] = 2;
                order.push(node);
                stack.pop();
            }
        }
    }
    Ok(order)
}
