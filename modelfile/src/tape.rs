//! The register tape: a specialized graph flattened into straight-line
//! instructions over a small register file, evaluated without allocation.
//!
//! Registers `0..inputs` hold the inputs, then come the constants (loaded
//! once per evaluation, a short copy) and the temporaries, which are reused
//! once their last reader has run (linear-scan allocation over the
//! topological order), so the register file stays small and in L1.

use std::cell::RefCell;

use crate::graph::{Bin, Graph, Id, Node, Un, apply_bin, apply_un, small_int};

#[derive(Clone, Copy, Debug, PartialEq)]
enum Op {
    Un(Un),
    Bin(Bin),
    Powi(i32),
    Select,
}

#[derive(Clone, Copy, Debug, PartialEq)]
struct Ins {
    op: Op,
    dst: u32,
    a: u32,
    b: u32,
    c: u32,
}

/// A compiled evaluation program.
#[derive(Clone, Debug, PartialEq)]
pub struct Tape {
    inputs: usize,
    consts: Vec<f64>,
    regs: usize,
    ins: Vec<Ins>,
    outputs: Vec<u32>,
}

thread_local! {
    // One register file per thread, grown to the largest tape it has run:
    // evaluation allocates only the first time a thread meets a bigger tape.
    static REGS: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
}

impl Tape {
    /// Compiles `outputs` of `graph` (which must hold no parameters: see
    /// [`Graph::specialize`]) for `inputs` input slots.
    pub fn compile(graph: &Graph, outputs: &[Id], inputs: usize) -> Tape {
        let n = graph.len();
        let live = graph.reachable(outputs);
        // Last reader of each node (usize::MAX for outputs: live to the end).
        let mut last = vec![0usize; n];
        for i in 0..n {
            if !live[i] {
                continue;
            }
            let mut read = |x: Id| last[x as usize] = last[x as usize].max(i);
            match graph.node(i as Id) {
                Node::Un(_, a) => read(a),
                Node::Bin(_, a, b) => {
                    read(a);
                    read(b);
                }
                Node::Select(c, a, b) => {
                    read(c);
                    read(a);
                    read(b);
                }
                _ => {}
            }
        }
        for &o in outputs {
            last[o as usize] = usize::MAX;
        }
        let mut consts = Vec::new();
        let mut reg = vec![u32::MAX; n];
        // Constants first (fixed registers after the inputs).
        for i in 0..n {
            if !live[i] {
                continue;
            }
            // Parameters must have been specialized away; a stray one reads NaN.
            let value = match graph.node(i as Id) {
                Node::Const(b) => f64::from_bits(b),
                Node::Param(_) => f64::NAN,
                _ => continue,
            };
            reg[i] = (inputs + consts.len()) as u32;
            consts.push(value);
        }
        let base = inputs + consts.len();
        let mut free: Vec<u32> = Vec::new();
        let mut top = base;
        let mut ins = Vec::new();
        // Registers whose last reader is instruction i, freed after it runs.
        let mut dying: Vec<Vec<u32>> = vec![Vec::new(); n];
        for i in 0..n {
            if !live[i] {
                continue;
            }
            let node = graph.node(i as Id);
            if let Node::Var(v) = node {
                reg[i] = v;
                continue;
            }
            if let Node::Const(_) | Node::Param(_) = node {
                continue;
            }
            let r = |x: Id| reg[x as usize];
            let (op, a, b, c) = match node {
                Node::Un(op, a) => (Op::Un(op), r(a), 0, 0),
                Node::Bin(Bin::Pow, a, b) if graph.value(b).and_then(small_int).is_some() => {
                    let k = graph.value(b).and_then(small_int).unwrap_or(1);
                    (Op::Powi(k), r(a), 0, 0)
                }
                Node::Bin(op, a, b) => (Op::Bin(op), r(a), r(b), 0),
                Node::Select(cnd, a, b) => (Op::Select, r(cnd), r(a), r(b)),
                Node::Var(_) | Node::Const(_) | Node::Param(_) => continue,
            };
            // Free the operands this instruction reads for the last time
            // before choosing its destination: dst may reuse one of them.
            for x in dying[i].drain(..) {
                free.push(x);
            }
            let dst = match free.pop() {
                Some(x) => x,
                None => {
                    top += 1;
                    (top - 1) as u32
                }
            };
            reg[i] = dst;
            if last[i] != usize::MAX && last[i] > i {
                dying[last[i]].push(dst);
            } else if last[i] <= i {
                // Read by nobody later (cannot happen for live nodes except outputs).
                free.push(dst);
            }
            ins.push(Ins { op, dst, a, b, c });
        }
        // Only temporaries ever enter `dying`: inputs and constants keep their
        // registers for the whole run.
        Tape {
            inputs,
            regs: top.max(base),
            outputs: outputs.iter().map(|&o| reg[o as usize]).collect(),
            consts,
            ins,
        }
    }

    /// Number of instructions.
    pub fn len(&self) -> usize {
        self.ins.len()
    }

    /// Whether the tape has no instructions (every output an input or a constant).
    pub fn is_empty(&self) -> bool {
        self.ins.is_empty()
    }

    /// Size of the register file.
    pub fn registers(&self) -> usize {
        self.regs
    }

    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.outputs.len()
    }

    /// Makes sure this thread's register file fits the tape (so the first
    /// evaluation on it does not allocate).
    pub fn reserve(&self) {
        REGS.with(|r| {
            let mut r = r.borrow_mut();
            if r.len() < self.regs {
                r.resize(self.regs, 0.0);
            }
        });
    }

    /// Runs the tape on `inputs` (at least the compiled count; extra are
    /// ignored) and writes the outputs to `out` (as many as fit).
    #[inline]
    pub fn eval(&self, inputs: &[f64], out: &mut [f64]) {
        REGS.with(|r| {
            let mut r = r.borrow_mut();
            if r.len() < self.regs {
                r.resize(self.regs, 0.0);
            }
            self.run(&mut r[..self.regs], inputs, out);
        });
    }

    /// Like [`Tape::eval`], the outputs written across `parts` in order
    /// (g then h then D_x f, say), so they land in their matrices directly.
    #[inline]
    pub fn eval_parts(&self, inputs: &[f64], parts: &mut [&mut [f64]]) {
        REGS.with(|r| {
            let mut r = r.borrow_mut();
            if r.len() < self.regs {
                r.resize(self.regs, 0.0);
            }
            let r = &mut r[..self.regs];
            self.run(r, inputs, &mut []);
            let mut regs = self.outputs.iter();
            for part in parts.iter_mut() {
                for (o, reg) in part.iter_mut().zip(&mut regs) {
                    *o = r[*reg as usize];
                }
            }
        });
    }

    #[inline]
    fn run(&self, r: &mut [f64], inputs: &[f64], out: &mut [f64]) {
        let k = self.inputs.min(inputs.len());
        r[..k].copy_from_slice(&inputs[..k]);
        r[self.inputs..self.inputs + self.consts.len()].copy_from_slice(&self.consts);
        for i in &self.ins {
            let a = r[i.a as usize];
            let v = match i.op {
                Op::Bin(Bin::Add) => a + r[i.b as usize],
                Op::Bin(Bin::Mul) => a * r[i.b as usize],
                Op::Bin(Bin::Sub) => a - r[i.b as usize],
                Op::Bin(Bin::Div) => a / r[i.b as usize],
                Op::Un(Un::Neg) => -a,
                Op::Powi(n) => a.powi(n),
                Op::Un(op) => apply_un(op, a),
                Op::Bin(op) => apply_bin(op, a, r[i.b as usize]),
                Op::Select => {
                    if a != 0.0 {
                        r[i.b as usize]
                    } else {
                        r[i.c as usize]
                    }
                }
            };
            r[i.dst as usize] = v;
        }
        for (o, &reg) in out.iter_mut().zip(&self.outputs) {
            *o = r[reg as usize];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_tape_matches_the_graph_and_reuses_registers() {
        let mut g = Graph::with_limit(10_000);
        let x = g.var(0).unwrap();
        let y = g.var(1).unwrap();
        // A long sum of short-lived products: needs few registers.
        let mut acc = g.konst(0.0).unwrap();
        for k in 1..200 {
            let c = g.konst(k as f64).unwrap();
            let p = g.bin(Bin::Mul, x, c).unwrap();
            let s = g.un(Un::Sin, p).unwrap();
            let q = g.bin(Bin::Mul, s, y).unwrap();
            acc = g.bin(Bin::Add, acc, q).unwrap();
        }
        let three = g.konst(3.0).unwrap();
        let cube = g.bin(Bin::Pow, acc, three).unwrap();
        let cond = g.bin(Bin::Gt, x, y).unwrap();
        let sel = g.select(cond, cube, y).unwrap();
        let t = Tape::compile(&g, &[acc, sel, x], 2);
        assert!(t.registers() < 2 + 200 + 10, "{} registers", t.registers());
        for &(a, b) in &[(0.3, 0.1), (0.1, 0.3)] {
            let mut out = [0.0; 3];
            t.eval(&[a, b], &mut out);
            assert_eq!(out[0], g.eval(acc, &[a, b], &[]));
            assert_eq!(out[1], g.eval(sel, &[a, b], &[]));
            assert_eq!(out[2], a);
        }
    }
}
