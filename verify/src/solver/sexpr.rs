//! A small s-expression reader for solver output (answers, models, errors).

/// One s-expression: an atom (symbol, numeral, decimal, `"string"`) or a list.
#[derive(Clone, Debug, PartialEq)]
pub enum Sexp {
    /// An atom, with string quotes kept for string literals.
    Atom(String),
    /// A parenthesised list.
    List(Vec<Sexp>),
}

impl Sexp {
    /// The atom's text, if this is an atom.
    pub fn atom(&self) -> Option<&str> {
        match self {
            Sexp::Atom(a) => Some(a),
            Sexp::List(_) => None,
        }
    }

    /// The list's items, if this is a list.
    pub fn list(&self) -> Option<&[Sexp]> {
        match self {
            Sexp::List(l) => Some(l),
            Sexp::Atom(_) => None,
        }
    }

    /// Print back as text.
    pub fn to_text(&self) -> String {
        match self {
            Sexp::Atom(a) => a.clone(),
            Sexp::List(l) => {
                let inner: Vec<String> = l.iter().map(Sexp::to_text).collect();
                format!("({})", inner.join(" "))
            }
        }
    }
}

/// Parse a whole text into top-level s-expressions. Returns the items read
/// and, if the text does not parse completely (unbalanced parentheses, an
/// unterminated string), a description of the problem.
pub fn parse_all(text: &str) -> (Vec<Sexp>, Option<String>) {
    let chars: Vec<char> = text.chars().collect();
    let mut i = 0;
    let mut stack: Vec<Vec<Sexp>> = vec![Vec::new()];
    while i < chars.len() {
        let c = chars[i];
        match c {
            ';' => {
                while i < chars.len() && chars[i] != '\n' {
                    i += 1;
                }
            }
            '(' => {
                stack.push(Vec::new());
                i += 1;
            }
            ')' => {
                if stack.len() < 2 {
                    let items = stack.pop().unwrap_or_default();
                    return (items, Some(format!("unbalanced ')' at character {i}")));
                }
                let l = stack.pop().unwrap_or_default();
                if let Some(top) = stack.last_mut() {
                    top.push(Sexp::List(l));
                }
                i += 1;
            }
            '"' => {
                let start = i;
                i += 1;
                while i < chars.len() {
                    if chars[i] == '"' {
                        if i + 1 < chars.len() && chars[i + 1] == '"' {
                            i += 2;
                            continue;
                        }
                        break;
                    }
                    i += 1;
                }
                if i >= chars.len() {
                    let items = stack.swap_remove(0);
                    return (items, Some("unterminated string".into()));
                }
                let s: String = chars[start..=i].iter().collect();
                if let Some(top) = stack.last_mut() {
                    top.push(Sexp::Atom(s));
                }
                i += 1;
            }
            '|' => {
                let start = i;
                i += 1;
                while i < chars.len() && chars[i] != '|' {
                    i += 1;
                }
                if i >= chars.len() {
                    let items = stack.swap_remove(0);
                    return (items, Some("unterminated quoted symbol".into()));
                }
                let s: String = chars[start + 1..i].iter().collect();
                if let Some(top) = stack.last_mut() {
                    top.push(Sexp::Atom(s));
                }
                i += 1;
            }
            c if c.is_whitespace() => i += 1,
            _ => {
                let start = i;
                while i < chars.len()
                    && !chars[i].is_whitespace()
                    && !matches!(chars[i], '(' | ')' | ';' | '"')
                {
                    i += 1;
                }
                let s: String = chars[start..i].iter().collect();
                if let Some(top) = stack.last_mut() {
                    top.push(Sexp::Atom(s));
                }
            }
        }
    }
    if stack.len() != 1 {
        let items = stack.swap_remove(0);
        return (items, Some("unbalanced '(' at end of output".into()));
    }
    (stack.pop().unwrap_or_default(), None)
}

/// The value of a numeric SMT-LIB term (`1.5`, `3`, `(- t)`, `(/ a b)`,
/// `(* a b)`, `(+ a b)`, a decimal with a trailing `?` as z3 prints approximations)
/// as an f64 (rounded). `None` for anything else (e.g. `root-obj`).
pub fn numeric_value(s: &Sexp) -> Option<f64> {
    match s {
        Sexp::Atom(a) => {
            let a = a.trim_end_matches('?');
            if a.chars().all(|c| c.is_ascii_digit() || c == '.')
                && a.chars().any(|c| c.is_ascii_digit())
            {
                a.parse::<f64>().ok()
            } else {
                None
            }
        }
        Sexp::List(l) => {
            let head = l.first()?.atom()?;
            let args: Option<Vec<f64>> = l[1..].iter().map(numeric_value).collect();
            let args = args?;
            match (head, args.as_slice()) {
                ("-", [x]) => Some(-x),
                ("-", [x, y]) => Some(x - y),
                ("/", [x, y]) => Some(x / y),
                ("*", [x, y]) => Some(x * y),
                ("+", [x, y]) => Some(x + y),
                _ => None,
            }
        }
    }
}
