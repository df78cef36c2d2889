//! Parser for infix expression strings as used in spec files:
//! `+ - * /`, powers `^` (also spelt `**`), unary minus, parentheses,
//! numbers, names (resolved by the caller: states, inputs, parameters; `pi`
//! is π unless the caller resolves it), the functions of the op table
//! (`sin cos tanh exp sqrt abs atan log`) and functions written through them
//! ([`SUGAR`]: `ln log10 log2 tan sinh cosh asin acos min max hypot`). Errors carry line and
//! column (1-based, within the string).
//!
//! A power `a ^ p` with an exponent that is constant (a number, a parameter,
//! a constant expression in parentheses) is `powi` for an integer `p` in
//! [−64, 64], `sqrt(a)^(2p)` for a half-integer `p` (|p| ≤ 32), and
//! `exp(p · log a)` otherwise; an exponent that depends on the state is
//! `exp(p · log a)` too. The last two need `a > 0`, the half-integer one
//! `a ≥ 0` (the spec's load-time checks say where that fails).

use crate::graph::{Graph, Id};
use crate::op::Op;

/// A parse error with its position inside the expression string.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("line {line}, column {column}: {message}")]
pub struct ParseError {
    /// 1-based line within the expression string.
    pub line: usize,
    /// 1-based column within the line.
    pub column: usize,
    /// What went wrong.
    pub message: String,
}

#[derive(Debug, Clone, PartialEq)]
enum Tok {
    Num(f64),
    Name(String),
    Sym(char),
    End,
}

struct Lexer<'a> {
    src: &'a str,
    toks: Vec<(Tok, usize)>,
}

fn position(src: &str, offset: usize) -> (usize, usize) {
    let before = &src[..offset.min(src.len())];
    let line = before.matches('\n').count() + 1;
    let column = before
        .rfind('\n')
        .map_or(before.chars().count(), |p| before[p + 1..].chars().count())
        + 1;
    (line, column)
}

impl<'a> Lexer<'a> {
    fn run(src: &'a str) -> Result<Self, ParseError> {
        let mut toks = Vec::new();
        let bytes = src.as_bytes();
        let mut i = 0;
        while i < bytes.len() {
            let c = bytes[i] as char;
            if c.is_whitespace() {
                i += 1;
            } else if c.is_ascii_digit()
                || (c == '.' && bytes.get(i + 1).is_some_and(|b| b.is_ascii_digit()))
            {
                let start = i;
                while i < bytes.len() && (bytes[i].is_ascii_digit() || bytes[i] == b'.') {
                    i += 1;
                }
                if i < bytes.len() && (bytes[i] == b'e' || bytes[i] == b'E') {
                    let mut j = i + 1;
                    if j < bytes.len() && (bytes[j] == b'+' || bytes[j] == b'-') {
                        j += 1;
                    }
                    if j < bytes.len() && bytes[j].is_ascii_digit() {
                        i = j;
                        while i < bytes.len() && bytes[i].is_ascii_digit() {
                            i += 1;
                        }
                    }
                }
                let text = &src[start..i];
                let v: f64 = text.parse().map_err(|_| {
                    let (line, column) = position(src, start);
                    ParseError {
                        line,
                        column,
                        message: format!("bad number '{text}'"),
                    }
                })?;
                toks.push((Tok::Num(v), start));
            } else if c.is_ascii_alphabetic() || c == '_' {
                let start = i;
                while i < bytes.len() && (bytes[i].is_ascii_alphanumeric() || bytes[i] == b'_') {
                    i += 1;
                }
                toks.push((Tok::Name(src[start..i].to_string()), start));
            } else if c == '*' && bytes.get(i + 1) == Some(&b'*') {
                // `**`, Python's spelling of a power
                toks.push((Tok::Sym('^'), i));
                i += 2;
            } else if "+-*/^(),".contains(c) {
                toks.push((Tok::Sym(c), i));
                i += 1;
            } else {
                let (line, column) = position(src, i);
                let ch = src[i..].chars().next().unwrap_or('?');
                return Err(ParseError {
                    line,
                    column,
                    message: if ch.is_alphabetic() {
                        format!(
                            "unexpected character '{ch}': names are ASCII identifiers \
                             ([A-Za-z_][A-Za-z0-9_]*), e.g. `theta` for θ"
                        )
                    } else {
                        format!("unexpected character '{ch}'")
                    },
                });
            }
        }
        toks.push((Tok::End, src.len()));
        Ok(Lexer { src, toks })
    }
}

/// Deepest nesting of parentheses, function calls and unary signs the parser
/// accepts: the parser is recursive, and outside input must not be able to
/// overflow its stack (a crash, not an error).
pub const MAX_NESTING: usize = 256;

struct Parser<'a, 'g, F> {
    lex: Lexer<'a>,
    pos: usize,
    /// Current recursion depth (see [`MAX_NESTING`]).
    depth: usize,
    g: &'g mut Graph,
    resolve: F,
}

/// The function names of the expression syntax (reserved: no state, input
/// or parameter may be called so, see [`crate::names`]).
/// Spelt by [`Op::name`] of [`Op::FUNCTIONS`].
pub const FUNCTIONS: [&str; 8] = [
    Op::FUNCTIONS[0].name(),
    Op::FUNCTIONS[1].name(),
    Op::FUNCTIONS[2].name(),
    Op::FUNCTIONS[3].name(),
    Op::FUNCTIONS[4].name(),
    Op::FUNCTIONS[5].name(),
    Op::FUNCTIONS[6].name(),
    Op::FUNCTIONS[7].name(),
];

/// Functions of the expression syntax that are written through the op
/// table's functions when parsed (so the IR, the prover, the SMT and Rust
/// writers need nothing of their own for them): `ln a = log a`,
/// `tan a = sin a / cos a`, `sinh a = (exp a − exp(−a))/2`,
/// `cosh a = (exp a + exp(−a))/2`, `asin a = atan(a / sqrt(1 − a²))`,
/// `acos a = π/2 − asin a`, `min(a, b) = (a + b − |a − b|)/2`,
/// `max(a, b) = (a + b + |a − b|)/2`, `log10 a = log a / log 10`,
/// `log2 a = log a / log 2`, `hypot(a, b) = sqrt(a² + b²)`. Their names are
/// not reserved: a name is a call only when `(` follows it.
pub const SUGAR: [(&str, usize); 11] = [
    ("ln", 1),
    ("log10", 1),
    ("log2", 1),
    ("hypot", 2),
    ("tan", 1),
    ("sinh", 1),
    ("cosh", 1),
    ("asin", 1),
    ("acos", 1),
    ("min", 2),
    ("max", 2),
];

/// Discontinuous functions a user may reach for (friction, switching), refused
/// with a hint to smooth them rather than as unknown.
const DISCONTINUOUS: [&str; 8] = [
    "sign",
    "sgn",
    "signum",
    "heaviside",
    "step",
    "floor",
    "ceil",
    "round",
];

/// The functions' names as listed in errors: the op table's, then [`SUGAR`].
fn known_functions() -> String {
    let mut names: Vec<&str> = FUNCTIONS.to_vec();
    names.extend(SUGAR.iter().map(|(n, _)| *n));
    names.join(", ")
}

/// `name(args)` for a function of [`SUGAR`], built from the op table's functions.
fn sugar(g: &mut Graph, name: &str, args: &[Id]) -> Id {
    let half = g.constant(0.5);
    match (name, args) {
        ("ln", [a]) => g.log(*a),
        ("log10", [a]) | ("log2", [a]) => {
            let l = g.log(*a);
            let base = if name == "log10" {
                std::f64::consts::LN_10
            } else {
                std::f64::consts::LN_2
            };
            let k = g.constant(1.0 / base);
            g.mul(k, l)
        }
        ("hypot", [a, b]) => {
            let (a2, b2) = (g.powi(*a, 2), g.powi(*b, 2));
            let s = g.add(a2, b2);
            g.sqrt(s)
        }
        ("tan", [a]) => {
            let (s, c) = (g.sin(*a), g.cos(*a));
            g.div(s, c)
        }
        ("sinh", [a]) | ("cosh", [a]) => {
            let e = g.exp(*a);
            let na = g.neg(*a);
            let en = g.exp(na);
            let s = if name == "sinh" {
                g.sub(e, en)
            } else {
                g.add(e, en)
            };
            g.mul(half, s)
        }
        ("asin", [a]) | ("acos", [a]) => {
            let one = g.constant(1.0);
            let a2 = g.powi(*a, 2);
            let c2 = g.sub(one, a2);
            let c = g.sqrt(c2);
            let q = g.div(*a, c);
            let asin = g.atan(q);
            if name == "asin" {
                asin
            } else {
                let hp = g.constant(std::f64::consts::FRAC_PI_2);
                g.sub(hp, asin)
            }
        }
        ("min", [a, b]) | ("max", [a, b]) => {
            let s = g.add(*a, *b);
            let d = g.sub(*a, *b);
            let ad = g.abs(d);
            let t = if name == "min" {
                g.sub(s, ad)
            } else {
                g.add(s, ad)
            };
            g.mul(half, t)
        }
        _ => unreachable!("sugar `{name}` with {} arguments", args.len()),
    }
}

/// The value of `e` if it depends on no variable (a constant exponent).
fn constant_value(g: &Graph, e: Id) -> Option<f64> {
    let free = g
        .reachable(&[e])
        .iter()
        .any(|&id| g.node(id).op.var_index().is_some());
    (!free).then(|| g.eval(&[e], &[])[0])
}

impl<'a, 'g, F: FnMut(&mut Graph, &str) -> Option<Id>> Parser<'a, 'g, F> {
    fn peek(&self) -> &Tok {
        &self.lex.toks[self.pos].0
    }

    fn err_at(&self, pos: usize, message: String) -> ParseError {
        let (line, column) = position(self.lex.src, self.lex.toks[pos].1);
        ParseError {
            line,
            column,
            message,
        }
    }

    fn err(&self, message: impl Into<String>) -> ParseError {
        self.err_at(self.pos, message.into())
    }

    fn describe(t: &Tok) -> String {
        match t {
            Tok::Num(v) => format!("number {v}"),
            Tok::Name(n) => format!("name '{n}'"),
            Tok::Sym(c) => format!("'{c}'"),
            Tok::End => "end of expression".into(),
        }
    }

    fn expect(&mut self, c: char) -> Result<(), ParseError> {
        if *self.peek() == Tok::Sym(c) {
            self.pos += 1;
            Ok(())
        } else {
            Err(self.err(format!(
                "expected '{c}', found {}",
                Self::describe(self.peek())
            )))
        }
    }

    fn expr(&mut self) -> Result<Id, ParseError> {
        let mut lhs = self.term()?;
        loop {
            match self.peek() {
                Tok::Sym('+') => {
                    self.pos += 1;
                    let r = self.term()?;
                    lhs = self.g.add(lhs, r);
                }
                Tok::Sym('-') => {
                    self.pos += 1;
                    let r = self.term()?;
                    lhs = self.g.sub(lhs, r);
                }
                _ => return Ok(lhs),
            }
        }
    }

    fn term(&mut self) -> Result<Id, ParseError> {
        let mut lhs = self.unary()?;
        loop {
            match self.peek() {
                Tok::Sym('*') => {
                    self.pos += 1;
                    let r = self.unary()?;
                    lhs = self.g.mul(lhs, r);
                }
                Tok::Sym('/') => {
                    self.pos += 1;
                    let r = self.unary()?;
                    lhs = self.g.div(lhs, r);
                }
                _ => return Ok(lhs),
            }
        }
    }

    /// Every recursion of the grammar passes through here, so this is where
    /// the nesting is bounded.
    fn unary(&mut self) -> Result<Id, ParseError> {
        if self.depth >= MAX_NESTING {
            return Err(self.err(format!("nested more than {MAX_NESTING} levels deep")));
        }
        self.depth += 1;
        let r = self.unary_inner();
        self.depth -= 1;
        r
    }

    fn unary_inner(&mut self) -> Result<Id, ParseError> {
        match self.peek() {
            Tok::Sym('-') => {
                self.pos += 1;
                let a = self.unary()?;
                Ok(self.g.neg(a))
            }
            Tok::Sym('+') => {
                self.pos += 1;
                self.unary()
            }
            _ => self.power(),
        }
    }

    fn power(&mut self) -> Result<Id, ParseError> {
        let base = self.atom()?;
        if *self.peek() != Tok::Sym('^') {
            return Ok(base);
        }
        self.pos += 1;
        let at = self.pos;
        let mut negative = false;
        match self.peek() {
            Tok::Sym('-') => {
                negative = true;
                self.pos += 1;
            }
            Tok::Sym('+') => self.pos += 1,
            _ => {}
        }
        let mut exponent = self.atom()?;
        if *self.peek() == Tok::Sym('^') {
            return Err(self.err(
                "a power of a power (`a^b^c`): write the exponent in parentheses, `a^(b^c)` or `(a^b)^c`",
            ));
        }
        let Some(p) = constant_value(self.g, exponent) else {
            // a state-dependent exponent: exp(b · log a), defined for a > 0
            if negative {
                exponent = self.g.neg(exponent);
            }
            let l = self.g.log(base);
            let t = self.g.mul(exponent, l);
            return Ok(self.g.exp(t));
        };
        let p = if negative { -p } else { p };
        if !p.is_finite() {
            return Err(self.err_at(at, format!("exponent {p} is not finite")));
        }
        if p.fract() == 0.0 {
            if p.abs() > 64.0 {
                return Err(
                    self.err_at(at, format!("exponent {p} is an integer outside [-64, 64]"))
                );
            }
            return Ok(self.g.powi(base, p as i32));
        }
        if (2.0 * p).fract() == 0.0 && p.abs() <= 32.0 {
            // a half-integer power: sqrt(a)^(2p), defined for a ≥ 0
            let r = self.g.sqrt(base);
            return Ok(self.g.powi(r, (2.0 * p) as i32));
        }
        let l = self.g.log(base);
        let pc = self.g.constant(p);
        let t = self.g.mul(pc, l);
        Ok(self.g.exp(t))
    }

    /// The arguments of a call `name(a, b, …)` with `arity` of them (the
    /// name is read; the next token is `(`).
    fn call_args(&mut self, name: &str, arity: usize) -> Result<Vec<Id>, ParseError> {
        self.expect('(')?;
        let mut args = vec![self.expr()?];
        while *self.peek() == Tok::Sym(',') {
            self.pos += 1;
            args.push(self.expr()?);
        }
        if args.len() != arity {
            return Err(self.err(format!(
                "function '{name}' takes {arity} argument{}, found {}",
                if arity == 1 { "" } else { "s" },
                args.len()
            )));
        }
        self.expect(')')?;
        Ok(args)
    }

    fn atom(&mut self) -> Result<Id, ParseError> {
        let at = self.pos;
        match self.peek().clone() {
            Tok::Num(v) => {
                self.pos += 1;
                Ok(self.g.constant(v))
            }
            Tok::Sym('(') => {
                self.pos += 1;
                let e = self.expr()?;
                self.expect(')')?;
                Ok(e)
            }
            Tok::Name(name) => {
                self.pos += 1;
                if let Some(op) = Op::function(&name) {
                    if *self.peek() != Tok::Sym('(') {
                        return Err(self.err(format!("expected '(' after function '{name}'")));
                    }
                    let a = self.call_args(&name, 1)?[0];
                    Ok(self.g.add_node(op, [a, a]))
                } else if *self.peek() == Tok::Sym('(') {
                    let Some(&(_, arity)) = SUGAR.iter().find(|(n, _)| *n == name) else {
                        if DISCONTINUOUS.contains(&name.as_str()) {
                            return Err(self.err_at(
                                at,
                                format!(
                                    "'{name}' is discontinuous: f and g must be continuous on X \
                                     and differentiable at the origin (the linearisation and the \
                                     certificate's decrease argument need it); write a smooth \
                                     version, e.g. tanh(v / eps) or v / sqrt(v^2 + eps^2) for \
                                     sign(v), with eps a small parameter"
                                ),
                            ));
                        }
                        return Err(self.err_at(
                            at,
                            format!("unknown function '{name}' (known: {})", known_functions()),
                        ));
                    };
                    let args = self.call_args(&name, arity)?;
                    Ok(sugar(self.g, &name, &args))
                } else if let Some(id) = (self.resolve)(self.g, &name) {
                    Ok(id)
                } else if name == "pi" {
                    Ok(self.g.constant(std::f64::consts::PI))
                } else {
                    Err(self.err_at(at, format!("unknown symbol '{name}'")))
                }
            }
            t => Err(self.err(format!(
                "expected a number, name or '(', found {}",
                Self::describe(&t)
            ))),
        }
    }
}

/// Parse `src` into `g`. Names that are not functions are passed to
/// `resolve`, which returns the node they stand for (a variable, a
/// parameter's constant, ...) or `None` for an unknown symbol.
pub fn parse_expr<F>(g: &mut Graph, src: &str, resolve: F) -> Result<Id, ParseError>
where
    F: FnMut(&mut Graph, &str) -> Option<Id>,
{
    let lex = Lexer::run(src)?;
    let mut p = Parser {
        lex,
        pos: 0,
        depth: 0,
        g,
        resolve,
    };
    if *p.peek() == Tok::End {
        return Err(p.err("empty expression"));
    }
    let e = p.expr()?;
    if *p.peek() != Tok::End {
        return Err(p.err(format!(
            "unexpected {} after the expression",
            Parser::<F>::describe(p.peek())
        )));
    }
    Ok(e)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars(g: &mut Graph, name: &str) -> Option<Id> {
        match name {
            "x" => Some(g.var(0)),
            "y" => Some(g.var(1)),
            "k" => Some(g.constant(2.0)),
            _ => None,
        }
    }

    #[test]
    fn precedence_and_values() {
        let mut g = Graph::with_vars(&["x", "y"]);
        let e = parse_expr(&mut g, "-x^2 + 3*y/k - sin(x)*cos(y) + 1e-3", vars).unwrap();
        let (x, y) = (0.7f64, -1.3f64);
        let want = -(x * x) + 3.0 * y / 2.0 - x.sin() * y.cos() + 1e-3;
        let got = g.eval(&[e], &[x, y])[0];
        assert!((got - want).abs() < 1e-15, "{got} vs {want}");
    }

    /// The syntax beyond the op table (`**`, `pi`, real exponents, the
    /// sugar functions) against std's f64 functions.
    #[test]
    fn sugar_powers_and_pi_match_std() {
        type Reference = fn(f64, f64) -> f64;
        let cases: [(&str, Reference); 20] = [
            ("x**2 + y**-1", |x, y| x * x + 1.0 / y),
            ("pi * x", |x, _| std::f64::consts::PI * x),
            ("atan(x) + log(y)", |x, y| x.atan() + y.ln()),
            ("ln(y)", |_, y| y.ln()),
            ("tan(x)", |x, _| x.tan()),
            ("sinh(x)", |x, _| x.sinh()),
            ("cosh(x)", |x, _| x.cosh()),
            ("asin(x / 2)", |x, _| (x / 2.0).asin()),
            ("acos(x / 2)", |x, _| (x / 2.0).acos()),
            ("min(x, y)", |x, y| x.min(y)),
            ("max(x, y)", |x, y| x.max(y)),
            ("y^1.5", |_, y| y.powf(1.5)),
            ("y^-0.5", |_, y| y.powf(-0.5)),
            ("y^(1/3)", |_, y| y.cbrt()),
            ("y^0.3", |_, y| y.powf(0.3)),
            ("y^k", |_, y| y * y),
            ("y^x", |x, y| y.powf(x)),
            ("log10(y)", |_, y| y.log10()),
            ("log2(y)", |_, y| y.log2()),
            ("hypot(x, y)", |x, y| x.hypot(y)),
        ];
        for (src, want) in cases {
            let mut g = Graph::with_vars(&["x", "y"]);
            let e = parse_expr(&mut g, src, vars).unwrap_or_else(|e| panic!("{src}: {e}"));
            for (x, y) in [(0.7, 1.3), (-0.4, 2.5), (1.1, 0.2)] {
                let (got, want) = (g.eval(&[e], &[x, y])[0], want(x, y));
                assert!(
                    (got - want).abs() <= 1e-14 * (1.0 + want.abs()),
                    "{src} at ({x}, {y}): {got} vs {want}"
                );
            }
        }
        // a caller's own `pi` wins
        let mut g = Graph::new();
        let e = parse_expr(&mut g, "pi", |g, n| (n == "pi").then(|| g.constant(3.0))).unwrap();
        assert_eq!(g.eval(&[e], &[])[0], 3.0);
    }

    #[test]
    fn unknown_symbol_has_position() {
        let mut g = Graph::new();
        let err = parse_expr(&mut g, "x +\n  2*zeta", vars).unwrap_err();
        assert_eq!((err.line, err.column), (2, 5));
        assert!(err.message.contains("unknown symbol 'zeta'"), "{err}");
    }

    #[test]
    fn malformed_expressions_are_rejected_with_position() {
        let mut g = Graph::new();
        let err = parse_expr(&mut g, "x * (y + 1", vars).unwrap_err();
        assert!(err.message.contains("expected ')'"), "{err}");
        assert_eq!(err.column, 11);
        let err = parse_expr(&mut g, "x ^ 100", vars).unwrap_err();
        assert!(err.message.contains("outside [-64, 64]"), "{err}");
        let err = parse_expr(&mut g, "x ^ 2 ^ 3", vars).unwrap_err();
        assert!(err.message.contains("power of a power"), "{err}");
        let err = parse_expr(&mut g, "min(x)", vars).unwrap_err();
        assert!(err.message.contains("takes 2 arguments, found 1"), "{err}");
        let err = parse_expr(&mut g, "sin(x, y)", vars).unwrap_err();
        assert!(err.message.contains("takes 1 argument, found 2"), "{err}");
        let err = parse_expr(&mut g, "foo(x)", vars).unwrap_err();
        assert!(err.message.contains("unknown function"), "{err}");
        let err = parse_expr(&mut g, "x - 0.2 * sign(y)", vars).unwrap_err();
        assert!(err.message.contains("'sign' is discontinuous"), "{err}");
        assert!(err.message.contains("tanh(v / eps)"), "{err}");
        assert_eq!(err.column, 11);
        let err = parse_expr(&mut g, "x + θ", vars).unwrap_err();
        assert!(err.message.contains("names are ASCII identifiers"), "{err}");
        let err = parse_expr(&mut g, "x $ y", vars).unwrap_err();
        assert_eq!(err.column, 3);
    }
}
