//! Expressions of a nonlinear spec: `5/7*(r*(0.44*V)^2 - g*sin(a))`.
//!
//! A small language, parsed once when the spec is read and then evaluated over any
//! [`Real`] number type: `f64` for simulation, [`num_dual::Dual64`] for exact first
//! derivatives (forward-mode automatic differentiation, one direction per pass).
//!
//! # Grammar
//!
//! ```text
//! expr    = term (("+" | "-") term)*
//! term    = unary (("*" | "/") unary)*
//! unary   = ("-" | "+") unary | power
//! power   = atom ("^" unary)?              right-associative: 2^3^2 = 2^9, -x^2 = -(x^2)
//! atom    = number | name | name "(" expr ")" | "(" expr ")"
//! number  = digits ["." digits] [("e" | "E") ["+" | "-"] digits]     (also ".5")
//! name    = letter (letter | digit | "_")*  (letter: ASCII letter or "_")
//! ```
//!
//! A name is a state, an input or a parameter of the spec, or the constant `pi`;
//! followed by `(` it is one of the functions `sin cos tan asin acos atan sinh cosh
//! tanh exp ln log10 sqrt abs`. `x^k` with a constant integer `k` is `powi` (defined
//! for negative `x`), with another constant `x^c` is `powf`, and with a variable
//! exponent `exp(y ln x)`.
//!
//! Every error names the 1-based column of the character where it was found.
//!
//! # Limits
//!
//! A spec's expressions may come from an untrusted request (an inline spec posted to
//! the function), so their size is bounded before anything recurses over them:
//!
//! | limit | value | counts |
//! |---|---|---|
//! | [`MAX_TEXT_BYTES`] | 65 536 | bytes of one expression's text |
//! | [`MAX_TERMS`] | 4 096 | terms of one expression: numbers, names and operators (every token but a parenthesis) |
//! | [`MAX_SPEC_TERMS`] | 16 384 | terms of all a spec's expressions together (`dynamics.f` and `plant.dynamics.f`) |
//! | [`MAX_DEPTH`] | 128 | levels of nesting of one expression |
//!
//! The **depth** of an expression is the longest chain of nested operations in it:
//! every operator (binary, a sign, `^`), every function call and every pair of
//! parentheses is a level, and a number or a name is one. A sum or product of `k`
//! terms, which is evaluated left to right (`((a + b) + c) + ...`), therefore takes
//! `k` levels: `a + b + c + d` is 4 deep, `sin(a + b)` 3, `((a))` 3, the ball and beam's
//! `5/7*(r*(0.44*V)^2 - g*sin(a))` 8. The parser counts the levels as it descends and
//! refuses the one past the limit *before* descending into it, naming its column
//! (`at column 130: the expression is nested more than 128 levels deep here ...`); the
//! other limits are checked before parsing, at the column of the first character (or
//! term) past them.
//!
//! Why these values. Every walk over a tree recurses once per level: the parser (five
//! calls per pair of parentheses), the evaluation over each number type ([`Real`]), the
//! columns of [`Expr::first_non_finite`], [`Expr::canonical`] (the fingerprint), the
//! lowering to a tape ([`crate::tape`]), and the tree's derived `Clone`, `PartialEq`,
//! `Debug` and `Drop`. Measured on one level (`(`, `sin(`, `-`, `x +`), the deepest of
//! these is the evaluation over second-order dual numbers of 8 variables
//! ([`crate::Dynamics::step_hessian_dual`]): 10.0 KiB per level in a debug build, 1.9 KiB
//! in release; the parser takes 7.4 KiB per pair of parentheses in debug, 1.6 KiB in
//! release. At 128 levels the deepest walk took 1.3 MiB of stack in debug (0.26 MiB in
//! release): within the 2 MiB of a spawned thread with a third to spare, where 256
//! levels would not be (2.6 MiB). No model of the catalog or of `tests/python/specs`
//! is deeper than 8; a sum of more than 127 terms can be split with parentheses. No
//! tree is built but by the parser: the tapes of the derivatives (deeper than their
//! expression) are built and walked without recursion ([`crate::tape`]). So the limits
//! also bound the tree's `Drop`, which recurses once per level.
//!
//! [`MAX_TERMS`] bounds the work of one expression, whose derivatives are compiled to
//! tapes when the spec is read (their size grows with the terms times the variables,
//! and for the Hessian with the square of the variables), and [`MAX_SPEC_TERMS`] that
//! of a spec with many expressions; 4 096 terms is about 200 times the largest model
//! of the catalog (the ball and beam's `5/7*(r*(0.44*V)^2 - g*sin(a))` has 16).
//! [`MAX_TEXT_BYTES`] bounds the memory of the parse itself (the tokens of the text)
//! before the terms are counted: 64 KiB is 16 bytes per term at the limit, room for
//! spaces and long names.
//!
//! # Why parsed here
//!
//! The crates that parse *and* differentiate expressions were measured for this spec
//! format: `exmex` 0.21 (symbolic partial derivatives) took 198 ns to evaluate the ball
//! and beam's second equation alone (the target for `f` and both Jacobians of a stage
//! is 1 us), rejects scientific notation (`1e-3*x` is a parse error) and reports
//! errors without a position. `num-dual` differentiates exactly, by dual numbers, any
//! code that is generic over its number type, but parses nothing. So this module
//! parses a small, documented grammar into a tree, and the derivatives come from
//! `num-dual` evaluating that tree: nothing is differentiated by hand or by finite
//! differences.

use std::fmt;
use std::ops::{Add, Div, Mul, Neg, Sub};

use num_dual::{Dual2SVec64, Dual64, DualNum};

/// The numbers an expression can be evaluated over.
pub trait Real:
    Copy
    + fmt::Debug
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
{
    /// A constant.
    fn cst(x: f64) -> Self;
    /// The value (the real part of a dual number).
    fn re(self) -> f64;
    /// Applies a named function.
    fn call(self, func: Func) -> Self;
    /// `self^k`.
    fn powi(self, k: i32) -> Self;
    /// `self^c`.
    fn powf(self, c: f64) -> Self;
}

impl Real for f64 {
    fn cst(x: f64) -> Self {
        x
    }
    fn re(self) -> f64 {
        self
    }
    fn call(self, func: Func) -> Self {
        elementary(self, func, f64::abs)
    }
    fn powi(self, k: i32) -> Self {
        f64::powi(self, k)
    }
    fn powf(self, c: f64) -> Self {
        f64::powf(self, c)
    }
}

/// The dual numbers of `num-dual`: first order (`Dual64`, one direction per pass, the
/// exact Jacobians) and second order of `N` variables (`Dual2SVec64`, value, gradient and
/// Hessian in one pass, the exact Hessians of [`crate::Dynamics::step_hessian`]).
macro_rules! real_for_dual {
    ($(impl$(<const $n:ident: usize>)? for $t:ty;)*) => {$(
        impl$(<const $n: usize>)? Real for $t {
            fn cst(x: f64) -> Self {
                <$t>::from_re(x)
            }
            fn re(self) -> f64 {
                self.re
            }
            fn call(self, func: Func) -> Self {
                // d|x|/dx = sign(x); at 0 the derivative of the right side.
                elementary(self, func, |x| if x.re < 0.0 { -x } else { x })
            }
            fn powi(self, k: i32) -> Self {
                DualNum::powi(&self, k)
            }
            fn powf(self, c: f64) -> Self {
                DualNum::powf(&self, c)
            }
        }
    )*};
}

real_for_dual! {
    impl for Dual64;
    impl<const N: usize> for Dual2SVec64<N>;
}

/// `func` at `x` for the number types of `num-dual` (`f64` and its dual numbers, whose
/// `f64` functions are the standard library's), with `abs` given by the caller.
fn elementary<T: DualNum>(x: T, func: Func, abs: fn(T) -> T) -> T {
    match func {
        Func::Sin => x.sin(),
        Func::Cos => x.cos(),
        Func::Tan => x.tan(),
        Func::Asin => x.asin(),
        Func::Acos => x.acos(),
        Func::Atan => x.atan(),
        Func::Sinh => x.sinh(),
        Func::Cosh => x.cosh(),
        Func::Tanh => x.tanh(),
        Func::Exp => x.exp(),
        Func::Ln => x.ln(),
        Func::Log10 => x.log10(),
        Func::Sqrt => x.sqrt(),
        Func::Abs => abs(x),
    }
}

/// A function of one argument.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Func {
    /// `sin`
    Sin,
    /// `cos`
    Cos,
    /// `tan`
    Tan,
    /// `asin`
    Asin,
    /// `acos`
    Acos,
    /// `atan`
    Atan,
    /// `sinh`
    Sinh,
    /// `cosh`
    Cosh,
    /// `tanh`
    Tanh,
    /// `exp`
    Exp,
    /// `ln` (natural logarithm)
    Ln,
    /// `log10`
    Log10,
    /// `sqrt`
    Sqrt,
    /// `abs`
    Abs,
}

const FUNCS: [(&str, Func); 14] = [
    ("sin", Func::Sin),
    ("cos", Func::Cos),
    ("tan", Func::Tan),
    ("asin", Func::Asin),
    ("acos", Func::Acos),
    ("atan", Func::Atan),
    ("sinh", Func::Sinh),
    ("cosh", Func::Cosh),
    ("tanh", Func::Tanh),
    ("exp", Func::Exp),
    ("ln", Func::Ln),
    ("log10", Func::Log10),
    ("sqrt", Func::Sqrt),
    ("abs", Func::Abs),
];

/// True when `name` is one of the functions.
pub(crate) fn is_function(name: &str) -> bool {
    FUNCS.iter().any(|(n, _)| *n == name)
}

impl Func {
    fn name(self) -> &'static str {
        FUNCS
            .iter()
            .find(|(_, f)| *f == self)
            .map_or("?", |(n, _)| n)
    }
}

/// The symbols an expression may name, in slot order: states, then inputs; parameters
/// are constants with a name.
#[derive(Debug, Clone, Copy)]
pub struct Symbols<'a> {
    /// State names (slots `0..n`).
    pub states: &'a [String],
    /// Input names (slots `n..n+m`).
    pub inputs: &'a [String],
    /// Parameters with their values.
    pub parameters: &'a [(String, f64)],
}

/// A parse or name error, at a 1-based column of the expression.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ExprError {
    /// 1-based character column.
    pub column: usize,
    /// What is wrong.
    pub message: String,
}

impl fmt::Display for ExprError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "at column {}: {}", self.column, self.message)
    }
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Node {
    Num(f64),
    /// A state or input: slot in `[x..., u...]`.
    Var(usize),
    /// A parameter: its index and value.
    Param(usize, f64),
    Neg(Box<Expr>),
    Add(Box<Expr>, Box<Expr>),
    Sub(Box<Expr>, Box<Expr>),
    Mul(Box<Expr>, Box<Expr>),
    Div(Box<Expr>, Box<Expr>),
    PowI(Box<Expr>, i32),
    PowF(Box<Expr>, f64),
    Pow(Box<Expr>, Box<Expr>),
    Call(Func, Box<Expr>),
}

/// A parsed expression: a tree whose nodes remember their column.
#[derive(Debug, Clone, PartialEq)]
pub struct Expr {
    pub(crate) node: Node,
    column: usize,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Name(String),
    Op(char),
    End,
}

fn tokenize(text: &str) -> Result<Vec<(Tok, usize)>, ExprError> {
    let chars: Vec<char> = text.chars().collect();
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i];
        let column = i + 1;
        if c.is_whitespace() {
            i += 1;
        } else if c.is_ascii_digit()
            || (c == '.' && chars.get(i + 1).is_some_and(char::is_ascii_digit))
        {
            let start = i;
            while i < chars.len() && chars[i].is_ascii_digit() {
                i += 1;
            }
            if i < chars.len() && chars[i] == '.' {
                i += 1;
                while i < chars.len() && chars[i].is_ascii_digit() {
                    i += 1;
                }
            }
            if i < chars.len() && (chars[i] == 'e' || chars[i] == 'E') {
                let mut j = i + 1;
                if j < chars.len() && (chars[j] == '+' || chars[j] == '-') {
                    j += 1;
                }
                if j < chars.len() && chars[j].is_ascii_digit() {
                    i = j;
                    while i < chars.len() && chars[i].is_ascii_digit() {
                        i += 1;
                    }
                } else {
                    return Err(ExprError {
                        column: i + 1,
                        message: "the exponent of a number needs digits (`1e-3`)".into(),
                    });
                }
            }
            let s: String = chars[start..i].iter().collect();
            let value: f64 = s.parse().map_err(|_| ExprError {
                column,
                message: format!("`{s}` is not a number"),
            })?;
            if !value.is_finite() {
                return Err(ExprError {
                    column,
                    message: format!("`{s}` is not a finite number"),
                });
            }
            out.push((Tok::Num(value), column));
        } else if c.is_ascii_alphabetic() || c == '_' {
            let start = i;
            while i < chars.len() && (chars[i].is_ascii_alphanumeric() || chars[i] == '_') {
                i += 1;
            }
            out.push((Tok::Name(chars[start..i].iter().collect()), column));
        } else if "+-*/^()".contains(c) {
            out.push((Tok::Op(c), column));
            i += 1;
        } else {
            return Err(ExprError {
                column,
                message: format!("unexpected character `{c}`"),
            });
        }
    }
    out.push((Tok::End, chars.len() + 1));
    Ok(out)
}

/// The most bytes of one expression's text ([module docs](self), "Limits").
pub const MAX_TEXT_BYTES: usize = 64 * 1024;

/// The most terms (numbers, names and operators: every token but a parenthesis) of one
/// expression ([module docs](self), "Limits").
pub const MAX_TERMS: usize = 4096;

/// The most terms of all the expressions of one spec together (its model's and its true
/// plant's; [module docs](self), "Limits").
pub const MAX_SPEC_TERMS: usize = 16_384;

/// The deepest nesting of an expression, in levels ([module docs](self), "Limits").
pub const MAX_DEPTH: usize = 128;

/// Refuses a text longer than [`MAX_TEXT_BYTES`], at the column of its first character
/// past the limit.
fn check_length(text: &str) -> Result<(), ExprError> {
    if text.len() <= MAX_TEXT_BYTES {
        return Ok(());
    }
    let column = text
        .char_indices()
        .take_while(|(i, _)| *i < MAX_TEXT_BYTES)
        .count()
        + 1;
    Err(ExprError {
        column,
        message: format!(
            "the expression is {} bytes long, more than the limit of {MAX_TEXT_BYTES} bytes",
            text.len()
        ),
    })
}

fn is_term(tok: &Tok) -> bool {
    !matches!(tok, Tok::Op('(' | ')') | Tok::End)
}

/// The column of the first term past the first `limit`, if there is one.
fn past_terms(toks: &[(Tok, usize)], limit: usize) -> Option<usize> {
    toks.iter()
        .filter(|(t, _)| is_term(t))
        .nth(limit)
        .map(|&(_, column)| column)
}

/// The number of terms of `text` (at least its number of nodes once parsed); `None`
/// when it is longer than [`MAX_TEXT_BYTES`] or not made of tokens of the grammar (its
/// parse says why).
pub(crate) fn terms(text: &str) -> Option<usize> {
    check_length(text).ok()?;
    Some(
        tokenize(text)
            .ok()?
            .iter()
            .filter(|(t, _)| is_term(t))
            .count(),
    )
}

struct Parser<'a> {
    toks: Vec<(Tok, usize)>,
    at: usize,
    symbols: Symbols<'a>,
    /// The levels open around the current token (module docs, "Limits").
    open: usize,
}

/// A parsed subexpression and its depth in levels (module docs, "Limits").
type Parsed = (Expr, usize);

impl Parser<'_> {
    fn peek(&self) -> &Tok {
        &self.toks[self.at].0
    }
    fn column(&self) -> usize {
        self.toks[self.at].1
    }
    fn error<T>(&self, message: impl Into<String>) -> Result<T, ExprError> {
        Err(ExprError {
            column: self.column(),
            message: message.into(),
        })
    }
    fn is_op(&self, c: char) -> bool {
        *self.peek() == Tok::Op(c)
    }

    /// Opens a level at `column` (a `(`, a function call, a sign, an exponent) before
    /// parsing inside it: refused past [`MAX_DEPTH`], so that the parser's own recursion
    /// is bounded too.
    fn enter(&mut self, column: usize) -> Result<(), ExprError> {
        if self.open >= MAX_DEPTH {
            return Err(too_deep(column));
        }
        self.open += 1;
        Ok(())
    }

    fn leave(&mut self) {
        self.open -= 1;
    }

    /// `node` at `column`, `depth` levels deep: refused when it ends deeper than
    /// [`MAX_DEPTH`] counted from the top of the expression.
    fn node(&self, node: Node, column: usize, depth: usize) -> Result<Parsed, ExprError> {
        if self.open + depth > MAX_DEPTH {
            return Err(too_deep(column));
        }
        Ok((Expr { node, column }, depth))
    }

    fn expr(&mut self) -> Result<Parsed, ExprError> {
        let (mut left, mut depth) = self.term()?;
        while self.is_op('+') || self.is_op('-') {
            let column = self.column();
            let plus = self.is_op('+');
            self.at += 1;
            let (right, d) = self.term()?;
            let (l, r) = (Box::new(left), Box::new(right));
            let node = if plus {
                Node::Add(l, r)
            } else {
                Node::Sub(l, r)
            };
            (left, depth) = self.node(node, column, 1 + depth.max(d))?;
        }
        Ok((left, depth))
    }

    fn term(&mut self) -> Result<Parsed, ExprError> {
        let (mut left, mut depth) = self.unary()?;
        while self.is_op('*') || self.is_op('/') {
            let column = self.column();
            let times = self.is_op('*');
            self.at += 1;
            if self.is_op('*') {
                return self.error("`**` is not an operator: write powers as `x^2`");
            }
            let (right, d) = self.unary()?;
            let (l, r) = (Box::new(left), Box::new(right));
            let node = if times {
                Node::Mul(l, r)
            } else {
                Node::Div(l, r)
            };
            (left, depth) = self.node(node, column, 1 + depth.max(d))?;
        }
        Ok((left, depth))
    }

    fn unary(&mut self) -> Result<Parsed, ExprError> {
        let column = self.column();
        let minus = self.is_op('-');
        if !minus && !self.is_op('+') {
            return self.power();
        }
        self.at += 1;
        self.enter(column)?;
        let (inner, depth) = self.unary()?;
        self.leave();
        if minus {
            self.node(Node::Neg(Box::new(inner)), column, depth + 1)
        } else {
            Ok((inner, depth + 1))
        }
    }

    fn power(&mut self) -> Result<Parsed, ExprError> {
        let (base, depth) = self.atom()?;
        if !self.is_op('^') {
            return Ok((base, depth));
        }
        let column = self.column();
        self.at += 1;
        self.enter(column)?;
        let (exponent, d) = self.unary()?;
        self.leave();
        let b = Box::new(base);
        let node = match exponent.constant() {
            Some(k) if k.fract() == 0.0 && k.abs() <= 64.0 => Node::PowI(b, k as i32),
            Some(c) => Node::PowF(b, c),
            None => Node::Pow(b, Box::new(exponent)),
        };
        self.node(node, column, 1 + depth.max(d))
    }

    fn atom(&mut self) -> Result<Parsed, ExprError> {
        let column = self.column();
        match self.peek().clone() {
            Tok::Num(v) => {
                self.at += 1;
                self.node(Node::Num(v), column, 1)
            }
            Tok::Op('(') => {
                self.at += 1;
                self.enter(column)?;
                let (inner, depth) = self.expr()?;
                self.leave();
                if !self.is_op(')') {
                    return self.error(format!("expected `)` to close the `(` at column {column}"));
                }
                self.at += 1;
                Ok((inner, depth + 1))
            }
            Tok::Name(name) => {
                self.at += 1;
                if self.is_op('(') {
                    let Some(&(_, func)) = FUNCS.iter().find(|(n, _)| *n == name) else {
                        return Err(ExprError {
                            column,
                            message: format!(
                                "unknown function `{name}` (known: {})",
                                FUNCS.map(|(n, _)| n).join(", ")
                            ),
                        });
                    };
                    let open = self.column();
                    self.at += 1;
                    self.enter(column)?;
                    let (arg, depth) = self.expr()?;
                    self.leave();
                    if !self.is_op(')') {
                        return self
                            .error(format!("expected `)` to close the `(` at column {open}"));
                    }
                    self.at += 1;
                    return self.node(Node::Call(func, Box::new(arg)), column, depth + 1);
                }
                let s = self.symbols;
                let node = if let Some(i) = s.states.iter().position(|n| *n == name) {
                    Node::Var(i)
                } else if let Some(j) = s.inputs.iter().position(|n| *n == name) {
                    Node::Var(s.states.len() + j)
                } else if let Some(k) = s.parameters.iter().position(|(n, _)| *n == name) {
                    Node::Param(k, s.parameters[k].1)
                } else if name == "pi" {
                    Node::Num(std::f64::consts::PI)
                } else if FUNCS.iter().any(|(n, _)| *n == name) {
                    return Err(ExprError {
                        column,
                        message: format!("`{name}` is a function: write `{name}(...)`"),
                    });
                } else {
                    return Err(ExprError {
                        column,
                        message: format!(
                            "unknown symbol `{name}` (states: {}; inputs: {}; parameters: {})",
                            list(s.states.iter()),
                            list(s.inputs.iter()),
                            list(s.parameters.iter().map(|(n, _)| n)),
                        ),
                    });
                };
                self.node(node, column, 1)
            }
            Tok::End => {
                self.error("the expression ends where a number, a name or `(` was expected")
            }
            Tok::Op(c) => self.error(format!("`{c}` where a number, a name or `(` was expected")),
        }
    }
}

/// The error of a level past [`MAX_DEPTH`] at `column`.
fn too_deep(column: usize) -> ExprError {
    ExprError {
        column,
        message: format!(
            "the expression is nested more than {MAX_DEPTH} levels deep here (the limit; \
             every operator, sign, function call and pair of parentheses is a level, so a \
             sum or product of k terms is k levels deep: group long sums with parentheses)"
        ),
    }
}

fn list<'a>(names: impl Iterator<Item = &'a String>) -> String {
    let v: Vec<&str> = names.map(String::as_str).collect();
    if v.is_empty() {
        "none".into()
    } else {
        v.join(", ")
    }
}

impl Expr {
    /// Parses `text`, resolving every name against `symbols`; refused past the limits
    /// of the module docs ([`MAX_TEXT_BYTES`], [`MAX_TERMS`], [`MAX_DEPTH`]).
    pub fn parse(text: &str, symbols: Symbols<'_>) -> Result<Expr, ExprError> {
        check_length(text)?;
        let toks = tokenize(text)?;
        if let Some(column) = past_terms(&toks, MAX_TERMS) {
            return Err(ExprError {
                column,
                message: format!(
                    "the expression has more than {MAX_TERMS} terms (numbers, names and \
                     operators; the limit of one expression)"
                ),
            });
        }
        let mut parser = Parser {
            toks,
            at: 0,
            symbols,
            open: 0,
        };
        let (expr, _) = parser.expr()?;
        match parser.peek() {
            Tok::End => Ok(expr),
            Tok::Op(')') => parser.error("`)` without a matching `(`"),
            _ => parser.error("expected an operator (`+ - * / ^`) here"),
        }
    }

    /// The value when the expression names no state or input.
    fn constant(&self) -> Option<f64> {
        (!self.has_var()).then(|| self.eval::<f64>(&[]))
    }

    fn has_var(&self) -> bool {
        match &self.node {
            Node::Num(_) | Node::Param(..) => false,
            Node::Var(_) => true,
            Node::Neg(a) | Node::PowI(a, _) | Node::PowF(a, _) | Node::Call(_, a) => a.has_var(),
            Node::Add(a, b)
            | Node::Sub(a, b)
            | Node::Mul(a, b)
            | Node::Div(a, b)
            | Node::Pow(a, b) => a.has_var() || b.has_var(),
        }
    }

    /// Evaluates with `vars = [x..., u...]`.
    pub fn eval<T: Real>(&self, vars: &[T]) -> T {
        match &self.node {
            Node::Num(v) | Node::Param(_, v) => T::cst(*v),
            Node::Var(i) => vars[*i],
            Node::Neg(e) => -e.eval(vars),
            Node::Add(a, b) => a.eval(vars) + b.eval(vars),
            Node::Sub(a, b) => a.eval(vars) - b.eval(vars),
            Node::Mul(a, b) => a.eval(vars) * b.eval(vars),
            Node::Div(a, b) => a.eval(vars) / b.eval(vars),
            Node::PowI(a, k) => a.eval(vars).powi(*k),
            Node::PowF(a, c) => a.eval(vars).powf(*c),
            Node::Pow(a, b) => (b.eval(vars) * a.eval(vars).call(Func::Ln)).call(Func::Exp),
            Node::Call(f, a) => a.eval(vars).call(*f),
        }
    }

    /// The column of the innermost subexpression whose value at `vars` is not finite
    /// (where a `sqrt` of a negative number or a division by zero happens), if any.
    pub fn first_non_finite(&self, vars: &[f64]) -> Option<usize> {
        let children: Vec<&Expr> = match &self.node {
            Node::Num(_) | Node::Var(_) | Node::Param(..) => vec![],
            Node::Neg(a) | Node::PowI(a, _) | Node::PowF(a, _) | Node::Call(_, a) => vec![a],
            Node::Add(a, b)
            | Node::Sub(a, b)
            | Node::Mul(a, b)
            | Node::Div(a, b)
            | Node::Pow(a, b) => {
                vec![a, b]
            }
        };
        for child in children {
            if let Some(c) = child.first_non_finite(vars) {
                return Some(c);
            }
        }
        (!self.eval::<f64>(vars).is_finite()).then_some(self.column)
    }

    /// The canonical form: fully parenthesized, numbers in their shortest round-trip
    /// spelling, states and inputs by slot (`x0`, `u0`), parameters by the names given in
    /// `parameters` (the fingerprint passes slot names `p0`, `p1`, ... in name order, see
    /// [`crate::dynamics::Dynamics::canonical_f`]). Two
    /// spellings of the same tree (`2*x` and `2 * (x)`) have the same form.
    pub fn canonical(&self, states: usize, parameters: &[(String, f64)]) -> String {
        let mut out = String::new();
        self.write_canonical(&mut out, states, parameters);
        out
    }

    fn write_canonical(&self, out: &mut String, n: usize, params: &[(String, f64)]) {
        use std::fmt::Write;
        let bin = |out: &mut String, op: &str, a: &Expr, b: &Expr| {
            out.push('(');
            a.write_canonical(out, n, params);
            out.push_str(op);
            b.write_canonical(out, n, params);
            out.push(')');
        };
        match &self.node {
            Node::Num(v) => {
                let _ = write!(out, "{v:?}");
            }
            Node::Var(i) if *i < n => {
                let _ = write!(out, "x{i}");
            }
            Node::Var(i) => {
                let _ = write!(out, "u{}", i - n);
            }
            Node::Param(k, _) => out.push_str(&params[*k].0),
            Node::Neg(a) => {
                out.push_str("(-");
                a.write_canonical(out, n, params);
                out.push(')');
            }
            Node::Add(a, b) => bin(out, "+", a, b),
            Node::Sub(a, b) => bin(out, "-", a, b),
            Node::Mul(a, b) => bin(out, "*", a, b),
            Node::Div(a, b) => bin(out, "/", a, b),
            Node::Pow(a, b) => bin(out, "^", a, b),
            Node::PowI(a, k) => {
                out.push('(');
                a.write_canonical(out, n, params);
                let _ = write!(out, "^{k})");
            }
            Node::PowF(a, c) => {
                out.push('(');
                a.write_canonical(out, n, params);
                let _ = write!(out, "^{c:?})");
            }
            Node::Call(f, a) => {
                out.push_str(f.name());
                out.push('(');
                a.write_canonical(out, n, params);
                out.push(')');
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    fn parse(text: &str) -> Result<Expr, ExprError> {
        let states = names(&["r", "v", "a"]);
        let inputs = names(&["V"]);
        let parameters = vec![("g".to_string(), 9.80665)];
        Expr::parse(
            text,
            Symbols {
                states: &states,
                inputs: &inputs,
                parameters: &parameters,
            },
        )
    }

    #[test]
    fn precedence_and_associativity() {
        let at = |t: &str, vars: &[f64]| parse(t).unwrap().eval::<f64>(vars);
        let v = [2.0, 3.0, 0.5, -1.0];
        assert_eq!(at("r + v * a", &v), 3.5);
        assert_eq!(at("(r + v) * a", &v), 2.5);
        assert_eq!(at("-r^2", &v), -4.0);
        assert_eq!(at("2^3^2", &v), 512.0);
        assert_eq!(at("r/v/a", &v), 2.0 / 3.0 / 0.5);
        assert_eq!(at("r - v - a", &v), -1.5);
        assert_eq!(at("V^-2", &v), 1.0);
        assert_eq!(at("1e-3*r + .5 + 2.5E+1", &v), 0.002 + 0.5 + 25.0);
        assert_eq!(at("--r", &v), 2.0);
        assert_eq!(at("V^2", &v), 1.0, "integer powers of negative numbers");
        assert!((at("r^0.5", &v) - 2f64.sqrt()).abs() < 1e-15);
        assert!((at("r^v", &v) - 8.0).abs() < 1e-12);
        assert!((at("sin(pi/2) + g", &v) - 10.80665).abs() < 1e-12);
    }

    #[test]
    fn errors_name_the_column() {
        let cases = [
            ("5/7*(r*", 8, "ends where"),
            ("sin(a", 6, "expected `)` to close the `(` at column 4"),
            ("r +* v", 4, "`*` where"),
            ("foo(r)", 1, "unknown function `foo`"),
            ("2 r", 3, "expected an operator"),
            (
                "r + gg",
                5,
                "unknown symbol `gg` (states: r, v, a; inputs: V; parameters: g)",
            ),
            ("r**2", 3, "`**` is not an operator"),
            ("", 1, "ends where"),
            ("r)", 2, "without a matching"),
            ("r # v", 3, "unexpected character `#`"),
            ("1e+ * r", 2, "exponent"),
            ("sin + r", 1, "`sin` is a function"),
        ];
        for (text, column, message) in cases {
            let e = parse(text).unwrap_err();
            assert_eq!(e.column, column, "{text:?}: {e}");
            assert!(e.message.contains(message), "{text:?}: {e}");
        }
    }

    #[test]
    fn dual_numbers_give_the_exact_derivative() {
        let e = parse("5/7*(r*(0.44*V)^2 - g*sin(a))").unwrap();
        let (r, a, u) = (0.3, 0.2, 2.0);
        let seed = |k: usize| -> Vec<Dual64> {
            [r, 0.0, a, u]
                .iter()
                .enumerate()
                .map(|(i, &x)| {
                    if i == k {
                        Dual64::new(x, 1.0)
                    } else {
                        Dual64::from_re(x)
                    }
                })
                .collect()
        };
        let d = |k| e.eval(&seed(k)).eps;
        let c = 5.0 / 7.0;
        assert!((d(0) - c * (0.44 * u) * (0.44 * u)).abs() < 1e-15);
        assert_eq!(d(1), 0.0);
        assert!((d(2) + c * 9.80665 * a.cos()).abs() < 1e-14);
        assert!((d(3) - c * r * 2.0 * 0.44 * 0.44 * u).abs() < 1e-15);
    }

    #[test]
    fn the_first_non_finite_subexpression_is_located() {
        let e = parse("v + sqrt(r - 1)").unwrap();
        assert_eq!(e.first_non_finite(&[0.0, 0.0, 0.0, 0.0]), Some(5));
        assert_eq!(e.first_non_finite(&[2.0, 0.0, 0.0, 0.0]), None);
        let e = parse("1/(a*2)").unwrap();
        assert_eq!(e.first_non_finite(&[0.0; 4]), Some(2));
    }

    #[test]
    fn the_canonical_form_ignores_spelling() {
        let p = [("g".to_string(), 9.80665)];
        let a = parse("2*r + g*sin(a)").unwrap().canonical(3, &p);
        let b = parse(" (2 * (r)) + (g * sin( a ))")
            .unwrap()
            .canonical(3, &p);
        assert_eq!(a, b);
        assert_eq!(a, "((2.0*x0)+(g*sin(x2)))");
        assert_ne!(a, parse("2*r + g*sin(v)").unwrap().canonical(3, &p));
        assert_eq!(parse("V^2").unwrap().canonical(3, &p), "(u0^2)");
    }
}
