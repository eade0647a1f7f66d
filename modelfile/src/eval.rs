//! One compiled evaluation program: the register tape, or (feature `jit`)
//! native code from Cranelift when it compiles, with the tape as fallback.
//! Both compute the same bits (the JIT's tests compare them); the model
//! layer does not know which it holds.

use crate::graph::{Graph, Id};
use crate::tape::Tape;

/// Where a function's input slots come from: slots `0..x` from `x`, the next
/// `u` from `u`, and (when `t`) the one after from the time argument.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Layout {
    /// State slots.
    pub x: usize,
    /// Control slots.
    pub u: usize,
    /// Whether the slot after them is the time.
    pub t: bool,
}

impl Layout {
    /// Every input from one array (`x`), as [`Tape`](crate::tape::Tape) takes them.
    pub const fn flat(inputs: usize) -> Layout {
        Layout {
            x: inputs,
            u: 0,
            t: false,
        }
    }

    /// A model's layout: n states, m controls, then t.
    pub const fn model(n: usize, m: usize) -> Layout {
        Layout { x: n, u: m, t: true }
    }

    /// The number of input slots.
    pub const fn inputs(&self) -> usize {
        self.x + self.u + self.t as usize
    }
}

/// One function of a [`Program::compile_batch`]: its outputs, split into
/// consecutive parts of the given sizes (at most `MAX_PARTS` (3)).
#[derive(Clone, Copy, Debug)]
pub struct Job<'a> {
    /// The graph nodes to output, in order.
    pub outputs: &'a [Id],
    /// Part sizes, summing to `outputs.len()`.
    pub parts: &'a [usize],
}

/// Whether this build has the JIT (feature `jit`, on by default).
pub const JIT_AVAILABLE: bool = cfg!(feature = "jit");

/// A compiled program for some outputs of a specialized graph.
#[derive(Clone, Debug)]
pub enum Program {
    /// The interpreted register tape.
    Tape(Tape),
    /// Native code.
    #[cfg(feature = "jit")]
    Jit(crate::jit::JitTape),
}

/// How programs are compiled.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// Always the tape.
    Tape,
    /// Native code where Cranelift compiles it, before the bind returns.
    Jit,
    /// The tape at once, native code compiled on a background thread and
    /// swapped in when ready (the default with feature `jit`): a model
    /// binds in the tape's time and steps at native speed soon after.
    /// (Programs compiled alone, [`Program::compile_batch`], treat it as `Jit`.)
    Tiered,
}

impl Backend {
    /// The default: tiered when built with the JIT, unless
    /// `SAC_MODEL_BACKEND` says `tape` or `jit`.
    pub fn default_for_build() -> Backend {
        match std::env::var("SAC_MODEL_BACKEND").as_deref() {
            _ if !cfg!(feature = "jit") => Backend::Tape,
            Ok("tape") => Backend::Tape,
            Ok("jit") => Backend::Jit,
            _ => Backend::Tiered,
        }
    }
}

impl Program {
    /// Compiles `outputs` of `graph` for `inputs` input slots with `backend`.
    pub fn compile(graph: &Graph, outputs: &[Id], inputs: usize, backend: Backend) -> Program {
        #[cfg(feature = "jit")]
        if backend != Backend::Tape
            && let Ok(j) = crate::jit::JitTape::compile(graph, outputs, inputs)
        {
            return Program::Jit(j);
        }
        let _ = backend;
        Program::Tape(Tape::compile(graph, outputs, inputs))
    }

    /// Compiles every job into one native module with `backend` (one
    /// code-generator set-up for a model's functions), or each into a tape
    /// when the backend is the tape or the JIT refuses the batch. The inputs
    /// are laid out as `layout` says (x, then u, then t).
    pub fn compile_batch(graph: &Graph, jobs: &[Job<'_>], layout: Layout, backend: Backend) -> Vec<Program> {
        #[cfg(feature = "jit")]
        if backend != Backend::Tape
            && let Ok(v) = crate::jit::JitTape::compile_batch(graph, jobs, layout)
        {
            return v.into_iter().map(Program::Jit).collect();
        }
        let _ = backend;
        jobs.iter()
            .map(|j| Program::Tape(Tape::compile(graph, j.outputs, layout.inputs())))
            .collect()
    }

    /// Evaluates with the state, control and time apart (the layout the
    /// program was compiled for), the outputs across `parts` in order.
    /// Inlined into the model's methods: on the JIT it is a size check and
    /// an indirect call.
    #[inline(always)]
    pub fn eval_xut(&self, x: &[f64], u: &[f64], t: f64, parts: &mut [&mut [f64]]) {
        match self {
            #[cfg(feature = "jit")]
            Program::Jit(j) => j.eval_xut(x, u, t, parts),
            Program::Tape(tape) => tape_xut(tape, x, u, t, parts),
        }
    }

    /// Evaluates into `out`.
    #[inline]
    pub fn eval(&self, inputs: &[f64], out: &mut [f64]) {
        match self {
            Program::Tape(t) => t.eval(inputs, out),
            #[cfg(feature = "jit")]
            Program::Jit(j) => j.eval(inputs, out),
        }
    }

    /// Evaluates across `parts` in order.
    #[inline]
    pub fn eval_parts(&self, inputs: &[f64], parts: &mut [&mut [f64]]) {
        match self {
            Program::Tape(t) => t.eval_parts(inputs, parts),
            #[cfg(feature = "jit")]
            Program::Jit(j) => j.eval_parts(inputs, parts),
        }
    }

    /// Whether this is native code.
    pub fn is_native(&self) -> bool {
        !matches!(self, Program::Tape(_))
    }

    /// Makes the first evaluation on this thread allocation-free.
    pub fn reserve(&self) {
        match self {
            Program::Tape(t) => t.reserve(),
            #[cfg(feature = "jit")]
            Program::Jit(j) => j.reserve(),
        }
    }

    /// Size: tape instructions, or bytes of native code.
    pub fn size(&self) -> (usize, &'static str) {
        match self {
            Program::Tape(t) => (t.len(), "tape instructions"),
            #[cfg(feature = "jit")]
            Program::Jit(j) => (j.code_bytes(), "bytes of native code"),
        }
    }
}

/// The tape reads one input array: gather x, u, t into it on the stack.
#[inline(never)]
fn tape_xut(tape: &Tape, x: &[f64], u: &[f64], t: f64, parts: &mut [&mut [f64]]) {
    let mut buf = [0.0; 64];
    let n = x.len() + u.len() + 1;
    if n <= buf.len() {
        buf[..x.len()].copy_from_slice(x);
        buf[x.len()..n - 1].copy_from_slice(u);
        buf[n - 1] = t;
        tape.eval_parts(&buf[..n], parts);
    } else {
        let inputs: Vec<f64> = x.iter().chain(u).copied().chain([t]).collect();
        tape.eval_parts(&inputs, parts);
    }
}
