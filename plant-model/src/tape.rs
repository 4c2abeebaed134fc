//! Expressions compiled to a tape, with their first and second derivatives as tapes too:
//! the fast path of [`crate::Dynamics`] for the nonlinear MPC's stage derivatives.
//!
//! # Why
//!
//! Dual numbers ([`num_dual`]) differentiate the integrator exactly, and stay the
//! reference ([`crate::Dynamics::step_hessian_dual`]), but a second-order dual number
//! of `p = n + m` variables carries `p (p + 3) / 2` numbers through every operation of
//! every sub-step: on the ball and beam one sample with its Hessian took 12.4 us, about
//! 4 SQP iterations times 238 stages of a 17-horizon request. Here the derivatives are
//! taken once, when the spec is read, by the rules of calculus on the expression, and
//! the integrator's chain rule is applied to numbers ([`crate::dynamics`], "The
//! derivatives of one sample").
//!
//! # The tape
//!
//! A tape is a list of instructions, each naming earlier slots: a constant, a variable
//! of `[x..., u...]`, `-a`, `a + b`, `a - b`, `a b`, `a / b`, `a^k` (integer), `a^c`,
//! a function of [`Func`], and `sign(a)` (`-1` for `a < 0`, else `1`: the derivative
//! of `abs`, the side of dual numbers at 0). Building it merges equal instructions
//! (common subexpressions), folds constant operands, and simplifies `a - 0`, `a 1`,
//! `a / 1`, `a^1`, `a^0` and `--a`, which are exact for every `f64` (NaN, infinities and
//! the sign of zero included). Once the derivatives are built (`Builder::derivatives`)
//! it also simplifies `a + 0`, `0 - a`, `a 0` and `0 / a`, so that a derivative that is
//! zero by its structure is a constant zero that the chain rule skips. `a^b` with a
//! variable exponent is `exp(b ln a)`, as [`crate::expr::Expr::eval`] computes it.
//!
//! # One arithmetic
//!
//! Evaluating `f` from its tape performs the same floating-point operations as
//! evaluating its tree, in the same order, so the values are the same bits (tested),
//! NaN included: `0 a` is not `0` for an `a` that may be NaN or infinite (`0 sqrt(-1)`
//! is NaN in both), and `a + 0` is not `a` for `a = -0`. The controller certifies its
//! plans with the tree, the function rolls them out with the tape: they agree on where
//! the model is defined. The derivatives drop structural zeros (`d(0 a) = 0`); they are
//! used only where `f` is finite.
//!
//! # The derivative rules
//!
//! `d(a ± b) = da ± db`, `d(a b) = da b + a db`, `d(a / b) = (da - (a / b) db) / b`,
//! `d(a^k) = k a^(k-1) da`, `d(a^c) = c a^(c-1) da`; `sin' = cos`, `cos' = -sin`,
//! `tan' = 1 + tan²`, `asin' = 1 / sqrt(1 - a²)`, `acos' = -asin'`, `atan' = 1 / (1 + a²)`,
//! `sinh' = cosh`, `cosh' = sinh`, `tanh' = 1 - tanh²`, `exp' = exp`, `ln' = 1 / a`,
//! `log10' = 1 / (a ln 10)`, `sqrt' = 1 / (2 sqrt a)`, `abs' = sign(a)`, `sign' = 0`.
//! Second derivatives are the derivatives of the first ones' tapes.

use std::collections::HashMap;

use crate::expr::{Expr, Func, Node};

/// A slot of a tape (an instruction's index).
pub(crate) type Slot = u32;

#[derive(Debug, Clone, Copy, PartialEq)]
enum Op {
    Const(f64),
    Var(u32),
    Neg(Slot),
    Add(Slot, Slot),
    Sub(Slot, Slot),
    Mul(Slot, Slot),
    Div(Slot, Slot),
    PowI(Slot, i32),
    PowF(Slot, f64),
    Call(Func, Slot),
    Sign(Slot),
}

impl Op {
    /// A hashable key: the tag and the operands, `f64` by their bits.
    fn key(self) -> (u8, u64, u64) {
        let s = u64::from;
        match self {
            Op::Const(v) => (0, v.to_bits(), 0),
            Op::Var(i) => (1, s(i), 0),
            Op::Neg(a) => (2, s(a), 0),
            // a + b and a b are the same bits as b + a and b a (IEEE 754).
            Op::Add(a, b) => (3, s(a.min(b)), s(a.max(b))),
            Op::Sub(a, b) => (4, s(a), s(b)),
            Op::Mul(a, b) => (5, s(a.min(b)), s(a.max(b))),
            Op::Div(a, b) => (6, s(a), s(b)),
            Op::PowI(a, k) => (7, s(a), u64::from(k as u32)),
            Op::PowF(a, c) => (8, s(a), c.to_bits()),
            Op::Call(f, a) => (9 + f as u8, s(a), 0),
            Op::Sign(a) => (100, s(a), 0),
        }
    }

    #[inline(always)]
    fn eval(self, v: &[f64]) -> f64 {
        let at = |s: Slot| v[s as usize];
        match self {
            Op::Const(c) => c,
            Op::Var(_) => unreachable!("variables are loaded before the tape runs"),
            Op::Neg(a) => -at(a),
            Op::Add(a, b) => at(a) + at(b),
            Op::Sub(a, b) => at(a) - at(b),
            Op::Mul(a, b) => at(a) * at(b),
            Op::Div(a, b) => at(a) / at(b),
            Op::PowI(a, k) => at(a).powi(k),
            Op::PowF(a, c) => at(a).powf(c),
            Op::Call(f, a) => crate::expr::Real::call(at(a), f),
            Op::Sign(a) => {
                if at(a) < 0.0 {
                    -1.0
                } else {
                    1.0
                }
            }
        }
    }
}

/// Builds a tape: merges equal instructions, folds constants, simplifies (module docs).
#[derive(Debug, Default)]
pub(crate) struct Builder {
    ops: Vec<Op>,
    index: HashMap<(u8, u64, u64), Slot>,
    derivatives: HashMap<(Slot, u32), Slot>,
    /// Whether the simplifications that are not exact for every `f64` (`0 a = 0`, ...)
    /// are made: from [`Builder::derivatives`] on (module docs).
    structural_zeros: bool,
}

impl Builder {
    fn push(&mut self, op: Op) -> Slot {
        if let Some(value) = self.fold(op) {
            return self.intern(Op::Const(value));
        }
        let simplified = match op {
            // x^1 = x and x^0 = 1, exactly (as `powi` computes them)
            Op::PowI(a, 1) => Some(a),
            Op::PowI(_, 0) => Some(self.konst(1.0)),
            Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) => {
                self.simplify(op, a, b)
            }
            _ => None,
        };
        simplified.unwrap_or_else(|| self.intern(op))
    }

    /// The value of `op` when all its operands are constants, by the arithmetic the tape
    /// would do at run time.
    fn fold(&self, op: Op) -> Option<f64> {
        let c = |s: Slot| self.constant(s);
        let (values, local) = match op {
            Op::Neg(a) => ([c(a)?, 0.0], Op::Neg(0)),
            Op::PowI(a, k) => ([c(a)?, 0.0], Op::PowI(0, k)),
            Op::PowF(a, e) => ([c(a)?, 0.0], Op::PowF(0, e)),
            Op::Call(f, a) => ([c(a)?, 0.0], Op::Call(f, 0)),
            Op::Sign(a) => ([c(a)?, 0.0], Op::Sign(0)),
            Op::Add(a, b) => ([c(a)?, c(b)?], Op::Add(0, 1)),
            Op::Sub(a, b) => ([c(a)?, c(b)?], Op::Sub(0, 1)),
            Op::Mul(a, b) => ([c(a)?, c(b)?], Op::Mul(0, 1)),
            Op::Div(a, b) => ([c(a)?, c(b)?], Op::Div(0, 1)),
            Op::Const(_) | Op::Var(_) => return None,
        };
        Some(local.eval(&values))
    }

    /// From here on, simplifies `a + 0`, `0 - a`, `a 0` and `0 / a` too (module docs):
    /// call it after lowering the expressions whose values must be the tree's bits, and
    /// before taking derivatives.
    pub(crate) fn derivatives(&mut self) {
        self.structural_zeros = true;
    }

    /// `a - 0`, `a 1`, `a / 1`; and `a + 0`, `0 - a`, `a 0`, `0 / a` once
    /// [`Builder::derivatives`] was called.
    fn simplify(&mut self, op: Op, a: Slot, b: Slot) -> Option<Slot> {
        let (ca, cb) = (self.constant(a), self.constant(b));
        match (op, ca, cb) {
            // a - (+0) = a for every a; a - (-0) is a + 0, +0 for a = -0.
            (Op::Sub(..), _, Some(z)) if z.to_bits() == 0 => return Some(a),
            (Op::Mul(..), Some(1.0), _) => return Some(b),
            (Op::Mul(..) | Op::Div(..), _, Some(1.0)) => return Some(a),
            _ if !self.structural_zeros => return None,
            _ => {}
        }
        match (op, ca, cb) {
            (Op::Add(..), Some(0.0), _) => Some(b),
            (Op::Add(..) | Op::Sub(..), _, Some(0.0)) => Some(a),
            (Op::Sub(..), Some(0.0), _) => Some(self.neg(b)),
            (Op::Mul(..), Some(0.0), _)
            | (Op::Mul(..), _, Some(0.0))
            | (Op::Div(..), Some(0.0), _) => Some(self.konst(0.0)),
            (Op::Mul(..), Some(1.0), _) => Some(b),
            (Op::Mul(..) | Op::Div(..), _, Some(1.0)) => Some(a),
            _ => None,
        }
    }

    fn intern(&mut self, op: Op) -> Slot {
        let key = op.key();
        if let Some(&slot) = self.index.get(&key) {
            return slot;
        }
        let slot = Slot::try_from(self.ops.len()).expect("a tape of fewer than 2^32 slots");
        self.ops.push(op);
        self.index.insert(key, slot);
        slot
    }

    fn constant(&self, s: Slot) -> Option<f64> {
        match self.ops[s as usize] {
            Op::Const(c) => Some(c),
            _ => None,
        }
    }

    /// `e` on this tape: the same operations as [`Expr::eval`], in the same order.
    pub(crate) fn lower(&mut self, e: &Expr) -> Slot {
        let b = self;
        match &e.node {
            Node::Num(v) | Node::Param(_, v) => b.konst(*v),
            Node::Var(i) => b.var(*i),
            Node::Neg(e) => {
                let a = b.lower(e);
                b.neg(a)
            }
            Node::Add(l, r) => {
                let (l, r) = (b.lower(l), b.lower(r));
                b.add(l, r)
            }
            Node::Sub(l, r) => {
                let (l, r) = (b.lower(l), b.lower(r));
                b.sub(l, r)
            }
            Node::Mul(l, r) => {
                let (l, r) = (b.lower(l), b.lower(r));
                b.mul(l, r)
            }
            Node::Div(l, r) => {
                let (l, r) = (b.lower(l), b.lower(r));
                b.div(l, r)
            }
            Node::PowI(e, k) => {
                let a = b.lower(e);
                b.powi(a, *k)
            }
            Node::PowF(e, c) => {
                let a = b.lower(e);
                b.powf(a, *c)
            }
            Node::Pow(base, ex) => {
                let (base, ex) = (b.lower(base), b.lower(ex));
                let ln = b.call(Func::Ln, base);
                let product = b.mul(ex, ln);
                b.call(Func::Exp, product)
            }
            Node::Call(f, e) => {
                let a = b.lower(e);
                b.call(*f, a)
            }
        }
    }

    pub(crate) fn konst(&mut self, v: f64) -> Slot {
        self.intern(Op::Const(v))
    }
    pub(crate) fn var(&mut self, i: usize) -> Slot {
        self.intern(Op::Var(
            u32::try_from(i).expect("fewer than 2^32 variables"),
        ))
    }
    pub(crate) fn neg(&mut self, a: Slot) -> Slot {
        if let Op::Neg(inner) = self.ops[a as usize] {
            return inner;
        }
        self.push(Op::Neg(a))
    }
    pub(crate) fn add(&mut self, a: Slot, b: Slot) -> Slot {
        self.push(Op::Add(a, b))
    }
    pub(crate) fn sub(&mut self, a: Slot, b: Slot) -> Slot {
        self.push(Op::Sub(a, b))
    }
    pub(crate) fn mul(&mut self, a: Slot, b: Slot) -> Slot {
        self.push(Op::Mul(a, b))
    }
    pub(crate) fn div(&mut self, a: Slot, b: Slot) -> Slot {
        self.push(Op::Div(a, b))
    }
    pub(crate) fn powi(&mut self, a: Slot, k: i32) -> Slot {
        self.push(Op::PowI(a, k))
    }
    pub(crate) fn powf(&mut self, a: Slot, c: f64) -> Slot {
        self.push(Op::PowF(a, c))
    }
    pub(crate) fn call(&mut self, f: Func, a: Slot) -> Slot {
        self.push(Op::Call(f, a))
    }

    /// `d s / d z_var` (module docs, "The derivative rules"), memoized.
    pub(crate) fn derivative(&mut self, s: Slot, var: u32) -> Slot {
        if let Some(&d) = self.derivatives.get(&(s, var)) {
            return d;
        }
        let d = match self.ops[s as usize] {
            Op::Const(_) | Op::Sign(_) => self.konst(0.0),
            Op::Var(i) => self.konst(if i == var { 1.0 } else { 0.0 }),
            Op::Neg(a) => {
                let da = self.derivative(a, var);
                self.neg(da)
            }
            Op::Add(a, b) => {
                let (da, db) = (self.derivative(a, var), self.derivative(b, var));
                self.add(da, db)
            }
            Op::Sub(a, b) => {
                let (da, db) = (self.derivative(a, var), self.derivative(b, var));
                self.sub(da, db)
            }
            Op::Mul(a, b) => {
                let (da, db) = (self.derivative(a, var), self.derivative(b, var));
                let (l, r) = (self.mul(da, b), self.mul(a, db));
                self.add(l, r)
            }
            Op::Div(a, b) => {
                let (da, db) = (self.derivative(a, var), self.derivative(b, var));
                let q_db = self.mul(s, db);
                let top = self.sub(da, q_db);
                self.div(top, b)
            }
            Op::PowI(a, k) => {
                let da = self.derivative(a, var);
                let lower = self.powi(a, k - 1);
                let k = self.konst(f64::from(k));
                let slope = self.mul(k, lower);
                self.mul(slope, da)
            }
            Op::PowF(a, c) => {
                let da = self.derivative(a, var);
                let lower = self.powf(a, c - 1.0);
                let c = self.konst(c);
                let slope = self.mul(c, lower);
                self.mul(slope, da)
            }
            Op::Call(f, a) => {
                let da = self.derivative(a, var);
                if self.constant(da) == Some(0.0) {
                    da
                } else {
                    let slope = self.slope(f, a, s);
                    self.mul(slope, da)
                }
            }
        };
        self.derivatives.insert((s, var), d);
        d
    }

    /// `f'(a)`, where `s = f(a)`.
    fn slope(&mut self, f: Func, a: Slot, s: Slot) -> Slot {
        let one = self.konst(1.0);
        match f {
            Func::Sin => self.call(Func::Cos, a),
            Func::Cos => {
                let sin = self.call(Func::Sin, a);
                self.neg(sin)
            }
            Func::Tan => {
                let t2 = self.powi(s, 2);
                self.add(one, t2)
            }
            Func::Asin | Func::Acos => {
                let a2 = self.powi(a, 2);
                let rest = self.sub(one, a2);
                let root = self.call(Func::Sqrt, rest);
                let slope = self.div(one, root);
                if f == Func::Acos {
                    self.neg(slope)
                } else {
                    slope
                }
            }
            Func::Atan => {
                let a2 = self.powi(a, 2);
                let den = self.add(one, a2);
                self.div(one, den)
            }
            Func::Sinh => self.call(Func::Cosh, a),
            Func::Cosh => self.call(Func::Sinh, a),
            Func::Tanh => {
                let t2 = self.powi(s, 2);
                self.sub(one, t2)
            }
            Func::Exp => s,
            Func::Ln => self.div(one, a),
            Func::Log10 => {
                let ln10 = self.konst(std::f64::consts::LN_10);
                let den = self.mul(a, ln10);
                self.div(one, den)
            }
            Func::Sqrt => {
                let two = self.konst(2.0);
                let den = self.mul(two, s);
                self.div(one, den)
            }
            Func::Abs => self.push(Op::Sign(a)),
        }
    }

    /// Whether slot `s` is the constant zero (a structural zero of a derivative).
    pub(crate) fn is_zero(&self, s: Slot) -> bool {
        self.constant(s) == Some(0.0)
    }

    /// The tape of the instructions that `outputs` need (the others dropped), and the
    /// outputs' slots in it.
    pub(crate) fn finish(&self, outputs: &[Slot]) -> (Tape, Vec<Slot>) {
        let mut live = vec![false; self.ops.len()];
        for &o in outputs {
            live[o as usize] = true;
        }
        for i in (0..self.ops.len()).rev() {
            if !live[i] {
                continue;
            }
            match self.ops[i] {
                Op::Neg(a) | Op::PowI(a, _) | Op::PowF(a, _) | Op::Call(_, a) | Op::Sign(a) => {
                    live[a as usize] = true;
                }
                Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) => {
                    live[a as usize] = true;
                    live[b as usize] = true;
                }
                Op::Const(_) | Op::Var(_) => {}
            }
        }
        let mut renumber = vec![Slot::MAX; self.ops.len()];
        let mut loads = Vec::new();
        let mut consts = Vec::new();
        let mut ops = Vec::new();
        let mut next: Slot = 0;
        // Variables and constants first: they are written once per evaluation (the
        // variables) or once per workspace (the constants), not per instruction.
        for (i, op) in self.ops.iter().enumerate() {
            if live[i] {
                if let Op::Var(v) = op {
                    renumber[i] = next;
                    loads.push(*v);
                    next += 1;
                }
            }
        }
        for (i, op) in self.ops.iter().enumerate() {
            if live[i] {
                if let Op::Const(c) = op {
                    renumber[i] = next;
                    consts.push(*c);
                    next += 1;
                }
            }
        }
        for (i, op) in self.ops.iter().enumerate() {
            if !live[i] || matches!(op, Op::Var(_) | Op::Const(_)) {
                continue;
            }
            let r = |s: Slot| renumber[s as usize];
            ops.push(match *op {
                Op::Neg(a) => Op::Neg(r(a)),
                Op::Add(a, b) => Op::Add(r(a), r(b)),
                Op::Sub(a, b) => Op::Sub(r(a), r(b)),
                Op::Mul(a, b) => Op::Mul(r(a), r(b)),
                Op::Div(a, b) => Op::Div(r(a), r(b)),
                Op::PowI(a, k) => Op::PowI(r(a), k),
                Op::PowF(a, c) => Op::PowF(r(a), c),
                Op::Call(f, a) => Op::Call(f, r(a)),
                Op::Sign(a) => Op::Sign(r(a)),
                Op::Const(_) | Op::Var(_) => unreachable!("placed above"),
            });
            renumber[i] = next;
            next += 1;
        }
        let outputs = outputs.iter().map(|&o| renumber[o as usize]).collect();
        let code = if next as usize <= SMALL {
            Code::Small(ops.into_iter().map(SmallOp::of).collect())
        } else {
            Code::Wide(ops)
        };
        (
            Tape {
                loads,
                consts,
                code,
            },
            outputs,
        )
    }
}

/// The most slots of a tape whose instructions have byte operands ([`SmallOp`]).
const SMALL: usize = 256;

/// A tape's instructions: with byte operands for a tape of at most [`SMALL`] slots.
#[derive(Debug, Clone, PartialEq)]
enum Code {
    Wide(Vec<Op>),
    Small(Vec<SmallOp>),
}

/// An instruction of a tape of at most [`SMALL`] slots, its operands as bytes: reading
/// them from a `[f64; SMALL]` needs no bounds check (the slots' are otherwise about a
/// third of an instruction's cost). The same operations as [`Op`], the same bits.
#[derive(Debug, Clone, Copy, PartialEq)]
enum SmallOp {
    Neg(u8),
    Add(u8, u8),
    Sub(u8, u8),
    Mul(u8, u8),
    Div(u8, u8),
    PowI(u8, i32),
    PowF(u8, f64),
    // `sin` and `cos` (the ball and beam's) without the dispatch over [`Func`].
    Sin(u8),
    Cos(u8),
    Call(Func, u8),
    Sign(u8),
}

impl SmallOp {
    /// `op` with its operands as bytes (of a tape of at most [`SMALL`] slots, with the
    /// constants and variables loaded before the instructions).
    fn of(op: Op) -> Self {
        let b = |s: Slot| u8::try_from(s).expect("a slot of a small tape");
        match op {
            Op::Neg(a) => SmallOp::Neg(b(a)),
            Op::Add(x, y) => SmallOp::Add(b(x), b(y)),
            Op::Sub(x, y) => SmallOp::Sub(b(x), b(y)),
            Op::Mul(x, y) => SmallOp::Mul(b(x), b(y)),
            Op::Div(x, y) => SmallOp::Div(b(x), b(y)),
            Op::PowI(a, k) => SmallOp::PowI(b(a), k),
            Op::PowF(a, c) => SmallOp::PowF(b(a), c),
            Op::Call(Func::Sin, a) => SmallOp::Sin(b(a)),
            Op::Call(Func::Cos, a) => SmallOp::Cos(b(a)),
            Op::Call(f, a) => SmallOp::Call(f, b(a)),
            Op::Sign(a) => SmallOp::Sign(b(a)),
            Op::Const(_) | Op::Var(_) => unreachable!("loaded before the instructions"),
        }
    }

    #[inline(always)]
    fn eval(self, v: &[f64; SMALL]) -> f64 {
        let at = |s: u8| v[usize::from(s)];
        match self {
            SmallOp::Neg(a) => -at(a),
            SmallOp::Add(a, b) => at(a) + at(b),
            SmallOp::Sub(a, b) => at(a) - at(b),
            SmallOp::Mul(a, b) => at(a) * at(b),
            SmallOp::Div(a, b) => at(a) / at(b),
            SmallOp::PowI(a, k) => at(a).powi(k),
            SmallOp::PowF(a, c) => at(a).powf(c),
            SmallOp::Sin(a) => at(a).sin(),
            SmallOp::Cos(a) => at(a).cos(),
            SmallOp::Call(f, a) => crate::expr::Real::call(at(a), f),
            SmallOp::Sign(a) => {
                if at(a) < 0.0 {
                    -1.0
                } else {
                    1.0
                }
            }
        }
    }
}

/// A compiled list of instructions ([module docs](self)): the variables it reads, its
/// constants, and the instructions after them, each writing the next slot.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Tape {
    loads: Vec<u32>,
    consts: Vec<f64>,
    code: Code,
}

impl Tape {
    /// The number of slots an evaluation needs.
    pub(crate) fn slots(&self) -> usize {
        let ops = match &self.code {
            Code::Wide(ops) => ops.len(),
            Code::Small(ops) => ops.len(),
        };
        self.loads.len() + self.consts.len() + ops
    }

    /// Slots with the constants written ([`Self::eval`] keeps them); [`SMALL`] of them
    /// at least for a tape with byte operands.
    pub(crate) fn new_slots(&self) -> Vec<f64> {
        let len = match self.code {
            Code::Wide(_) => self.slots(),
            Code::Small(_) => SMALL,
        };
        let mut s = vec![0.0; len];
        s[self.loads.len()..self.loads.len() + self.consts.len()].copy_from_slice(&self.consts);
        s
    }

    /// Runs the tape at `vars = [x..., u...]` into `slots` (from [`Self::new_slots`]).
    ///
    /// # Panics
    ///
    /// When `slots` is shorter than [`Self::new_slots`] made them.
    #[inline]
    pub(crate) fn eval(&self, vars: &[f64], slots: &mut [f64]) {
        for (slot, &v) in slots.iter_mut().zip(&self.loads) {
            *slot = vars[v as usize];
        }
        let first = self.loads.len() + self.consts.len();
        match &self.code {
            Code::Small(ops) => {
                let slots: &mut [f64; SMALL] =
                    (&mut slots[..SMALL]).try_into().expect("SMALL slots");
                for (i, op) in ops.iter().enumerate() {
                    let value = op.eval(slots);
                    // `first + i` is below SMALL: the tape has at most SMALL slots.
                    slots[usize::from((first + i) as u8)] = value;
                }
            }
            Code::Wide(ops) => {
                for (i, op) in ops.iter().enumerate() {
                    let value = op.eval(slots);
                    slots[first + i] = value;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `s = x0; s = sin(s x1 + c_k) / (1 + x1²) - c_k` for `k < terms`, as a tape, and
    /// the same floating-point operations on `f64`.
    fn chain(terms: usize) -> (Tape, Slot, impl Fn(f64, f64) -> f64) {
        let mut b = Builder::default();
        let (x0, x1) = (b.var(0), b.var(1));
        let one = b.konst(1.0);
        let sq = b.powi(x1, 2);
        let den = b.add(one, sq);
        let mut s = x0;
        for k in 0..terms {
            let c = b.konst(0.5 + k as f64);
            let prod = b.mul(s, x1);
            let arg = b.add(prod, c);
            let sin = b.call(Func::Sin, arg);
            let q = b.div(sin, den);
            s = b.sub(q, c);
        }
        let (tape, out) = b.finish(&[s]);
        let direct = move |x0: f64, x1: f64| {
            let den = 1.0 + x1.powi(2);
            let mut s = x0;
            for k in 0..terms {
                let c = 0.5 + k as f64;
                s = (s * x1 + c).sin() / den - c;
            }
            s
        };
        (tape, out[0], direct)
    }

    #[test]
    fn small_and_large_tapes_compute_the_same_bits_as_the_arithmetic() {
        for (terms, small) in [(3, true), (40, true), (60, false), (200, false)] {
            let (tape, out, direct) = chain(terms);
            assert_eq!(
                matches!(tape.code, Code::Small(_)),
                small,
                "{terms} terms, {} slots",
                tape.slots()
            );
            assert_eq!(tape.slots() <= SMALL, small);
            let mut slots = tape.new_slots();
            for (x0, x1) in [(0.3, -0.7), (-1.25, 0.1), (2.0, 1.5)] {
                tape.eval(&[x0, x1], &mut slots);
                let want = direct(x0, x1);
                assert_eq!(
                    slots[out as usize].to_bits(),
                    want.to_bits(),
                    "{terms} terms"
                );
            }
        }
    }

    #[test]
    fn values_keep_every_f64_and_derivatives_drop_structural_zeros() {
        // Each of (tape, f64 arithmetic) at x0 where a simplification would change the
        // bits: 0 NaN, 0 inf, 0 / 0, -0 + 0, 0 - 0, -0 - -0.
        type Direct = fn(f64) -> f64;
        let mut b = Builder::default();
        let x = b.var(0);
        let (zero, minus_zero) = (b.konst(0.0), b.konst(-0.0));
        let root = b.call(Func::Sqrt, x);
        let exp = b.call(Func::Exp, x);
        let cases: Vec<(Slot, Direct, f64)> = vec![
            (b.mul(zero, root), |x| 0.0 * x.sqrt(), -1.0),
            (b.mul(exp, zero), |x| x.exp() * 0.0, 1e3),
            (b.div(zero, x), |x| 0.0 / x, 0.0),
            (b.add(x, zero), |x| x + 0.0, -0.0),
            (b.sub(zero, x), |x| 0.0 - x, 0.0),
            (b.sub(x, minus_zero), |x| x - -0.0, -0.0),
        ];
        let roots: Vec<Slot> = cases.iter().map(|c| c.0).collect();
        let (tape, out) = b.finish(&roots);
        let mut slots = tape.new_slots();
        for ((_, direct, at), slot) in cases.iter().zip(&out) {
            tape.eval(&[*at], &mut slots);
            let (got, want) = (slots[*slot as usize], direct(*at));
            assert!(
                got.to_bits() == want.to_bits() || (got.is_nan() && want.is_nan()),
                "at {at}: the tape {got}, the arithmetic {want}"
            );
        }
        // d(0 sqrt(x)) is zero by its structure once derivatives are built.
        b.derivatives();
        let d = b.derivative(roots[0], 0);
        assert!(b.is_zero(d));
        let product = b.mul(zero, root);
        assert!(b.is_zero(product));
    }
}
