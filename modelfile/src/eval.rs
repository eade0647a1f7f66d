//! One compiled evaluation program: the register tape, or (feature `jit`)
//! native code from Cranelift when it compiles, with the tape as fallback.
//! Both compute the same bits (the JIT's tests compare them); the model
//! layer does not know which it holds.

use crate::graph::{Graph, Id};
use crate::tape::Tape;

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
    /// Native code where Cranelift compiles it (the default with feature `jit`).
    Jit,
}

impl Backend {
    /// The default: the JIT when built with it, unless `SAC_MODEL_BACKEND=tape`.
    pub fn default_for_build() -> Backend {
        if cfg!(feature = "jit") && std::env::var("SAC_MODEL_BACKEND").as_deref() != Ok("tape") {
            Backend::Jit
        } else {
            Backend::Tape
        }
    }
}

impl Program {
    /// Compiles `outputs` of `graph` for `inputs` input slots with `backend`.
    pub fn compile(graph: &Graph, outputs: &[Id], inputs: usize, backend: Backend) -> Program {
        #[cfg(feature = "jit")]
        if backend == Backend::Jit
            && let Ok(j) = crate::jit::JitTape::compile(graph, outputs, inputs)
        {
            return Program::Jit(j);
        }
        let _ = backend;
        Program::Tape(Tape::compile(graph, outputs, inputs))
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
