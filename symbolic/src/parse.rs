//! Parser for infix expression strings as used in spec files:
//! `+ - * / ^` (integer exponents), unary minus, parentheses, numbers,
//! names (resolved by the caller: states, inputs, parameters) and the
//! functions `sin cos tanh exp sqrt abs`. Errors carry line and column
//! (1-based, within the string).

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
            } else if "+-*/^(),".contains(c) {
                toks.push((Tok::Sym(c), i));
                i += 1;
            } else {
                let (line, column) = position(src, i);
                let ch = src[i..].chars().next().unwrap_or('?');
                return Err(ParseError {
                    line,
                    column,
                    message: format!("unexpected character '{ch}'"),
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
pub const FUNCTIONS: [&str; 6] = [
    Op::FUNCTIONS[0].name(),
    Op::FUNCTIONS[1].name(),
    Op::FUNCTIONS[2].name(),
    Op::FUNCTIONS[3].name(),
    Op::FUNCTIONS[4].name(),
    Op::FUNCTIONS[5].name(),
];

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
        let mut sign = 1i32;
        if *self.peek() == Tok::Sym('-') {
            sign = -1;
            self.pos += 1;
        }
        let k = match self.peek().clone() {
            Tok::Num(v) if v.fract() == 0.0 && v.abs() <= 64.0 => v as i32,
            Tok::Num(v) => {
                return Err(self.err_at(
                    at,
                    format!("exponent {v} is not an integer in [-64, 64]; use sqrt or exp"),
                ));
            }
            t => {
                return Err(self.err_at(
                    at,
                    format!("expected an integer exponent, found {}", Self::describe(&t)),
                ))
            }
        };
        self.pos += 1;
        Ok(self.g.powi(base, sign * k))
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
                    self.pos += 1;
                    let a = self.expr()?;
                    self.expect(')')?;
                    Ok(self.g.add_node(op, [a, a]))
                } else if *self.peek() == Tok::Sym('(') {
                    Err(self.err_at(
                        at,
                        format!(
                            "unknown function '{name}' (known: {})",
                            FUNCTIONS.join(", ")
                        ),
                    ))
                } else {
                    (self.resolve)(self.g, &name)
                        .ok_or_else(|| self.err_at(at, format!("unknown symbol '{name}'")))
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
        let err = parse_expr(&mut g, "x ^ 0.5", vars).unwrap_err();
        assert!(err.message.contains("not an integer"), "{err}");
        let err = parse_expr(&mut g, "foo(x)", vars).unwrap_err();
        assert!(err.message.contains("unknown function"), "{err}");
        let err = parse_expr(&mut g, "x $ y", vars).unwrap_err();
        assert_eq!(err.column, 3);
    }
}
