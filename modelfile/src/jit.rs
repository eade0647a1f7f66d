//! Native code for the tapes (feature `jit`): the same specialized graph that
//! [`Tape`](crate::tape::Tape) interprets, compiled by Cranelift into one
//! function `extern "C" fn(inputs: *const f64, out: *mut f64)` of straight-line
//! code that stores every output as soon as it is computed.
//!
//! [`JitTape`] is a drop-in alternative to `Tape` (same `eval`, `eval_parts`
//! and `outputs`); [`JitTape::compile`] returns a [`JitError`] for anything it
//! cannot compile, and the caller then keeps the interpreter.
//!
//! # The same numbers as the interpreter
//!
//! Every operation gives the bits the tape gives:
//!
//! - `+ − · /`, negation, `abs` and `sqrt` are single IEEE 754 instructions,
//!   exactly what the compiled Rust does.
//! - Comparisons give 1 or 0, with Rust's NaN rules (`!=` is true on NaN, the
//!   others false); `if(c, a, b)` takes `a` where `c != 0` (so also on NaN).
//! - `min` and `max` are what `f64::min` / `f64::max` compile to on x86-64
//!   (`a` NaN → `b`; else `b < a ? b : a`, resp. `b > a`, so `min(-0, +0)` is
//!   `-0` and `min(+0, -0)` is `+0`), built from compares and selects, not from
//!   Cranelift's `fmin`/`fmax` (which propagate NaN). Elsewhere they call
//!   `f64::min` / `f64::max`.
//! - `sign` is the three-way compare of [`apply_un`].
//! - `a^n` for a constant small integer `n` (see [`small_int`]) runs the
//!   repeated squaring of compiler-rt's `__powidf2`, which `f64::powi` calls:
//!   `r = a` at the lowest set bit of |n|, `a ← a·a` per bit, `r ← r·a` at the
//!   set ones, `1/r` for negative `n`.
//! - The transcendental functions, and `a^b` for any other exponent, call
//!   `extern "C"` wrappers around [`apply_un`] / [`apply_bin`] themselves.
//!
//! The one liberty: NaN *payloads* (sign and mantissa bits of a NaN result)
//! may differ, as they may between two builds of the interpreter; a NaN
//! stays a NaN.
//!
//! # Memory
//!
//! Each `JitTape` owns one `JITModule` (its code and constant pool: one or two
//! 4 KiB pages for the built-in models' tapes, 0.1–5 KB of code), behind an `Arc` so that clones share it; the memory is
//! returned to the system when the last clone is dropped. Evaluation does not
//! allocate: outputs go straight into the caller's slice, or through a stack
//! buffer of [`STACK_SLOTS`] values when they are split across parts (a
//! per-thread buffer, grown once, for more).

#![allow(unsafe_code)]

use std::cell::Cell;
use std::fmt;
use std::mem::{ManuallyDrop, MaybeUninit};
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::{Arc, OnceLock};

use cranelift_codegen::ir::condcodes::FloatCC;
use cranelift_codegen::ir::immediates::Ieee64;
use cranelift_codegen::ir::types::F64;
use cranelift_codegen::ir::{AbiParam, FuncRef, InstBuilder, MemFlagsData, Value};
use cranelift_codegen::isa::OwnedTargetIsa;
use cranelift_codegen::settings::{self, Configurable};
use cranelift_frontend::{FunctionBuilder, FunctionBuilderContext};
use cranelift_jit::{JITBuilder, JITModule};
use cranelift_module::{FuncId, Linkage, Module, ModuleError, default_libcall_names};

use crate::eval::{Job, Layout};
use crate::graph::{Bin, Graph, Id, Node, Un, apply_bin, apply_un, small_int};

/// Outputs (and, when the caller passes too few, inputs) up to this count go
/// through a buffer on the stack; beyond it, through a per-thread one.
pub const STACK_SLOTS: usize = 256;

/// Why a graph was not compiled (the caller keeps the interpreter).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum JitError {
    /// A parameter left in the graph (specialize it first).
    #[error("node {0} is a parameter: the graph must be specialized first")]
    Param(Id),
    /// An input slot past the compiled inputs.
    #[error("node {node} reads input slot {slot}, past the {inputs} compiled inputs")]
    InputOutOfRange {
        /// The `Var` node.
        node: Id,
        /// Its input slot.
        slot: u32,
        /// The compiled input count.
        inputs: usize,
    },
    /// An output or operand that is not an earlier node of the graph.
    #[error("node {0} is not in the graph or refers to a node not before it")]
    Malformed(Id),
    /// More inputs or outputs than one function addresses.
    #[error("too many inputs or outputs for one native function")]
    TooLarge,
    /// Cranelift does not support this machine.
    #[error("no native code generator for this host: {0}")]
    Host(String),
    /// Cranelift failed (or panicked) while compiling.
    #[error("native code generation failed: {0}")]
    Codegen(String),
}

impl From<ModuleError> for JitError {
    fn from(e: ModuleError) -> Self {
        JitError::Codegen(e.to_string())
    }
}

/// The generated function: reads `x[..layout.x]`, `u[..layout.u]` and `t`,
/// and writes each output part `p` to `out_p[..parts[p]]`. The model calls
/// it with pointers straight into its vectors and matrices, so nothing is
/// gathered into an input array or copied out of a buffer.
type Entry = unsafe extern "C" fn(*const f64, *const f64, f64, *mut f64, *mut f64, *mut f64);

/// Most output parts one function writes (g, h and D_x f).
pub const MAX_PARTS: usize = 3;

type Fn1 = extern "C" fn(f64) -> f64;
type Fn2 = extern "C" fn(f64, f64) -> f64;

/// The functions the code calls: thin `extern "C"` shims over the very
/// functions the interpreter runs, so the results are the same bits.
macro_rules! calls {
    (un { $($uf:ident: $uop:ident),* $(,)? } bin { $($bf:ident: $bop:ident),* $(,)? }) => {
        $(extern "C" fn $uf(a: f64) -> f64 { apply_un(Un::$uop, a) })*
        $(extern "C" fn $bf(a: f64, b: f64) -> f64 { apply_bin(Bin::$bop, a, b) })*
        const UN_CALLS: &[(Un, &str, Fn1)] = &[$((Un::$uop, stringify!($uf), $uf as Fn1)),*];
        const BIN_CALLS: &[(Bin, &str, Fn2)] = &[$((Bin::$bop, stringify!($bf), $bf as Fn2)),*];
    };
}

calls! {
    un {
        sac_jit_sin: Sin, sac_jit_cos: Cos, sac_jit_tan: Tan,
        sac_jit_asin: Asin, sac_jit_acos: Acos, sac_jit_atan: Atan,
        sac_jit_sinh: Sinh, sac_jit_cosh: Cosh, sac_jit_tanh: Tanh,
        sac_jit_exp: Exp, sac_jit_ln: Ln,
    }
    bin {
        // Any exponent but a constant small integer: `apply_bin` itself, so a
        // computed integral exponent takes `powi` exactly as in the tape.
        sac_jit_pow: Pow,
        sac_jit_atan2: Atan2,
        // Only called off x86-64, where the inline form below is not known to
        // be what `f64::min` / `f64::max` compile to.
        sac_jit_min: Min,
        sac_jit_max: Max,
    }
}

/// sin and cos of one argument from one call, as the compiled models'
/// `sin_cos` (one `sincos` in libm): the same bits as `sin` and `cos` apart.
#[repr(C)]
struct SinCos {
    sin: f64,
    cos: f64,
}

extern "C" fn sac_jit_sincos(a: f64) -> SinCos {
    let (sin, cos) = a.sin_cos();
    SinCos { sin, cos }
}

/// Import slot of `sac_jit_sincos`, after the unary and binary ones.
const SINCOS_SLOT: usize = UN_CALLS.len() + BIN_CALLS.len();

/// The code of one module and what keeps it alive.
struct Code {
    /// Owns the executable memory the entries point into; taken only in `drop`.
    module: ManuallyDrop<JITModule>,
}

impl Drop for Code {
    fn drop(&mut self) {
        // SAFETY: `drop` runs once, so the module is taken once and not used
        // again.
        let module = unsafe { ManuallyDrop::take(&mut self.module) };
        // SAFETY: `free_memory` requires that no function of the module runs
        // or is called afterwards. Its entries are held only by `JitTape`s,
        // each holding an `Arc` of this `Code`, and called only through
        // `&JitTape`; the last `Arc` going means no tape is left to call one.
        unsafe { module.free_memory() };
    }
}

// SAFETY: after `compile_batch` returns, the module is never accessed again
// except to be freed in `drop` (which has exclusive access), so sharing
// `&Code` between threads shares nothing that is used; the functions are
// re-entrant (they touch only their arguments, their own stack and read-only
// constants). Moving the module to another thread to free it there is fine:
// it holds memory maps, raw pointers into them, and `Send` closures, none tied
// to the thread that created them.
unsafe impl Send for Code {}
// SAFETY: see `Send` above: nothing reachable through `&Code` touches the
// module (its `RefCell` is never borrowed after construction).
unsafe impl Sync for Code {}

/// A compiled evaluation function, a drop-in alternative to
/// [`Tape`](crate::tape::Tape).
#[derive(Clone)]
pub struct JitTape {
    /// Keeps `entry`'s module alive (shared by the functions of one batch):
    /// held, never read.
    _code: Arc<Code>,
    entry: Entry,
    bytes: usize,
    layout: Layout,
    parts: [usize; MAX_PARTS],
    outputs: usize,
}

impl fmt::Debug for JitTape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("JitTape")
            .field("layout", &self.layout)
            .field("outputs", &self.outputs)
            .field("parts", &self.parts)
            .field("code_bytes", &self.bytes)
            .finish()
    }
}

thread_local! {
    // Per-thread buffers for outputs and inputs past STACK_SLOTS: taken out of
    // the cell while in use (so re-entry finds an empty one, never a borrow
    // panic) and put back after, so a thread allocates once per size.
    static OUT_SCRATCH: Cell<Vec<f64>> = const { Cell::new(Vec::new()) };
    static IN_SCRATCH: Cell<Vec<f64>> = const { Cell::new(Vec::new()) };
}

fn take_scratch(key: &'static std::thread::LocalKey<Cell<Vec<f64>>>) -> Vec<f64> {
    key.try_with(Cell::take).unwrap_or_default()
}

fn put_scratch(key: &'static std::thread::LocalKey<Cell<Vec<f64>>>, v: Vec<f64>) {
    // During thread teardown the buffer is simply dropped.
    let _ = key.try_with(|c| c.set(v));
}

/// The host's code generator, made once.
fn host_isa() -> Result<OwnedTargetIsa, JitError> {
    static ISA: OnceLock<Result<OwnedTargetIsa, String>> = OnceLock::new();
    ISA.get_or_init(|| {
        let mut flags = settings::builder();
        let verify = if cfg!(debug_assertions) { "true" } else { "false" };
        for (k, v) in [
            // Measured on the built-ins (`file_vs_compiled`): "none" binds
            // SLIP ~10% faster but steps up to 15% slower; the single-pass
            // register allocator binds in half the time but steps up to 25%
            // slower. Binds are tiered (the tape runs meanwhile), so speed.
            ("opt_level", "speed"),
            ("regalloc_algorithm", "backtracking"),
            // cranelift-jit's requirements.
            ("is_pic", "false"),
            ("use_colocated_libcalls", "false"),
            // A big graph can spill more than a page: probe the stack inline
            // rather than jump over the guard page.
            ("enable_probestack", "true"),
            ("probestack_strategy", "inline"),
            ("enable_verifier", verify),
        ] {
            flags.set(k, v).map_err(|e| format!("{k} = {v}: {e}"))?;
        }
        let isa = cranelift_native::builder().map_err(str::to_owned)?;
        isa.finish(settings::Flags::new(flags)).map_err(|e| e.to_string())
    })
    .clone()
    .map_err(JitError::Host)
}

/// The nodes `outputs` need, checked: every output and operand an earlier
/// node, no parameter, every input slot below `inputs`.
fn live_nodes(graph: &Graph, outputs: &[Id], inputs: usize) -> Result<Vec<bool>, JitError> {
    let n = graph.len();
    let mut live = vec![false; n];
    for &o in outputs {
        if o as usize >= n {
            return Err(JitError::Malformed(o));
        }
        live[o as usize] = true;
    }
    for i in (0..n).rev() {
        if !live[i] {
            continue;
        }
        let id = i as Id;
        let mut mark = |x: Id| {
            if (x as usize) < i {
                live[x as usize] = true;
                Ok(())
            } else {
                Err(JitError::Malformed(id))
            }
        };
        match graph.node(id) {
            Node::Const(_) => {}
            Node::Param(_) => return Err(JitError::Param(id)),
            Node::Var(v) => {
                if v as usize >= inputs {
                    return Err(JitError::InputOutOfRange {
                        node: id,
                        slot: v,
                        inputs,
                    });
                }
            }
            Node::Un(_, a) => mark(a)?,
            Node::Bin(_, a, b) => {
                mark(a)?;
                mark(b)?;
            }
            Node::Select(c, a, b) => {
                mark(c)?;
                mark(a)?;
                mark(b)?;
            }
        }
    }
    Ok(live)
}

/// Byte offset of slot `k` in a function argument array.
fn offset(k: usize) -> Result<i32, JitError> {
    k.checked_mul(8)
        .and_then(|o| i32::try_from(o).ok())
        .ok_or(JitError::TooLarge)
}

/// Emits one function body.
struct Emitter<'a, 'b> {
    b: &'a mut FunctionBuilder<'b>,
    module: &'a mut JITModule,
    imports: Vec<Option<FuncRef>>,
    zero: Option<Value>,
    one: Option<Value>,
    minus_one: Option<Value>,
}

impl Emitter<'_, '_> {
    fn konst(&mut self, bits: u64) -> Value {
        self.b.ins().f64const(Ieee64::with_bits(bits))
    }

    fn zero(&mut self) -> Value {
        *self.zero.get_or_insert_with(|| self.b.ins().f64const(0.0))
    }

    fn one(&mut self) -> Value {
        *self.one.get_or_insert_with(|| self.b.ins().f64const(1.0))
    }

    fn minus_one(&mut self) -> Value {
        *self.minus_one.get_or_insert_with(|| self.b.ins().f64const(-1.0))
    }

    /// Calls the wrapper `name`, import `slot` (declared on first use).
    fn call(&mut self, slot: usize, name: &str, args: &[Value]) -> Result<Value, JitError> {
        let f = match self.imports.get(slot).copied().flatten() {
            Some(f) => f,
            None => {
                let mut sig = self.module.make_signature();
                for _ in args {
                    sig.params.push(AbiParam::new(F64));
                }
                sig.returns.push(AbiParam::new(F64));
                let id = self.module.declare_function(name, Linkage::Import, &sig)?;
                let f = self.module.declare_func_in_func(id, self.b.func);
                if let Some(s) = self.imports.get_mut(slot) {
                    *s = Some(f);
                }
                f
            }
        };
        let inst = self.b.ins().call(f, args);
        self.b
            .inst_results(inst)
            .first()
            .copied()
            .ok_or_else(|| JitError::Codegen("a call without a result".into()))
    }

    /// sin and cos of `a` from one call of `sac_jit_sincos`.
    fn sincos(&mut self, a: Value) -> Result<(Value, Value), JitError> {
        let f = match self.imports.get(SINCOS_SLOT).copied().flatten() {
            Some(f) => f,
            None => {
                let mut sig = self.module.make_signature();
                sig.params.push(AbiParam::new(F64));
                // A `#[repr(C)]` pair of f64 comes back in xmm0 and xmm1,
                // where the host's convention puts two F64 results.
                sig.returns.extend([AbiParam::new(F64), AbiParam::new(F64)]);
                let id = self.module.declare_function("sac_jit_sincos", Linkage::Import, &sig)?;
                let f = self.module.declare_func_in_func(id, self.b.func);
                if let Some(s) = self.imports.get_mut(SINCOS_SLOT) {
                    *s = Some(f);
                }
                f
            }
        };
        let inst = self.b.ins().call(f, &[a]);
        match *self.b.inst_results(inst) {
            [s, c] => Ok((s, c)),
            _ => Err(JitError::Codegen("sincos without two results".into())),
        }
    }

    /// 1 where `cc` holds, else 0.
    fn flag(&mut self, cc: FloatCC, a: Value, b: Value) -> Value {
        let c = self.b.ins().fcmp(cc, a, b);
        let (one, zero) = (self.one(), self.zero());
        self.b.ins().select(c, one, zero)
    }

    /// `f64::min` (`lt` = LessThan) or `f64::max` (GreaterThan) as x86-64
    /// compiles them: `a` NaN → `b`; else `b` if `b cc a`, else `a`.
    fn min_max(&mut self, cc: FloatCC, a: Value, b: Value) -> Value {
        let a_nan = self.b.ins().fcmp(FloatCC::Unordered, a, a);
        let take_b = self.b.ins().fcmp(cc, b, a);
        let m = self.b.ins().select(take_b, b, a);
        self.b.ins().select(a_nan, b, m)
    }

    /// `a.powi(n)` by compiler-rt's repeated squaring, unrolled.
    fn powi(&mut self, a: Value, n: i32) -> Value {
        let mut bits = n.unsigned_abs();
        if bits == 0 {
            return self.one();
        }
        let mut square = a;
        let mut r: Option<Value> = None;
        loop {
            if bits & 1 != 0 {
                // `r = 1 · a` is exactly `a`; after that `r ← r · a`.
                r = Some(match r {
                    None => square,
                    Some(r) => self.b.ins().fmul(r, square),
                });
            }
            bits >>= 1;
            if bits == 0 {
                break;
            }
            square = self.b.ins().fmul(square, square);
        }
        let r = r.unwrap_or(square);
        if n < 0 {
            let one = self.one();
            self.b.ins().fdiv(one, r)
        } else {
            r
        }
    }

    fn un(&mut self, op: Un, a: Value) -> Result<Value, JitError> {
        Ok(match op {
            Un::Neg => self.b.ins().fneg(a),
            Un::Abs => self.b.ins().fabs(a),
            Un::Sqrt => self.b.ins().sqrt(a),
            Un::Sign => {
                let zero = self.zero();
                let gt = self.b.ins().fcmp(FloatCC::GreaterThan, a, zero);
                let lt = self.b.ins().fcmp(FloatCC::LessThan, a, zero);
                let m1 = self.minus_one();
                let neg = self.b.ins().select(lt, m1, zero);
                let one = self.one();
                self.b.ins().select(gt, one, neg)
            }
            _ => {
                let (slot, &(_, name, _)) = UN_CALLS
                    .iter()
                    .enumerate()
                    .find(|(_, (o, ..))| *o == op)
                    .ok_or_else(|| JitError::Codegen(format!("no code for {op:?}")))?;
                self.call(slot, name, &[a])?
            }
        })
    }

    fn bin(&mut self, op: Bin, a: Value, b: Value) -> Result<Value, JitError> {
        Ok(match op {
            Bin::Add => self.b.ins().fadd(a, b),
            Bin::Sub => self.b.ins().fsub(a, b),
            Bin::Mul => self.b.ins().fmul(a, b),
            Bin::Div => self.b.ins().fdiv(a, b),
            Bin::Min if cfg!(target_arch = "x86_64") => self.min_max(FloatCC::LessThan, a, b),
            Bin::Max if cfg!(target_arch = "x86_64") => self.min_max(FloatCC::GreaterThan, a, b),
            Bin::Lt => self.flag(FloatCC::LessThan, a, b),
            Bin::Le => self.flag(FloatCC::LessThanOrEqual, a, b),
            Bin::Gt => self.flag(FloatCC::GreaterThan, a, b),
            Bin::Ge => self.flag(FloatCC::GreaterThanOrEqual, a, b),
            Bin::Eq => self.flag(FloatCC::Equal, a, b),
            // Unordered or not equal: Rust's `!=`.
            Bin::Ne => self.flag(FloatCC::NotEqual, a, b),
            Bin::Pow | Bin::Atan2 | Bin::Min | Bin::Max => {
                let (slot, &(_, name, _)) = BIN_CALLS
                    .iter()
                    .enumerate()
                    .find(|(_, (o, ..))| *o == op)
                    .ok_or_else(|| JitError::Codegen(format!("no code for {op:?}")))?;
                self.call(UN_CALLS.len() + slot, name, &[a, b])?
            }
        })
    }
}

/// A select being emitted: where its branches meet, the value of the branch
/// being emitted, the other branch still to do, and the select itself.
struct Pending {
    merge: cranelift_codegen::ir::Block,
    value: Id,
    then_else: Option<(cranelift_codegen::ir::Block, usize, Id)>,
    select: Id,
}

/// One region being emitted, with the nodes computed in it (whose values
/// do not dominate the code after it: forgotten when it ends, so a node
/// computed in several regions is computed again in the next).
struct Frame {
    region: usize,
    at: usize,
    pending: Option<Pending>,
    computed: Vec<Id>,
}

/// Deepest nesting of lazy selects; deeper ones evaluate both branches.
const MAX_LAZY_DEPTH: usize = 16;

/// Most regions one node is computed in (beyond, it is computed once, in
/// their common ancestor).
const MAX_PLACES: usize = 4;

/// Which nodes run unconditionally and which only under one branch of a
/// select: region 0 is unconditional, each lazy select has two child
/// regions, and a node is computed in the regions of its uses, or once in
/// an ancestor of them all when one use is unconditional there. So an
/// `if(c, a, b)` computes only the nodes that the chosen side needs, as the
/// compiled models do with their early-outs, and the results are the tape's.
///
/// A node used under two different selects (a stair's logistic, under the
/// select of the terrain's height and under the one of its slope, which
/// test the same condition) is computed in each branch that uses it: hoisting
/// it to their common ancestor would run it always, where the compiled
/// model runs it only when one of the branches is taken. Such copies are
/// bounded (at most [`MAX_PLACES`] per node, in all no more than the live
/// nodes); past that, and for a node used on both sides of one select (one
/// of them always runs), the node is hoisted.
struct Plan {
    /// The regions each live node is computed in (one, or a few none of
    /// which contains another).
    places: Vec<Vec<usize>>,
    /// Per lazy select: its then and else regions.
    branches: Vec<Option<(usize, usize)>>,
    /// Live nodes of each region, in node order.
    members: Vec<Vec<Id>>,
}

/// The region tree: each region's parent and depth (region 0 the root).
struct Regions {
    parent: Vec<usize>,
    depth: Vec<usize>,
}

impl Regions {
    fn lca(&self, mut a: usize, mut b: usize) -> usize {
        while self.depth[a] > self.depth[b] {
            a = self.parent[a];
        }
        while self.depth[b] > self.depth[a] {
            b = self.parent[b];
        }
        while a != b {
            a = self.parent[a];
            b = self.parent[b];
        }
        a
    }

    /// Whether `a` is `b` or one of its ancestors.
    fn contains(&self, a: usize, mut b: usize) -> bool {
        while self.depth[b] > self.depth[a] {
            b = self.parent[b];
        }
        a == b
    }

    /// Adds region `at` to a node's needs: dropped when a region already
    /// there contains it, replacing the ones it contains.
    fn require(&self, need: &mut Vec<usize>, at: usize) {
        if need.iter().any(|&q| self.contains(q, at)) {
            return;
        }
        need.retain(|&q| !self.contains(at, q));
        need.push(at);
    }
}

impl Plan {
    fn new(graph: &Graph, live: &[bool], outputs: &[Id]) -> Plan {
        let n = graph.len();
        let mut t = Regions {
            parent: vec![0],
            depth: vec![0],
        };
        let mut need: Vec<Vec<usize>> = vec![Vec::new(); n];
        for &o in outputs {
            if let Some(slot) = need.get_mut(o as usize) {
                *slot = vec![0];
            }
        }
        let mut copies_left = live.iter().filter(|&&l| l).count();
        // Then/else region pairs, to tell a node used on both sides of one
        // select (hoist it: one side always runs).
        let mut sibling: Vec<usize> = vec![usize::MAX];
        let mut places: Vec<Vec<usize>> = vec![Vec::new(); n];
        let mut branches = vec![None; n];
        let req = |need: &mut Vec<Vec<usize>>, t: &Regions, x: Id, at: &[usize]| {
            if let Some(slot) = need.get_mut(x as usize) {
                for &r in at {
                    t.require(slot, r);
                }
            }
        };
        for i in (0..n).rev() {
            if !live[i] {
                continue;
            }
            let mut at = std::mem::take(&mut need[i]);
            if at.is_empty() {
                at.push(0);
            }
            let is_select = matches!(graph.node(i as Id), Node::Select(..));
            let both_sides = at.len() == 2 && sibling.get(at[0]) == Some(&at[1]);
            if at.len() > 1 && (is_select || both_sides || at.len() > MAX_PLACES || copies_left < at.len() - 1) {
                // One place: the common ancestor. (A select keeps one place
                // so that its branch regions have one parent.)
                let r = at.iter().copied().reduce(|a, b| t.lca(a, b)).unwrap_or(0);
                at = vec![r];
            } else {
                copies_left -= at.len() - 1;
            }
            match graph.node(i as Id) {
                Node::Un(_, a) => req(&mut need, &t, a, &at),
                Node::Bin(_, a, b) => {
                    req(&mut need, &t, a, &at);
                    req(&mut need, &t, b, &at);
                }
                Node::Select(c, a, b) => {
                    let r = at[0];
                    req(&mut need, &t, c, &at);
                    if t.depth[r] < MAX_LAZY_DEPTH {
                        let (ra, rb) = (t.parent.len(), t.parent.len() + 1);
                        let d = t.depth[r] + 1;
                        t.parent.extend([r, r]);
                        t.depth.extend([d, d]);
                        sibling.extend([rb, ra]);
                        branches[i] = Some((ra, rb));
                        req(&mut need, &t, a, &[ra]);
                        req(&mut need, &t, b, &[rb]);
                    } else {
                        req(&mut need, &t, a, &at);
                        req(&mut need, &t, b, &at);
                    }
                }
                _ => {}
            }
            places[i] = at;
        }
        let mut members = vec![Vec::new(); t.parent.len()];
        for i in 0..n {
            if live[i] {
                for &r in &places[i] {
                    members[r].push(i as Id);
                }
            }
        }
        Plan {
            places,
            branches,
            members,
        }
    }

    /// Whether node `i` is computed unconditionally (so outputs are stored).
    fn unconditional(&self, i: Id) -> bool {
        self.places.get(i as usize).is_some_and(|p| p.as_slice() == [0])
    }
}

/// No partner: the node is not half of a sin/cos pair.
const NO_PARTNER: Id = Id::MAX;

/// For each live sin(a) whose cos(a) is live in the same region (and the
/// reverse), the other's id: both come from one `sincos` call, emitted at
/// the first of the two (the region guarantees it dominates the second).
fn sincos_pairs(graph: &Graph, live: &[bool], plan: &Plan) -> Vec<Id> {
    let n = graph.len();
    let mut partner = vec![NO_PARTNER; n];
    // Per argument: the live sin of it, then the live cos of it.
    let mut sin_of: std::collections::HashMap<Id, Id> = std::collections::HashMap::new();
    for i in 0..n {
        if live[i]
            && let Node::Un(Un::Sin, a) = graph.node(i as Id)
        {
            sin_of.insert(a, i as Id);
        }
    }
    for i in 0..n {
        if live[i]
            && let Node::Un(Un::Cos, a) = graph.node(i as Id)
            && let Some(&s) = sin_of.get(&a)
            && plan.places[s as usize] == plan.places[i]
        {
            partner[s as usize] = i as Id;
            partner[i] = s;
        }
    }
    partner
}

/// Builds one function into `module` (its context and builder context reused
/// across a batch).
fn emit(
    module: &mut JITModule,
    ctx: &mut cranelift_codegen::Context,
    fctx: &mut FunctionBuilderContext,
    graph: &Graph,
    live: &[bool],
    job: &Job<'_>,
    layout: Layout,
) -> Result<(FuncId, usize), JitError> {
    let outputs = job.outputs;
    let ptr = module.target_config().pointer_type();
    module.clear_context(ctx);
    let sig = &mut ctx.func.signature;
    sig.params
        .extend([AbiParam::new(ptr), AbiParam::new(ptr), AbiParam::new(F64)]);
    sig.params.extend([AbiParam::new(ptr); MAX_PARTS]);
    let id = module.declare_anonymous_function(&ctx.func.signature)?;
    // Output slots in node order, so that each is stored right after its
    // node is computed (nothing stays live to the end just to be stored);
    // each with its part and its offset in that part.
    let mut stores: Vec<(Id, usize, usize)> = Vec::with_capacity(outputs.len());
    let mut k = 0;
    for (p, &len) in job.parts.iter().enumerate() {
        for off in 0..len {
            let o = *outputs.get(k).ok_or(JitError::TooLarge)?;
            stores.push((o, p, off));
            k += 1;
        }
    }
    stores.sort_unstable();
    {
        let mut b = FunctionBuilder::new(&mut ctx.func, fctx);
        let block = b.create_block();
        b.append_block_params_for_function_params(block);
        b.switch_to_block(block);
        b.seal_block(block);
        let (xp, up, t, out) = match *b.block_params(block) {
            [x, u, t, o0, o1, o2] => (x, u, t, [o0, o1, o2]),
            _ => return Err(JitError::Codegen("unexpected entry parameters".into())),
        };
        // Aligned, in bounds (see `JitTape::run`): neither load nor store traps.
        let flags = MemFlagsData::trusted();
        let mut e = Emitter {
            b: &mut b,
            module,
            imports: vec![None; SINCOS_SLOT + 1],
            zero: None,
            one: None,
            minus_one: None,
        };
        // Constants the emitter caches are made here, in the entry block,
        // so that they dominate every branch below.
        e.zero();
        e.one();
        e.minus_one();
        let plan = Plan::new(graph, live, outputs);
        let partner = sincos_pairs(graph, live, &plan);
        let mut val: Vec<Option<Value>> = vec![None; graph.len()];
        let mut next = stores.iter().peekable();
        // Regions are emitted depth first with an explicit stack of
        // (region, position in it, the select being completed).
        let mut stack: Vec<Frame> = vec![Frame {
            region: 0,
            at: 0,
            pending: None,
            computed: Vec::new(),
        }];
        while let Some(top) = stack.last_mut() {
            let members = &plan.members[top.region];
            if top.at == members.len() {
                // A branch ends: jump to its select's merge block with its value.
                let done = stack.pop().unwrap_or(Frame {
                    region: 0,
                    at: 0,
                    pending: None,
                    computed: Vec::new(),
                });
                let Some(p) = done.pending else { continue };
                let v = val[p.value as usize].ok_or(JitError::Malformed(p.value))?;
                for &c in &done.computed {
                    val[c as usize] = None;
                }
                e.b.ins().jump(p.merge, &[v.into()]);
                if let Some((else_block, else_region, else_value)) = p.then_else {
                    e.b.switch_to_block(else_block);
                    e.b.seal_block(else_block);
                    stack.push(Frame {
                        region: else_region,
                        at: 0,
                        pending: Some(Pending {
                            merge: p.merge,
                            value: else_value,
                            then_else: None,
                            select: p.select,
                        }),
                        computed: Vec::new(),
                    });
                } else {
                    e.b.switch_to_block(p.merge);
                    e.b.seal_block(p.merge);
                    let id = p.select;
                    let v = e.b.block_params(p.merge)[0];
                    val[id as usize] = Some(v);
                    if let Some(f) = stack.last_mut() {
                        f.computed.push(id);
                    }
                    if plan.unconditional(id) {
                        while let Some(&(_, p, k)) = next.next_if(|&&(o, ..)| o == id) {
                            e.b.ins().store(flags, v, out[p], offset(k)?);
                        }
                    }
                }
                continue;
            }
            let id = members[top.at];
            top.at += 1;
            let get = |x: Id| val.get(x as usize).copied().flatten().ok_or(JitError::Malformed(id));
            let v = match graph.node(id) {
                // The second of a sin/cos pair: computed with the first.
                _ if val[id as usize].is_some() => val[id as usize].ok_or(JitError::Malformed(id))?,
                Node::Un(op @ (Un::Sin | Un::Cos), a) if partner[id as usize] != NO_PARTNER => {
                    let (sin, cos) = e.sincos(get(a)?)?;
                    let other = partner[id as usize];
                    val[other as usize] = Some(if op == Un::Sin { cos } else { sin });
                    top.computed.push(other);
                    if op == Un::Sin { sin } else { cos }
                }
                Node::Const(bits) => e.konst(bits),
                Node::Var(slot) => match slot as usize {
                    s if s < layout.x => e.b.ins().load(F64, flags, xp, offset(s)?),
                    s if s < layout.x + layout.u => e.b.ins().load(F64, flags, up, offset(s - layout.x)?),
                    // `live_nodes` admits only slots below `layout.inputs()`.
                    _ => t,
                },
                Node::Param(_) => return Err(JitError::Param(id)),
                Node::Un(op, a) => e.un(op, get(a)?)?,
                Node::Bin(Bin::Pow, a, x) if graph.value(x).and_then(small_int).is_some() => {
                    let n = graph.value(x).and_then(small_int).unwrap_or(1);
                    e.powi(get(a)?, n)
                }
                Node::Bin(op, a, x) => e.bin(op, get(a)?, get(x)?)?,
                Node::Select(c, a, x) => match plan.branches[id as usize] {
                    // Lazy: only the chosen branch's own nodes run.
                    Some((ra, rb)) => {
                        let c = get(c)?;
                        let zero = e.zero();
                        let nz = e.b.ins().fcmp(FloatCC::NotEqual, c, zero);
                        let (then_block, else_block, merge) =
                            (e.b.create_block(), e.b.create_block(), e.b.create_block());
                        e.b.append_block_param(merge, F64);
                        e.b.ins().brif(nz, then_block, &[], else_block, &[]);
                        e.b.switch_to_block(then_block);
                        e.b.seal_block(then_block);
                        stack.push(Frame {
                            region: ra,
                            at: 0,
                            pending: Some(Pending {
                                merge,
                                value: a,
                                then_else: Some((else_block, rb, x)),
                                select: id,
                            }),
                            computed: Vec::new(),
                        });
                        continue;
                    }
                    None => {
                        let (c, a, x) = (get(c)?, get(a)?, get(x)?);
                        let zero = e.zero();
                        let nz = e.b.ins().fcmp(FloatCC::NotEqual, c, zero);
                        e.b.ins().select(nz, a, x)
                    }
                },
            };
            val[id as usize] = Some(v);
            if let Some(f) = stack.last_mut() {
                f.computed.push(id);
            }
            if plan.unconditional(id) {
                while let Some(&(_, p, k)) = next.next_if(|&&(o, ..)| o == id) {
                    e.b.ins().store(flags, v, out[p], offset(k)?);
                }
            }
        }
        if next.next().is_some() {
            // Every output is live, so this cannot happen.
            return Err(JitError::Codegen("an output was not computed".into()));
        }
        b.ins().return_(&[]);
        b.finalize(module.target_config());
    }
    module.define_function(id, ctx)?;
    let bytes = ctx.compiled_code().map_or(0, |c| c.code_info().total_size as usize);
    Ok((id, bytes))
}

impl JitTape {
    /// Compiles `outputs` of `graph` (which must hold no parameters: see
    /// [`Graph::specialize`]) for `inputs` input slots read from one array.
    pub fn compile(graph: &Graph, outputs: &[Id], inputs: usize) -> Result<JitTape, JitError> {
        let job = Job {
            outputs,
            parts: &[outputs.len()],
        };
        let mut v = Self::compile_batch(graph, &[job], Layout::flat(inputs))?;
        v.pop().ok_or_else(|| JitError::Codegen("no function compiled".into()))
    }

    /// Compiles every job of `graph` into one module: one code generator
    /// set-up and one finalization (one set of pages) for a model's dozens
    /// of functions, which is most of the cost of compiling small ones.
    pub fn compile_batch(graph: &Graph, jobs: &[Job<'_>], layout: Layout) -> Result<Vec<JitTape>, JitError> {
        let inputs = layout.inputs();
        // Every slot must be addressable with a 32-bit offset.
        offset(inputs)?;
        let mut lives = Vec::with_capacity(jobs.len());
        for job in jobs {
            if job.parts.len() > MAX_PARTS || job.parts.iter().sum::<usize>() != job.outputs.len() {
                return Err(JitError::TooLarge);
            }
            offset(job.outputs.len())?;
            lives.push(live_nodes(graph, job.outputs, inputs)?);
        }
        let isa = host_isa()?;
        let build = || -> Result<Vec<JitTape>, JitError> {
            let mut jb = JITBuilder::with_isa(isa, default_libcall_names());
            for &(_, name, f) in UN_CALLS {
                jb.symbol(name, f as *const u8);
            }
            for &(_, name, f) in BIN_CALLS {
                jb.symbol(name, f as *const u8);
            }
            jb.symbol("sac_jit_sincos", sac_jit_sincos as *const u8);
            let mut module = JITModule::new(jb);
            let mut ctx = module.make_context();
            let mut fctx = FunctionBuilderContext::new();
            let emitted: Result<Vec<(FuncId, usize)>, JitError> = jobs
                .iter()
                .zip(&lives)
                .map(|(job, live)| emit(&mut module, &mut ctx, &mut fctx, graph, live, job, layout))
                .collect();
            let ids = match emitted.and_then(|r| module.finalize_definitions().map(|()| r).map_err(JitError::from)) {
                Ok(r) => r,
                Err(e) => {
                    // SAFETY: no pointer to the module's code was taken.
                    unsafe { module.free_memory() };
                    return Err(e);
                }
            };
            let entries: Vec<(Entry, usize)> = ids
                .into_iter()
                .map(|(id, bytes)| {
                    let ptr = module.get_finalized_function(id);
                    // SAFETY: `ptr` is the finalized (executable) code of a
                    // function declared with the parameters of `Entry` (two
                    // pointers, an f64, MAX_PARTS pointers), no results and
                    // the host's default calling convention, which is
                    // `extern "C"`'s. It stays valid while `module` lives,
                    // which each tape's `Arc<Code>` ensures.
                    (unsafe { std::mem::transmute::<*const u8, Entry>(ptr) }, bytes)
                })
                .collect();
            let code = Arc::new(Code {
                module: ManuallyDrop::new(module),
            });
            Ok(jobs
                .iter()
                .zip(entries)
                .map(|(job, (entry, bytes))| {
                    let mut parts = [0; MAX_PARTS];
                    parts[..job.parts.len()].copy_from_slice(job.parts);
                    JitTape {
                        _code: code.clone(),
                        entry,
                        bytes,
                        layout,
                        parts,
                        outputs: job.outputs.len(),
                    }
                })
                .collect())
        };
        // Cranelift reports errors as values, but a panic in it must not take
        // the controller down: the caller falls back to the interpreter. (A
        // module abandoned by a panic leaks its few pages.)
        catch_unwind(AssertUnwindSafe(build)).unwrap_or_else(|_| Err(JitError::Codegen("Cranelift panicked".into())))
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.outputs
    }

    /// The compiled input layout.
    pub fn layout(&self) -> Layout {
        self.layout
    }

    /// Size of the generated machine code in bytes (for diagnostics; the
    /// counterpart of [`Tape::len`](crate::tape::Tape::len)).
    pub fn code_bytes(&self) -> usize {
        self.bytes
    }

    /// Makes sure this thread's scratch buffer fits the outputs (so that the
    /// first `eval_parts` on it does not allocate), as
    /// [`Tape::reserve`](crate::tape::Tape::reserve). Only tapes of more than
    /// [`STACK_SLOTS`] outputs need one.
    pub fn reserve(&self) {
        if self.outputs > STACK_SLOTS {
            let mut buf = take_scratch(&OUT_SCRATCH);
            if buf.len() < self.outputs {
                buf.resize(self.outputs, 0.0);
            }
            put_scratch(&OUT_SCRATCH, buf);
        }
    }

    /// Runs the code on `inputs` (at least the compiled count; extra are
    /// ignored, missing ones read as NaN) and writes the outputs to `out` (as
    /// many as fit).
    #[inline]
    pub fn eval(&self, inputs: &[f64], out: &mut [f64]) {
        if out.len() >= self.outputs {
            // SAFETY: `out` has room for every output, and being a `&mut` it
            // does not overlap `inputs`.
            unsafe { self.run(inputs, out.as_mut_ptr()) }
        } else {
            self.with_outputs(inputs, |v| {
                let k = out.len();
                out.copy_from_slice(&v[..k]);
            });
        }
    }

    /// Like [`JitTape::eval`], the outputs written across `parts` in order
    /// (g then h then D_x f, say).
    #[inline]
    pub fn eval_parts(&self, inputs: &[f64], parts: &mut [&mut [f64]]) {
        if let [only] = parts {
            return self.eval(inputs, only);
        }
        self.with_outputs(inputs, |mut v| {
            for part in parts.iter_mut() {
                let k = part.len().min(v.len());
                part[..k].copy_from_slice(&v[..k]);
                v = &v[k..];
            }
        });
    }

    /// Evaluates with the state, control and time apart, each output part
    /// written straight into its slice of `parts`: the model's path, with
    /// no input array gathered and no output copied when `x`, `u` and the
    /// parts have the compiled sizes (else through [`JitTape::eval_parts`]).
    #[inline(always)]
    pub fn eval_xut(&self, x: &[f64], u: &[f64], t: f64, parts: &mut [&mut [f64]]) {
        let l = self.layout;
        let fits = x.len() >= l.x
            && u.len() >= l.u
            && parts.len() <= MAX_PARTS
            && parts.iter().zip(&self.parts).all(|(p, &n)| p.len() >= n)
            && self.parts[parts.len()..].iter().all(|&n| n == 0);
        if !fits {
            return self.gather_xut(x, u, t, parts);
        }
        let mut out = [std::ptr::null_mut(); MAX_PARTS];
        for (o, p) in out.iter_mut().zip(parts.iter_mut()) {
            *o = p.as_mut_ptr();
        }
        // SAFETY: the code reads `x[..l.x]` and `u[..l.u]` (in bounds, just
        // checked) and writes `out[p][..self.parts[p]]` for each part with a
        // non-zero size, each a distinct `&mut` slice long enough (just
        // checked); parts of size 0 (null here) are never written.
        unsafe { (self.entry)(x.as_ptr(), u.as_ptr(), t, out[0], out[1], out[2]) }
    }

    /// [`JitTape::eval_xut`] for sizes other than the compiled ones: gathers
    /// the inputs (missing ones NaN) and goes through `eval_parts`.
    #[cold]
    #[inline(never)]
    fn gather_xut(&self, x: &[f64], u: &[f64], t: f64, parts: &mut [&mut [f64]]) {
        let l = self.layout;
        let mut inputs = vec![f64::NAN; l.inputs()];
        for (i, v) in x.iter().take(l.x).enumerate() {
            inputs[i] = *v;
        }
        for (i, v) in u.iter().take(l.u).enumerate() {
            inputs[l.x + i] = *v;
        }
        if l.t {
            inputs[l.x + l.u] = t;
        }
        self.eval_parts(&inputs, parts);
    }

    /// Runs the code into a scratch buffer and hands `f` the outputs.
    #[inline]
    fn with_outputs<R>(&self, inputs: &[f64], f: impl FnOnce(&[f64]) -> R) -> R {
        let n = self.outputs;
        if n <= STACK_SLOTS {
            let mut buf = [const { MaybeUninit::<f64>::uninit() }; STACK_SLOTS];
            // SAFETY: `buf` has room for every output and is not `inputs`.
            unsafe { self.run(inputs, buf.as_mut_ptr().cast::<f64>()) };
            // SAFETY: the code stores every output slot `0..n` unconditionally
            // (straight-line code, one store per output, checked in `emit`),
            // so those `n` values are initialized.
            let v = unsafe { std::slice::from_raw_parts(buf.as_ptr().cast::<f64>(), n) };
            f(v)
        } else {
            let mut buf = take_scratch(&OUT_SCRATCH);
            if buf.len() < n {
                buf.resize(n, 0.0);
            }
            // SAFETY: `buf` has room for every output and is not `inputs`.
            unsafe { self.run(inputs, buf.as_mut_ptr()) };
            let r = f(&buf[..n]);
            put_scratch(&OUT_SCRATCH, buf);
            r
        }
    }

    /// Calls the code on one input array laid out as x, u, t, writing the
    /// parts one after another from `out`; short `inputs` are padded with NaN.
    ///
    /// # Safety
    ///
    /// `out` must be valid for writes of `self.outputs` values and must not
    /// overlap `inputs`.
    #[inline]
    unsafe fn run(&self, inputs: &[f64], out: *mut f64) {
        let n = self.layout.inputs();
        let call = |inp: *const f64| {
            let l = self.layout;
            let [a, b, _] = self.parts;
            // SAFETY: `inp` holds `n` inputs (below), so `x` = inp[..l.x], `u` =
            // inp[l.x..][..l.u] and t = inp[l.x + l.u] (read only when
            // `l.t`, then in bounds) are in bounds; the parts are consecutive
            // ranges of `out[..self.outputs]`, valid by the caller's promise.
            unsafe {
                let t = if l.t { *inp.add(l.x + l.u) } else { 0.0 };
                (self.entry)(inp, inp.add(l.x), t, out, out.add(a), out.add(a + b))
            }
        };
        if inputs.len() >= n {
            call(inputs.as_ptr());
        } else if n <= STACK_SLOTS {
            let mut buf = [f64::NAN; STACK_SLOTS];
            buf[..inputs.len()].copy_from_slice(inputs);
            call(buf.as_ptr());
        } else {
            let mut buf = take_scratch(&IN_SCRATCH);
            buf.clear();
            buf.extend_from_slice(inputs);
            buf.resize(n, f64::NAN);
            call(buf.as_ptr());
            put_scratch(&IN_SCRATCH, buf);
        }
    }
}

#[cfg(test)]
mod tests {
    use std::hint::black_box;

    use super::*;
    use crate::tape::Tape;

    const UNS: [Un; 15] = [
        Un::Neg,
        Un::Sin,
        Un::Cos,
        Un::Tan,
        Un::Asin,
        Un::Acos,
        Un::Atan,
        Un::Sinh,
        Un::Cosh,
        Un::Tanh,
        Un::Exp,
        Un::Ln,
        Un::Sqrt,
        Un::Abs,
        Un::Sign,
    ];
    const BINS: [Bin; 14] = [
        Bin::Add,
        Bin::Sub,
        Bin::Mul,
        Bin::Div,
        Bin::Pow,
        Bin::Atan2,
        Bin::Min,
        Bin::Max,
        Bin::Lt,
        Bin::Le,
        Bin::Gt,
        Bin::Ge,
        Bin::Eq,
        Bin::Ne,
    ];
    const SPECIAL: [f64; 12] = [
        0.0,
        -0.0,
        1.0,
        -1.0,
        0.5,
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::NAN,
        f64::MIN_POSITIVE,
        5e-324,
        1e300,
        -1e300,
    ];

    /// splitmix64: deterministic, no dependency.
    struct Rng(u64);

    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^ (z >> 31)
        }
        fn below(&mut self, n: usize) -> usize {
            (self.next() % n as u64) as usize
        }
        fn unit(&mut self) -> f64 {
            (self.next() >> 11) as f64 / (1u64 << 53) as f64
        }
        /// Mostly moderate values, with integers, signed zeros, extremes and
        /// non-finite ones mixed in.
        fn value(&mut self) -> f64 {
            match self.below(20) {
                0..=11 => 6.0 * self.unit() - 3.0,
                12 | 13 => self.below(7) as f64 - 3.0,
                14 => 1e3 * (2.0 * self.unit() - 1.0),
                15 => f64::from_bits(self.next()),
                _ => SPECIAL[self.below(SPECIAL.len())],
            }
        }
        /// A finite value only.
        fn finite(&mut self) -> f64 {
            loop {
                let v = self.value();
                if v.is_finite() {
                    return v;
                }
            }
        }
    }

    fn same(a: f64, b: f64) -> bool {
        a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan())
    }

    /// JitTape and Tape agree at `points` random inputs, through `eval` and
    /// through `eval_parts` with a random split.
    fn check(g: &Graph, outputs: &[Id], inputs: usize, rng: &mut Rng, points: usize, finite: bool) {
        let tape = Tape::compile(g, outputs, inputs);
        let jit = JitTape::compile(g, outputs, inputs).unwrap();
        jit.reserve();
        assert_eq!(jit.outputs(), outputs.len());
        let n = outputs.len();
        let mut x = vec![0.0; inputs + 2];
        let mut want = vec![0.0; n];
        let mut got = vec![0.0; n];
        for _ in 0..points {
            for v in &mut x {
                *v = if finite { rng.finite() } else { rng.value() };
            }
            tape.eval(&x, &mut want);
            got.fill(-7.0);
            jit.eval(&x, &mut got);
            for k in 0..n {
                assert!(
                    same(want[k], got[k]),
                    "output {k} (node {:?}) at {x:?}: tape {} ({:#x}), jit {} ({:#x})",
                    g.node(outputs[k]),
                    want[k],
                    want[k].to_bits(),
                    got[k],
                    got[k].to_bits()
                );
            }
            // The same outputs split across parts (some left short).
            let cut1 = rng.below(n + 1);
            let cut2 = cut1 + rng.below(n + 1 - cut1);
            let (mut p0, mut p1, mut p2) = (vec![0.0; cut1], vec![0.0; cut2 - cut1], vec![0.0; n - cut2]);
            let short = rng.below(3) == 0 && !p2.is_empty();
            if short {
                p2.pop();
            }
            jit.eval_parts(&x, &mut [&mut p0, &mut p1, &mut p2]);
            let all: Vec<f64> = p0.iter().chain(&p1).chain(&p2).copied().collect();
            for k in 0..all.len() {
                assert!(same(want[k], all[k]), "eval_parts output {k}");
            }
        }
        // The model's path: the inputs split into x, u and t, the outputs
        // into parts, two functions in one module (the second the outputs
        // reversed), written straight into the parts.
        if inputs == 0 {
            return;
        }
        let xs = rng.below(inputs);
        let us = inputs - 1 - xs;
        let layout = Layout { x: xs, u: us, t: true };
        let cut1 = rng.below(n + 1);
        let cut2 = cut1 + rng.below(n + 1 - cut1);
        let parts = [cut1, cut2 - cut1, n - cut2];
        let reversed: Vec<Id> = outputs.iter().rev().copied().collect();
        let jobs = [
            Job { outputs, parts: &parts },
            Job {
                outputs: &reversed,
                parts: &[n],
            },
        ];
        let batch = JitTape::compile_batch(g, &jobs, layout).unwrap();
        assert_eq!(batch.len(), 2);
        assert!(Arc::ptr_eq(&batch[0]._code, &batch[1]._code), "one module per batch");
        for _ in 0..points.min(8) {
            for v in &mut x {
                *v = if finite { rng.finite() } else { rng.value() };
            }
            tape.eval(&x, &mut want);
            let (mut p0, mut p1, mut p2) = (vec![-7.0; parts[0]], vec![-7.0; parts[1]], vec![-7.0; parts[2]]);
            let (xv, uv, t) = (&x[..xs], &x[xs..xs + us], x[inputs - 1]);
            batch[0].eval_xut(xv, uv, t, &mut [&mut p0, &mut p1, &mut p2]);
            let all: Vec<f64> = p0.iter().chain(&p1).chain(&p2).copied().collect();
            let mut rev = vec![-7.0; n];
            batch[1].eval_xut(xv, uv, t, &mut [&mut rev]);
            for k in 0..n {
                assert!(same(want[k], all[k]), "eval_xut output {k}");
                assert!(same(want[k], rev[n - 1 - k]), "eval_xut (second function) output {k}");
            }
            // Too short an x: through the gathering path, the same values.
            if xs > 0 {
                let mut again = vec![-7.0; n];
                batch[1].eval_xut(&xv[..xs - 1], uv, t, &mut [&mut again]);
                let mut padded = x.clone();
                padded[xs - 1] = f64::NAN;
                tape.eval(&padded, &mut want);
                for k in 0..n {
                    assert!(same(want[k], again[n - 1 - k]), "short eval_xut output {k}");
                }
            }
        }
    }

    /// A random graph of about `size` nodes over `inputs` inputs, with its
    /// outputs (some derivatives among them).
    fn random_graph(rng: &mut Rng, inputs: u32, size: usize) -> (Graph, Vec<Id>) {
        let mut g = Graph::with_limit(1 << 22);
        let mut pool: Vec<Id> = (0..inputs).map(|i| g.var(i).unwrap()).collect();
        for _ in 0..size {
            let pick = |rng: &mut Rng, pool: &[Id]| {
                if rng.below(2) == 0 {
                    pool[pool.len() - 1 - rng.below(pool.len().min(4))]
                } else {
                    pool[rng.below(pool.len())]
                }
            };
            let a = pick(rng, &pool);
            let id = match rng.below(100) {
                0..=4 => {
                    let v = rng.value();
                    g.konst(v).unwrap()
                }
                5..=34 => g.un(UNS[rng.below(UNS.len())], a).unwrap(),
                35..=44 => {
                    // Constant exponents: small integers (inline), the
                    // borders of `small_int`, and others (powf).
                    let e = match rng.below(6) {
                        0..=3 => rng.below(131) as f64 - 65.0,
                        4 => [0.5, -0.5, 1.5, 2.5, 1e10, -1e10, f64::INFINITY, f64::NAN][rng.below(8)],
                        _ => rng.value(),
                    };
                    let e = g.konst(e).unwrap();
                    g.bin(Bin::Pow, a, e).unwrap()
                }
                45..=89 => {
                    let b = pick(rng, &pool);
                    g.bin(BINS[rng.below(BINS.len())], a, b).unwrap()
                }
                _ => {
                    let (c, b) = (pick(rng, &pool), pick(rng, &pool));
                    g.select(c, a, b).unwrap()
                }
            };
            pool.push(id);
        }
        let mut outputs: Vec<Id> = (0..1 + rng.below(12)).map(|_| pool[rng.below(pool.len())]).collect();
        outputs.push(*pool.last().unwrap());
        // Outputs that are inputs and constants, duplicates included.
        outputs.push(pool[0]);
        outputs.push(g.konst(0.0).unwrap());
        outputs.push(g.konst(-2.5).unwrap());
        outputs.push(outputs[0]);
        // Derivatives, as the model tapes have them.
        let wrt = rng.below(inputs as usize) as u32;
        let d = g.derivatives(wrt).unwrap();
        let roots: Vec<Id> = outputs.clone();
        outputs.extend(roots.iter().map(|&r| d[r as usize]));
        (g, outputs)
    }

    #[test]
    fn a_node_under_two_selects_is_computed_only_in_their_branches() {
        // exp(y) under the then-branches of two selects on one condition (a
        // value and its derivative, say): computed in each branch, not
        // hoisted to run always; a node on both sides of one select, and
        // a node also used unconditionally, are computed once.
        let mut g = Graph::with_limit(1000);
        let x = g.var(0).unwrap();
        let y = g.var(1).unwrap();
        let zero = g.konst(0.0).unwrap();
        let two = g.konst(2.0).unwrap();
        let c = g.bin(Bin::Gt, x, zero).unwrap();
        let e = g.un(Un::Exp, y).unwrap();
        let e2 = g.bin(Bin::Mul, e, two).unwrap();
        let s1 = g.select(c, e, zero).unwrap();
        let s2 = g.select(c, e2, two).unwrap();
        let l = g.un(Un::Ln, y).unwrap();
        let s3 = g.select(c, l, l).unwrap();
        let outputs = [s1, s2, s3];
        let live = live_nodes(&g, &outputs, 2).unwrap();
        let plan = Plan::new(&g, &live, &outputs);
        let (t1, _) = plan.branches[s1 as usize].unwrap();
        let (t2, _) = plan.branches[s2 as usize].unwrap();
        let mut places = plan.places[e as usize].clone();
        places.sort_unstable();
        let mut want = vec![t1, t2];
        want.sort_unstable();
        assert_eq!(places, want, "exp(y) in both then-branches");
        assert_eq!(
            plan.places[l as usize],
            vec![0],
            "ln(y) on both sides of one select: hoisted"
        );
        // An unconditional use wins.
        let out2 = [s1, s2, e];
        let live = live_nodes(&g, &out2, 2).unwrap();
        let plan = Plan::new(&g, &live, &out2);
        assert_eq!(plan.places[e as usize], vec![0]);
        // And the values are the tape's, on both sides of the condition.
        let mut rng = Rng(5);
        check(&g, &outputs, 2, &mut rng, 500, false);
    }

    #[test]
    fn sin_and_cos_of_one_argument_share_a_call_and_keep_their_bits() {
        // sin and cos of the same node (fused into one sincos call), of
        // different nodes (two calls), and only under one branch of a select
        // with its partner outside it (not fused).
        let mut g = Graph::with_limit(1000);
        let x = g.var(0).unwrap();
        let y = g.var(1).unwrap();
        let s = g.un(Un::Sin, x).unwrap();
        let c = g.un(Un::Cos, x).unwrap();
        let cy = g.un(Un::Cos, y).unwrap();
        let xy = g.bin(Bin::Mul, x, y).unwrap();
        let sxy = g.un(Un::Sin, xy).unwrap();
        let cxy = g.un(Un::Cos, xy).unwrap();
        let lazy = g.select(y, cxy, s).unwrap();
        let outputs = [c, s, cy, sxy, lazy];
        let mut rng = Rng(11);
        check(&g, &outputs, 2, &mut rng, 2000, false);
        let jit = JitTape::compile(&g, &outputs, 2).unwrap();
        let mut o = [0.0; 5];
        for a in [0.0, -0.0, 1e300, -1e-310, f64::INFINITY, f64::NAN, 0.5, 1e22] {
            jit.eval(&[a, 0.25], &mut o);
            assert!(same(o[0], a.cos()) && same(o[1], a.sin()), "{a}: {o:?}");
        }
    }

    #[test]
    fn random_graphs_match_the_tape_bit_for_bit() {
        let mut rng = Rng(1);
        for round in 0..160 {
            let inputs = 1 + rng.below(8) as u32;
            let size = 5 + rng.below(if round % 10 == 0 { 400 } else { 80 });
            let (g, outputs) = random_graph(&mut rng, inputs, size);
            check(&g, &outputs, inputs as usize, &mut rng, 40, round % 2 == 0);
        }
    }

    /// A chain of `len` operations, each on the previous result (and an
    /// input), with some intermediate results and a derivative as outputs.
    fn chain(rng: &mut Rng, inputs: u32, len: usize) -> (Graph, Vec<Id>) {
        let mut g = Graph::with_limit(1 << 22);
        let xs: Vec<Id> = (0..inputs).map(|i| g.var(i).unwrap()).collect();
        let mut v = g.un(Un::Sin, xs[0]).unwrap();
        let mut outputs = Vec::new();
        for k in 0..len {
            let x = xs[rng.below(xs.len())];
            v = match rng.below(14) {
                0 => g.bin(Bin::Add, v, x),
                1 => g.bin(Bin::Sub, v, x),
                2 => g.bin(Bin::Mul, v, x),
                3 => g.bin(Bin::Div, v, x),
                4 => {
                    let e = g.konst([2.0, 3.0, 5.0, -1.0, -2.0, 0.5][rng.below(6)]).unwrap();
                    g.bin(Bin::Pow, v, e)
                }
                5 => g.un(Un::Sin, v),
                6 => g.un(Un::Tanh, v),
                7 => g.un(Un::Atan, v),
                8 => g.bin(Bin::Min, v, x),
                9 => g.bin(Bin::Max, x, v),
                10 => g.bin(Bin::Atan2, v, x),
                11 => g.un(Un::Abs, v),
                _ => {
                    let c = g.bin(BINS[8 + rng.below(6)], v, x).unwrap();
                    let w = g.un(Un::Cos, v).unwrap();
                    g.select(c, w, v)
                }
            }
            .unwrap();
            if k % 97 == 0 {
                outputs.push(v);
            }
        }
        outputs.push(v);
        let d = g.derivatives(0).unwrap()[v as usize];
        outputs.push(d);
        (g, outputs)
    }

    #[test]
    fn long_chains_and_many_outputs_match() {
        let mut rng = Rng(2);
        for len in [500, 3000] {
            let (g, outputs) = chain(&mut rng, 3, len);
            let live = g.reachable(&outputs).iter().filter(|l| **l).count();
            assert!(live > 2 * len, "{live} live nodes");
            check(&g, &outputs, 3, &mut rng, 30, false);
            check(&g, &outputs, 3, &mut rng, 30, true);
        }
        // More outputs than the stack buffer (the per-thread one), and more
        // inputs: a 20 × 20 Jacobian-like block.
        let mut g = Graph::with_limit(1 << 20);
        let xs: Vec<Id> = (0..20).map(|i| g.var(i).unwrap()).collect();
        let mut outputs = Vec::new();
        for i in 0..20 {
            for j in 0..20 {
                let p = g.bin(Bin::Mul, xs[i], xs[j]).unwrap();
                let s = g.un(Un::Sin, p).unwrap();
                let c = g.konst((i * 20 + j) as f64).unwrap();
                outputs.push(g.bin(Bin::Add, s, c).unwrap());
            }
        }
        assert!(outputs.len() > STACK_SLOTS);
        check(&g, &outputs, 20, &mut rng, 20, true);
    }

    #[test]
    fn the_builtin_models_tapes_match() {
        let mut rng = Rng(4);
        for &(name, text) in crate::BUILTIN_FILES {
            let program = crate::compile(text).unwrap_or_else(|e| panic!("{name}: {e:?}"));
            let params: Vec<f64> = program.doc.params.iter().map(|p| p.default).collect();
            // The groups `model` compiles, per location and guard.
            let mut groups: Vec<Vec<Id>> = Vec::new();
            for l in &program.locations {
                groups.push(l.f.clone());
                groups.push([&l.g[..], &l.h, &l.jac].concat());
                for g in &l.guards {
                    let conds: Vec<Id> = g.branches.iter().map(|b| b.0).collect();
                    groups.push([&[g.phi][..], &g.grad, &g.reset, &conds, &g.reset_jac].concat());
                }
            }
            let roots = groups.concat();
            let mut s = Graph::with_limit(crate::compile::MAX_NODES);
            let map = program.graph.specialize(&roots, &params, &mut s).unwrap();
            let inputs = program.n + program.m + 1;
            let mut at = 0;
            for group in &groups {
                let outs = &map[at..at + group.len()];
                at += group.len();
                check(&s, outs, inputs, &mut rng, 200, true);
            }
        }
    }

    #[test]
    fn integer_powers_are_powi() {
        let mut g = Graph::with_limit(1000);
        let x = g.var(0).unwrap();
        let ns: Vec<i32> = (-64..=64).collect();
        let outputs: Vec<Id> = ns
            .iter()
            .map(|&n| {
                let e = g.konst(n as f64).unwrap();
                g.bin(Bin::Pow, x, e).unwrap()
            })
            .collect();
        let jit = JitTape::compile(&g, &outputs, 1).unwrap();
        let tape = Tape::compile(&g, &outputs, 1);
        let mut rng = Rng(3);
        let mut got = vec![0.0; outputs.len()];
        let mut want = vec![0.0; outputs.len()];
        for t in 0..20_000 {
            let a = match t % 4 {
                0 => 2.0 * rng.unit() - 1.0,
                1 => 1.0 + 1e-3 * (2.0 * rng.unit() - 1.0),
                2 => rng.finite(),
                _ => f64::from_bits(rng.next()),
            };
            jit.eval(&[a], &mut got);
            tape.eval(&[a], &mut want);
            for (k, &n) in ns.iter().enumerate() {
                let p = black_box(a).powi(black_box(n));
                assert!(same(got[k], p), "{a:e}^{n}: jit {:e}, powi {p:e}", got[k]);
                assert!(same(want[k], p), "{a:e}^{n}: tape {:e}, powi {p:e}", want[k]);
            }
        }
        // An exponent computed at run time goes through `small_int` too.
        let y = g.var(1).unwrap();
        let p = g.bin(Bin::Pow, x, y).unwrap();
        let jit = JitTape::compile(&g, &[p], 2).unwrap();
        for _ in 0..2000 {
            let a = rng.finite();
            let n = rng.below(141) as f64 - 70.0;
            let e = if rng.below(4) == 0 { n + 0.5 } else { n };
            let mut out = [0.0];
            jit.eval(&[a, e], &mut out);
            assert!(same(out[0], apply_bin(Bin::Pow, a, e)), "{a}^{e}");
        }
    }

    #[test]
    fn special_values_of_every_operation() {
        let mut g = Graph::with_limit(1000);
        let (x, y, z) = (g.var(0).unwrap(), g.var(1).unwrap(), g.var(2).unwrap());
        let mut outputs: Vec<Id> = UNS.iter().map(|&op| g.un(op, x).unwrap()).collect();
        for &op in &BINS {
            outputs.push(g.bin(op, x, y).unwrap());
            outputs.push(g.bin(op, y, x).unwrap());
        }
        outputs.push(g.select(x, y, z).unwrap());
        let jit = JitTape::compile(&g, &outputs, 3).unwrap();
        let tape = Tape::compile(&g, &outputs, 3);
        let mut got = vec![0.0; outputs.len()];
        let mut want = vec![0.0; outputs.len()];
        for &a in &SPECIAL {
            for &b in &SPECIAL {
                jit.eval(&[a, b, 7.0], &mut got);
                tape.eval(&[a, b, 7.0], &mut want);
                for k in 0..outputs.len() {
                    let w = g.eval(outputs[k], &[a, b, 7.0], &[]);
                    assert!(same(got[k], want[k]), "{:?} at ({a}, {b})", g.node(outputs[k]));
                    assert!(same(got[k], w), "{:?} at ({a}, {b}) vs graph", g.node(outputs[k]));
                }
            }
        }
        // Signed zeros are told apart: the bits of min/max at ±0 are the tape's.
        let m = g.bin(Bin::Min, x, y).unwrap();
        let jit = JitTape::compile(&g, &[m], 2).unwrap();
        let mut o = [1.0];
        jit.eval(&[-0.0, 0.0], &mut o);
        assert_eq!(o[0].to_bits(), (-0.0f64).min(black_box(0.0)).to_bits());
    }

    #[test]
    fn unsupported_graphs_are_errors_not_panics() {
        let mut g = Graph::with_limit(100);
        let x = g.var(0).unwrap();
        let p = g.param(0).unwrap();
        let s = g.bin(Bin::Add, x, p).unwrap();
        assert_eq!(JitTape::compile(&g, &[s], 1).unwrap_err(), JitError::Param(p));
        let y = g.var(5).unwrap();
        assert!(matches!(
            JitTape::compile(&g, &[y], 2),
            Err(JitError::InputOutOfRange { slot: 5, .. })
        ));
        assert_eq!(JitTape::compile(&g, &[999], 1).unwrap_err(), JitError::Malformed(999));
        // `select` does not look at its branches: a dangling one is possible.
        let bad = g.select(x, x, 77).unwrap();
        assert_eq!(JitTape::compile(&g, &[bad], 1).unwrap_err(), JitError::Malformed(bad));
        // Nothing wrong with no outputs, or no inputs.
        let none = JitTape::compile(&g, &[], 1).unwrap();
        none.eval(&[1.0], &mut []);
        let c = g.konst(4.0).unwrap();
        let k = JitTape::compile(&g, &[c], 0).unwrap();
        let mut o = [0.0];
        k.eval(&[], &mut o);
        assert_eq!(o, [4.0]);
    }

    #[test]
    fn short_slices_are_handled_like_the_tape() {
        let mut g = Graph::with_limit(100);
        let x = g.var(0).unwrap();
        let y = g.var(1).unwrap();
        let s = g.bin(Bin::Add, x, y).unwrap();
        let d = g.bin(Bin::Sub, x, y).unwrap();
        let jit = JitTape::compile(&g, &[s, d, x], 2).unwrap();
        // Fewer outputs asked for: the first ones.
        let mut o = [0.0; 2];
        jit.eval(&[3.0, 1.0], &mut o);
        assert_eq!(o, [4.0, 2.0]);
        // Extra inputs are ignored; missing ones read as NaN.
        let mut o = [0.0; 3];
        jit.eval(&[3.0, 1.0, 99.0], &mut o);
        assert_eq!(o, [4.0, 2.0, 3.0]);
        jit.eval(&[3.0], &mut o);
        assert!(o[0].is_nan() && o[1].is_nan() && o[2] == 3.0);
        // Parts: longer than the outputs, empty, single.
        let (mut a, mut b, mut c) = ([0.0; 1], [0.0; 0], [9.0; 4]);
        jit.eval_parts(&[3.0, 1.0], &mut [&mut a, &mut b, &mut c]);
        assert_eq!((a, c), ([4.0], [2.0, 3.0, 9.0, 9.0]));
        let mut one = [0.0; 3];
        jit.eval_parts(&[3.0, 1.0], &mut [&mut one]);
        assert_eq!(one, [4.0, 2.0, 3.0]);
    }

    #[test]
    fn tapes_are_shared_across_threads_and_freed() {
        fn shareable<T: Send + Sync + fmt::Debug + Clone + 'static>() {}
        shareable::<JitTape>();
        let mut g = Graph::with_limit(1000);
        let x = g.var(0).unwrap();
        let s = g.un(Un::Sin, x).unwrap();
        let jit = JitTape::compile(&g, &[s], 1).unwrap();
        assert!(format!("{jit:?}").contains("outputs: 1"));
        let clone = jit.clone();
        let h = std::thread::spawn(move || {
            let mut o = [0.0];
            for i in 0..1000 {
                clone.eval(&[i as f64], &mut o);
                assert_eq!(o[0], (i as f64).sin());
            }
        });
        let mut o = [0.0];
        jit.eval(&[0.5], &mut o);
        h.join().unwrap();
        drop(jit);
        // Built and dropped many times: the memory goes back each time.
        for i in 0..200 {
            let c = g.konst(i as f64).unwrap();
            let p = g.bin(Bin::Mul, s, c).unwrap();
            let t = JitTape::compile(&g, &[p], 1).unwrap();
            t.eval(&[1.0], &mut o);
            assert_eq!(o[0], 1.0f64.sin() * i as f64);
        }
    }
}
