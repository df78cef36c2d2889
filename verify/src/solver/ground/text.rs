//! The ground file's frame: the prelude sent once per solver process, and
//! a box's body between `(push 1)` and `(pop 1)`.

/// Logic and shared macros, sent once per solver process.
pub const PRELUDE: &str =
    "(set-logic QF_NRA)\n(define-fun ab ((x Real)) Real (ite (>= x 0.0) x (- x)))\n";
const OPEN: &str = "(push 1)\n";
const CLOSE: &str = "(pop 1)\n(exit)\n";

/// A whole file: [`PRELUDE`], `(push 1)`, the body, `(pop 1)`, `(exit)`.
pub fn file_text(body: &str) -> String {
    let mut s = String::with_capacity(PRELUDE.len() + OPEN.len() + body.len() + CLOSE.len());
    s.push_str(PRELUDE);
    s.push_str(OPEN);
    s.push_str(body);
    s.push_str(CLOSE);
    s
}

/// The body of a ground file (`None` if `text` is not one). A body must be
/// closed: its `push`/`pop` commands balanced (depth never below 0, every
/// `pop` of one level) and no command that could reach outside its box in a
/// batch (`reset`, `exit`, `echo`, `set-logic`, `set-option`); a text that
/// is not runs on its own, never in a batch.
pub fn body_of(text: &str) -> Option<&str> {
    let body = text
        .strip_prefix(PRELUDE)?
        .strip_prefix(OPEN)?
        .strip_suffix(CLOSE)?;
    closed(body).then_some(body)
}

fn closed(body: &str) -> bool {
    const FORBIDDEN: [&str; 5] = ["(reset", "(exit", "(echo", "(set-logic", "(set-option"];
    if FORBIDDEN.iter().any(|f| body.contains(f)) {
        return false;
    }
    let mut depth = 0i64;
    let mut rest = body;
    while let Some(i) = rest.find("(p") {
        let r = &rest[i..];
        if r.starts_with("(push") {
            if !r.starts_with("(push 1)") {
                return false;
            }
            depth += 1;
        } else if r.starts_with("(pop") {
            if !r.starts_with("(pop 1)") || depth == 0 {
                return false;
            }
            depth -= 1;
        }
        rest = &r[2..];
    }
    depth == 0
}
