//! The expression graph: a hash-consed DAG (every distinct subexpression is
//! one node, which is common-subexpression elimination for free), simplified
//! as it is built, and differentiated symbolically.
//!
//! Simplification keeps floating-point meaning: it folds constants with the
//! same arithmetic the tape runs, drops additions of 0 and multiplications
//! by 1, orders the operands of commutative operations (exact in IEEE 754)
//! and never re-associates. One liberty is taken, as every symbolic tool
//! does: `0 · a = 0` even where `a` would be ∞ or NaN, so that derivatives of
//! terms that do not depend on a variable vanish.
//!
//! Nodes only refer to earlier nodes, so the node order is a topological
//! order: every pass here is a forward sweep, never a recursion, and a deep
//! chain of definitions cannot overflow the stack.

/// A node's index in its graph.
pub type Id = u32;

/// Unary operations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Un {
    /// −a
    Neg,
    /// sin
    Sin,
    /// cos
    Cos,
    /// tan
    Tan,
    /// asin
    Asin,
    /// acos
    Acos,
    /// atan
    Atan,
    /// sinh
    Sinh,
    /// cosh
    Cosh,
    /// tanh
    Tanh,
    /// exp
    Exp,
    /// natural logarithm
    Ln,
    /// square root
    Sqrt,
    /// |a|
    Abs,
    /// −1, 0 or 1
    Sign,
}

/// Binary operations.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Bin {
    /// a + b
    Add,
    /// a − b
    Sub,
    /// a · b
    Mul,
    /// a / b
    Div,
    /// a^b (an integer constant b runs as repeated multiplication)
    Pow,
    /// atan2(a, b)
    Atan2,
    /// min(a, b)
    Min,
    /// max(a, b)
    Max,
    /// 1 if a < b else 0
    Lt,
    /// 1 if a ≤ b else 0
    Le,
    /// 1 if a > b else 0
    Gt,
    /// 1 if a ≥ b else 0
    Ge,
    /// 1 if a = b else 0
    Eq,
    /// 1 if a ≠ b else 0
    Ne,
}

/// One node.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Node {
    /// A constant (its bits, so that nodes hash).
    Const(u64),
    /// An input slot (a state, a control, the time).
    Var(u32),
    /// A parameter, replaced by its value when a controller is built.
    Param(u32),
    /// f(a).
    Un(Un, Id),
    /// f(a, b).
    Bin(Bin, Id, Id),
    /// `if(c, a, b)`: a where c ≠ 0, else b.
    Select(Id, Id, Id),
}

/// The graph grew past its node limit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TooLarge;

/// A hash-consed expression DAG.
#[derive(Clone, Debug, Default)]
pub struct Graph {
    nodes: Vec<Node>,
    index: foldhash::HashMap<Node, Id>,
    limit: usize,
}

/// a^n for an integer n by the same multiplications `f64::powi` performs, so
/// the tape and constant folding agree.
#[inline]
pub fn powi(a: f64, n: i32) -> f64 {
    a.powi(n)
}

/// The exponent of `x^b` as a small integer, when it is one.
#[inline]
pub fn small_int(b: f64) -> Option<i32> {
    (b.fract() == 0.0 && b.abs() <= 64.0).then_some(b as i32)
}

/// Evaluates a unary operation (shared by folding and the tape).
#[inline(always)]
pub fn apply_un(op: Un, a: f64) -> f64 {
    match op {
        Un::Neg => -a,
        Un::Sin => a.sin(),
        Un::Cos => a.cos(),
        Un::Tan => a.tan(),
        Un::Asin => a.asin(),
        Un::Acos => a.acos(),
        Un::Atan => a.atan(),
        Un::Sinh => a.sinh(),
        Un::Cosh => a.cosh(),
        Un::Tanh => a.tanh(),
        Un::Exp => a.exp(),
        Un::Ln => a.ln(),
        Un::Sqrt => a.sqrt(),
        Un::Abs => a.abs(),
        Un::Sign => {
            if a > 0.0 {
                1.0
            } else if a < 0.0 {
                -1.0
            } else {
                0.0
            }
        }
    }
}

/// Evaluates a binary operation (shared by folding and the tape).
#[inline(always)]
pub fn apply_bin(op: Bin, a: f64, b: f64) -> f64 {
    let flag = |c: bool| if c { 1.0 } else { 0.0 };
    match op {
        Bin::Add => a + b,
        Bin::Sub => a - b,
        Bin::Mul => a * b,
        Bin::Div => a / b,
        Bin::Pow => match small_int(b) {
            Some(n) => powi(a, n),
            None => a.powf(b),
        },
        Bin::Atan2 => a.atan2(b),
        Bin::Min => a.min(b),
        Bin::Max => a.max(b),
        Bin::Lt => flag(a < b),
        Bin::Le => flag(a <= b),
        Bin::Gt => flag(a > b),
        Bin::Ge => flag(a >= b),
        Bin::Eq => flag(a == b),
        Bin::Ne => flag(a != b),
    }
}

impl Graph {
    /// An empty graph that refuses to grow past `limit` nodes.
    pub fn with_limit(limit: usize) -> Self {
        Graph {
            nodes: Vec::new(),
            index: foldhash::HashMap::default(),
            limit,
        }
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the graph has no nodes.
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// The node `id`.
    pub fn node(&self, id: Id) -> Node {
        self.nodes[id as usize]
    }

    /// The constant value of `id`, if it is a constant.
    pub fn value(&self, id: Id) -> Option<f64> {
        match self.node(id) {
            Node::Const(b) => Some(f64::from_bits(b)),
            _ => None,
        }
    }

    fn is(&self, id: Id, v: f64) -> bool {
        self.value(id) == Some(v)
    }

    fn push(&mut self, n: Node) -> Result<Id, TooLarge> {
        if let Some(&id) = self.index.get(&n) {
            return Ok(id);
        }
        if self.nodes.len() >= self.limit {
            return Err(TooLarge);
        }
        let id = self.nodes.len() as Id;
        self.nodes.push(n);
        self.index.insert(n, id);
        Ok(id)
    }

    /// A constant. −0 is kept apart from +0 (their bits differ), NaN is one node.
    pub fn konst(&mut self, v: f64) -> Result<Id, TooLarge> {
        let v = if v.is_nan() { f64::NAN } else { v };
        self.push(Node::Const(v.to_bits()))
    }

    /// Input slot `i`.
    pub fn var(&mut self, i: u32) -> Result<Id, TooLarge> {
        self.push(Node::Var(i))
    }

    /// Parameter `i`.
    pub fn param(&mut self, i: u32) -> Result<Id, TooLarge> {
        self.push(Node::Param(i))
    }

    /// f(a), simplified.
    pub fn un(&mut self, op: Un, a: Id) -> Result<Id, TooLarge> {
        if let Some(x) = self.value(a) {
            return self.konst(apply_un(op, x));
        }
        if op == Un::Neg
            && let Node::Un(Un::Neg, inner) = self.node(a)
        {
            return Ok(inner);
        }
        self.push(Node::Un(op, a))
    }

    /// −a.
    pub fn neg(&mut self, a: Id) -> Result<Id, TooLarge> {
        self.un(Un::Neg, a)
    }

    /// f(a, b), simplified.
    pub fn bin(&mut self, op: Bin, a: Id, b: Id) -> Result<Id, TooLarge> {
        if let (Some(x), Some(y)) = (self.value(a), self.value(b)) {
            return self.konst(apply_bin(op, x, y));
        }
        match op {
            Bin::Add => {
                if self.is(a, 0.0) {
                    return Ok(b);
                }
                if self.is(b, 0.0) {
                    return Ok(a);
                }
            }
            Bin::Sub => {
                if self.is(b, 0.0) {
                    return Ok(a);
                }
                if self.is(a, 0.0) {
                    return self.neg(b);
                }
                if a == b {
                    return self.konst(0.0);
                }
            }
            Bin::Mul => {
                if self.is(a, 0.0) || self.is(b, 0.0) {
                    return self.konst(0.0);
                }
                if self.is(a, 1.0) {
                    return Ok(b);
                }
                if self.is(b, 1.0) {
                    return Ok(a);
                }
                if self.is(a, -1.0) {
                    return self.neg(b);
                }
                if self.is(b, -1.0) {
                    return self.neg(a);
                }
            }
            Bin::Div => {
                if self.is(a, 0.0) {
                    return self.konst(0.0);
                }
                if self.is(b, 1.0) {
                    return Ok(a);
                }
            }
            Bin::Pow => {
                if self.is(b, 1.0) {
                    return Ok(a);
                }
                if self.is(b, 0.0) {
                    return self.konst(1.0);
                }
            }
            Bin::Min | Bin::Max if a == b => return Ok(a),
            _ => {}
        }
        // Commutative operations are exact in either order: one order, one node.
        let (a, b) = match op {
            Bin::Add | Bin::Mul | Bin::Min | Bin::Max | Bin::Eq | Bin::Ne if b < a => (b, a),
            _ => (a, b),
        };
        self.push(Node::Bin(op, a, b))
    }

    /// `if(c, a, b)`, simplified.
    pub fn select(&mut self, c: Id, a: Id, b: Id) -> Result<Id, TooLarge> {
        if let Some(v) = self.value(c) {
            return Ok(if v != 0.0 { a } else { b });
        }
        if a == b {
            return Ok(a);
        }
        self.push(Node::Select(c, a, b))
    }

    /// For every node, whether it depends on one of the input slots `vars`.
    pub fn depends_on(&self, vars: impl Fn(u32) -> bool) -> Vec<bool> {
        let mut d = vec![false; self.nodes.len()];
        for (i, n) in self.nodes.iter().enumerate() {
            d[i] = match *n {
                Node::Const(_) | Node::Param(_) => false,
                Node::Var(v) => vars(v),
                Node::Un(_, a) => d[a as usize],
                Node::Bin(_, a, b) => d[a as usize] || d[b as usize],
                Node::Select(c, a, b) => d[c as usize] || d[a as usize] || d[b as usize],
            };
        }
        d
    }

    /// ∂/∂(input `wrt`) of every node in `0..len()` at call time, as a forward
    /// sweep; the derivatives are new nodes of the same graph. `None` for a
    /// node is zero.
    pub fn derivatives(&mut self, wrt: u32) -> Result<Vec<Id>, TooLarge> {
        let n = self.nodes.len();
        let zero = self.konst(0.0)?;
        let one = self.konst(1.0)?;
        let dep = self.depends_on(|v| v == wrt);
        let mut d = vec![zero; n];
        for i in 0..n {
            if !dep[i] {
                continue;
            }
            let id = i as Id;
            d[i] = match self.nodes[i] {
                Node::Const(_) | Node::Param(_) => zero,
                Node::Var(_) => one,
                Node::Un(Un::Neg, a) => self.neg(d[a as usize])?,
                Node::Un(op, a) => {
                    let da = d[a as usize];
                    let k = match op {
                        Un::Neg => zero,
                        Un::Sin => self.un(Un::Cos, a)?,
                        Un::Cos => {
                            let s = self.un(Un::Sin, a)?;
                            self.neg(s)?
                        }
                        Un::Tan => {
                            // 1 + tan²
                            let t2 = self.bin(Bin::Mul, id, id)?;
                            self.bin(Bin::Add, one, t2)?
                        }
                        Un::Asin | Un::Acos => {
                            let a2 = self.bin(Bin::Mul, a, a)?;
                            let r = self.bin(Bin::Sub, one, a2)?;
                            let s = self.un(Un::Sqrt, r)?;
                            let inv = self.bin(Bin::Div, one, s)?;
                            if op == Un::Acos { self.neg(inv)? } else { inv }
                        }
                        Un::Atan => {
                            let a2 = self.bin(Bin::Mul, a, a)?;
                            let r = self.bin(Bin::Add, one, a2)?;
                            self.bin(Bin::Div, one, r)?
                        }
                        Un::Sinh => self.un(Un::Cosh, a)?,
                        Un::Cosh => self.un(Un::Sinh, a)?,
                        Un::Tanh => {
                            let t2 = self.bin(Bin::Mul, id, id)?;
                            self.bin(Bin::Sub, one, t2)?
                        }
                        Un::Exp => id,
                        Un::Ln => self.bin(Bin::Div, one, a)?,
                        Un::Sqrt => {
                            let two = self.konst(2.0)?;
                            let den = self.bin(Bin::Mul, two, id)?;
                            self.bin(Bin::Div, one, den)?
                        }
                        Un::Abs => self.un(Un::Sign, a)?,
                        Un::Sign => zero,
                    };
                    self.bin(Bin::Mul, k, da)?
                }
                Node::Bin(op, a, b) => {
                    let (da, db) = (d[a as usize], d[b as usize]);
                    match op {
                        Bin::Add => self.bin(Bin::Add, da, db)?,
                        Bin::Sub => self.bin(Bin::Sub, da, db)?,
                        Bin::Mul => {
                            let l = self.bin(Bin::Mul, da, b)?;
                            let r = self.bin(Bin::Mul, a, db)?;
                            self.bin(Bin::Add, l, r)?
                        }
                        Bin::Div => {
                            // (da − (a/b)·db) / b, reusing the quotient node.
                            let q = self.bin(Bin::Mul, id, db)?;
                            let num = self.bin(Bin::Sub, da, q)?;
                            self.bin(Bin::Div, num, b)?
                        }
                        Bin::Pow => {
                            if db == zero && self.value(b).is_none() {
                                // An exponent that does not depend on the variable (a
                                // parameter): the power rule b·a^(b−1)·da, which is
                                // finite at a = 0 where the general rule is 0·∞.
                                let b1 = self.bin(Bin::Sub, b, one)?;
                                let p = self.bin(Bin::Pow, a, b1)?;
                                let k = self.bin(Bin::Mul, b, p)?;
                                self.bin(Bin::Mul, k, da)?
                            } else if let Some(c) = self.value(b) {
                                // c · a^(c−1) · da
                                let c1 = self.konst(c - 1.0)?;
                                let p = self.bin(Bin::Pow, a, c1)?;
                                let cc = self.konst(c)?;
                                let k = self.bin(Bin::Mul, cc, p)?;
                                self.bin(Bin::Mul, k, da)?
                            } else {
                                // a^b · (db · ln a + b · da / a)
                                let ln = self.un(Un::Ln, a)?;
                                let t1 = self.bin(Bin::Mul, db, ln)?;
                                let ba = self.bin(Bin::Div, b, a)?;
                                let t2 = self.bin(Bin::Mul, ba, da)?;
                                let s = self.bin(Bin::Add, t1, t2)?;
                                self.bin(Bin::Mul, id, s)?
                            }
                        }
                        Bin::Atan2 => {
                            // atan2(y, x): (x dy − y dx) / (x² + y²)
                            let (y, x) = (a, b);
                            let l = self.bin(Bin::Mul, x, da)?;
                            let r = self.bin(Bin::Mul, y, db)?;
                            let num = self.bin(Bin::Sub, l, r)?;
                            let x2 = self.bin(Bin::Mul, x, x)?;
                            let y2 = self.bin(Bin::Mul, y, y)?;
                            let den = self.bin(Bin::Add, x2, y2)?;
                            self.bin(Bin::Div, num, den)?
                        }
                        Bin::Min => {
                            let c = self.bin(Bin::Le, a, b)?;
                            self.select(c, da, db)?
                        }
                        Bin::Max => {
                            let c = self.bin(Bin::Ge, a, b)?;
                            self.select(c, da, db)?
                        }
                        _ => zero,
                    }
                }
                Node::Select(c, a, b) => self.select(c, d[a as usize], d[b as usize])?,
            };
        }
        Ok(d)
    }

    /// A copy of the nodes `roots` depend on into `out`, with `Param(i)`
    /// replaced by `params[i]` (or kept when `params` is shorter) and
    /// simplified again: what a controller's tape is compiled from.
    pub fn specialize(&self, roots: &[Id], params: &[f64], out: &mut Graph) -> Result<Vec<Id>, TooLarge> {
        let live = self.reachable(roots);
        let mut map = vec![0 as Id; self.nodes.len()];
        for i in 0..self.nodes.len() {
            if !live[i] {
                continue;
            }
            let m = |x: Id| map[x as usize];
            map[i] = match self.nodes[i] {
                Node::Const(b) => out.konst(f64::from_bits(b))?,
                Node::Var(v) => out.var(v)?,
                Node::Param(p) => match params.get(p as usize) {
                    Some(&v) => out.konst(v)?,
                    None => out.param(p)?,
                },
                Node::Un(op, a) => out.un(op, m(a))?,
                Node::Bin(op, a, b) => out.bin(op, m(a), m(b))?,
                Node::Select(c, a, b) => out.select(m(c), m(a), m(b))?,
            };
        }
        Ok(roots.iter().map(|&r| map[r as usize]).collect())
    }

    /// The nodes `roots` depend on rebuilt in this graph with some inputs
    /// replaced by constants (`value_of_var`), simplified again.
    pub fn substitute_in_place(
        &mut self,
        roots: &[Id],
        value_of_var: impl Fn(u32) -> Option<f64>,
    ) -> Result<Vec<Id>, TooLarge> {
        let n = self.nodes.len();
        let live = self.reachable(roots);
        let mut map = vec![0 as Id; n];
        for i in 0..n {
            if !live[i] {
                continue;
            }
            let m = |x: Id| map[x as usize];
            map[i] = match self.nodes[i] {
                Node::Var(v) => match value_of_var(v) {
                    Some(c) => self.konst(c)?,
                    None => i as Id,
                },
                Node::Const(_) | Node::Param(_) => i as Id,
                Node::Un(op, a) => self.un(op, m(a))?,
                Node::Bin(op, a, b) => self.bin(op, m(a), m(b))?,
                Node::Select(c, a, b) => self.select(m(c), m(a), m(b))?,
            };
        }
        Ok(roots.iter().map(|&r| map[r as usize]).collect())
    }

    /// Which nodes `roots` depend on (themselves included).
    pub fn reachable(&self, roots: &[Id]) -> Vec<bool> {
        let mut live = vec![false; self.nodes.len()];
        for &r in roots {
            live[r as usize] = true;
        }
        for i in (0..self.nodes.len()).rev() {
            if !live[i] {
                continue;
            }
            match self.nodes[i] {
                Node::Un(_, a) => live[a as usize] = true,
                Node::Bin(_, a, b) => {
                    live[a as usize] = true;
                    live[b as usize] = true;
                }
                Node::Select(c, a, b) => {
                    live[c as usize] = true;
                    live[a as usize] = true;
                    live[b as usize] = true;
                }
                _ => {}
            }
        }
        live
    }

    /// Evaluates node `root` directly (for tests and constant checks).
    pub fn eval(&self, root: Id, vars: &[f64], params: &[f64]) -> f64 {
        let live = self.reachable(&[root]);
        let mut v = vec![0.0; self.nodes.len()];
        for i in 0..=root as usize {
            if !live[i] {
                continue;
            }
            v[i] = match self.nodes[i] {
                Node::Const(b) => f64::from_bits(b),
                Node::Var(x) => vars.get(x as usize).copied().unwrap_or(f64::NAN),
                Node::Param(p) => params.get(p as usize).copied().unwrap_or(f64::NAN),
                Node::Un(op, a) => apply_un(op, v[a as usize]),
                Node::Bin(op, a, b) => apply_bin(op, v[a as usize], v[b as usize]),
                Node::Select(c, a, b) => {
                    if v[c as usize] != 0.0 {
                        v[a as usize]
                    } else {
                        v[b as usize]
                    }
                }
            };
        }
        v[root as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hash_consing_and_simplification() {
        let mut g = Graph::with_limit(1000);
        let x = g.var(0).unwrap();
        let y = g.var(1).unwrap();
        let a = g.bin(Bin::Add, x, y).unwrap();
        let b = g.bin(Bin::Add, y, x).unwrap();
        assert_eq!(a, b, "commutative operands share a node");
        let zero = g.konst(0.0).unwrap();
        let one = g.konst(1.0).unwrap();
        assert_eq!(g.bin(Bin::Add, x, zero).unwrap(), x);
        assert_eq!(g.bin(Bin::Mul, one, x).unwrap(), x);
        assert_eq!(g.bin(Bin::Mul, x, zero).unwrap(), zero);
        let n = g.neg(x).unwrap();
        assert_eq!(g.neg(n).unwrap(), x);
        let two = g.konst(2.0).unwrap();
        let three = g.konst(3.0).unwrap();
        let five = g.bin(Bin::Add, two, three).unwrap();
        assert_eq!(g.value(five), Some(5.0));
        // a - b is not b - a.
        let s1 = g.bin(Bin::Sub, x, y).unwrap();
        let s2 = g.bin(Bin::Sub, y, x).unwrap();
        assert_ne!(s1, s2);
    }

    #[test]
    fn the_limit_is_enforced() {
        let mut g = Graph::with_limit(3);
        let x = g.var(0).unwrap();
        let y = g.var(1).unwrap();
        g.bin(Bin::Add, x, y).unwrap();
        assert_eq!(g.bin(Bin::Mul, x, y), Err(TooLarge));
    }

    #[test]
    fn derivatives_agree_with_finite_differences() {
        let mut g = Graph::with_limit(10_000);
        let x = g.var(0).unwrap();
        let y = g.var(1).unwrap();
        // A bit of everything.
        let s = g.un(Un::Sin, x).unwrap();
        let e = g.un(Un::Exp, y).unwrap();
        let m = g.bin(Bin::Mul, s, e).unwrap();
        let at = g.bin(Bin::Atan2, y, x).unwrap();
        let q = g.bin(Bin::Div, m, at).unwrap();
        let c = g.konst(2.5).unwrap();
        let p = g.bin(Bin::Pow, x, c).unwrap();
        let pw = g.bin(Bin::Pow, y, x).unwrap();
        let th = g.un(Un::Tanh, q).unwrap();
        let sq = g.un(Un::Sqrt, pw).unwrap();
        let mx = g.bin(Bin::Max, p, sq).unwrap();
        let f1 = g.bin(Bin::Add, th, mx).unwrap();
        let at2 = g.un(Un::Atan, f1).unwrap();
        let lg = g.un(Un::Ln, p).unwrap();
        let f = g.bin(Bin::Sub, at2, lg).unwrap();
        let dx = g.derivatives(0).unwrap()[f as usize];
        let dy = g.derivatives(1).unwrap()[f as usize];
        for &(a, b) in &[(0.7, 0.3), (1.3, 0.9), (2.1, 1.7)] {
            let h = 1e-6;
            let fd_x = (g.eval(f, &[a + h, b], &[]) - g.eval(f, &[a - h, b], &[])) / (2.0 * h);
            let fd_y = (g.eval(f, &[a, b + h], &[]) - g.eval(f, &[a, b - h], &[])) / (2.0 * h);
            let sx = g.eval(dx, &[a, b], &[]);
            let sy = g.eval(dy, &[a, b], &[]);
            assert!(
                (fd_x - sx).abs() < 1e-6 * (1.0 + sx.abs()),
                "d/dx at ({a},{b}): {fd_x} vs {sx}"
            );
            assert!(
                (fd_y - sy).abs() < 1e-6 * (1.0 + sy.abs()),
                "d/dy at ({a},{b}): {fd_y} vs {sy}"
            );
        }
    }

    #[test]
    fn a_deep_chain_does_not_recurse() {
        let mut g = Graph::with_limit(1_000_000);
        let mut v = g.var(0).unwrap();
        let c = g.konst(1.0001).unwrap();
        for _ in 0..100_000 {
            v = g.bin(Bin::Mul, v, c).unwrap();
        }
        let d = g.derivatives(0).unwrap()[v as usize];
        let want = 1.0001f64.powi(100_000);
        let got = g.eval(d, &[1.0], &[]);
        assert!((got / want - 1.0).abs() < 1e-9);
    }

    #[test]
    fn specialization_folds_parameters() {
        let mut g = Graph::with_limit(100);
        let x = g.var(0).unwrap();
        let m = g.param(0).unwrap();
        let l = g.param(1).unwrap();
        let ml = g.bin(Bin::Mul, m, l).unwrap();
        let f = g.bin(Bin::Div, x, ml).unwrap();
        let mut out = Graph::with_limit(100);
        let r = g.specialize(&[f], &[2.0, 3.0], &mut out).unwrap();
        // x / 6: the product of the parameters folded.
        let Node::Bin(Bin::Div, a, b) = out.node(r[0]) else {
            panic!("{:?}", out.node(r[0]))
        };
        assert_eq!(out.node(a), Node::Var(0));
        assert_eq!(out.value(b), Some(6.0));
        assert_eq!(out.eval(r[0], &[12.0], &[]), 2.0);
    }
}
