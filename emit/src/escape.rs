//! The one escaping routine per output format for text that comes from
//! outside (names and strings of `model.json` and `certificate.json`, file
//! names): whatever the text holds, the output keeps its structure (no added
//! line, key, table, command or code).
//!
//! * TOML: not here. `Cargo.toml` is serialised from a typed value by the
//!   `toml` crate ([`crate::rust`]), never formatted by hand.
//! * Rust: text goes into doc attributes through `quote` (a string literal
//!   token), and through [`md_code`] since rustdoc reads docs as Markdown.
//! * Markdown: [`md_code`] (a code span, for names), [`md_cell_code`] (a code
//!   span in a table cell) and [`md_text`] (inline text).
//! * SMT-LIB: [`smt_comment`] (one comment line).
//! * Plain text (audit print-outs): [`text_line`].
//!
//! The loaders already refuse names outside the rules of
//! [`symbolic::names`]; these routines keep every writer safe on its own,
//! for text the rules do not cover and for models built in code.

/// `c` as a visible escape (`\n`, `\u{0}`, ...) if it is a control
/// character, a Unicode line/paragraph separator or a bidirectional
/// formatting character, else `None`. (rustc denies bidi characters in
/// comments and literals, and they can make text read other than it is.)
fn control_escape(c: char) -> Option<String> {
    let bidi = matches!(c, '\u{200e}' | '\u{200f}' | '\u{61c}' | '\u{202a}'..='\u{202e}' | '\u{2066}'..='\u{2069}');
    if c.is_control() || bidi || matches!(c, '\u{2028}' | '\u{2029}') {
        Some(c.escape_default().collect())
    } else {
        None
    }
}

/// `s` on one line: control characters (newlines, NUL, escape, ...) and
/// Unicode line separators written as Rust-style escapes (`\n`, `\u{0}`), and
/// `\` doubled so the escapes are unambiguous. Everything else is kept.
pub fn text_line(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match control_escape(c) {
            Some(e) => out.push_str(&e),
            None if c == '\\' => out.push_str("\\\\"),
            None => out.push(c),
        }
    }
    out
}

/// A Markdown code span showing `s` literally, on one line: the content is
/// [`text_line`], fenced by one backtick more than its longest run of
/// backticks (CommonMark's rule), padded with a space where it starts or ends
/// with a backtick or a space. Nothing inside a code span is Markdown or
/// HTML, so `*`, `[`, `<` and `-->` are inert.
pub fn md_code(s: &str) -> String {
    let body = text_line(s);
    let longest = body.split(|c| c != '`').map(str::len).max().unwrap_or(0);
    let fence = "`".repeat(longest + 1);
    let pad = body.starts_with(['`', ' ']) || body.ends_with(['`', ' ']) || body.is_empty();
    let sp = if pad { " " } else { "" };
    format!("{fence}{sp}{body}{sp}{fence}")
}

/// [`md_code`] for a table cell: GitHub tables split cells at `|` even
/// inside code spans unless it is written `\|` (which the table parser turns
/// back into `|` before the span is read).
pub fn md_cell_code(s: &str) -> String {
    md_code(s).replace('|', "\\|")
}

/// `s` as Markdown inline text that reads literally, on one line:
/// [`text_line`], then a backslash before every ASCII punctuation character
/// that Markdown or GitHub's extensions give a meaning inline (emphasis,
/// code, links, HTML, entities, tables, strike-through, headings). For
/// free text such as certificate values; names go into [`md_code`].
pub fn md_text(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in text_line(s).chars() {
        if matches!(
            c,
            '\\' | '`' | '*' | '_' | '[' | ']' | '<' | '>' | '|' | '!' | '&' | '~' | '#'
        ) {
            out.push('\\');
        }
        out.push(c);
    }
    out
}

pub use symbolic::smt::smt_comment;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn code_spans_fence_backticks_and_escape_newlines() {
        assert_eq!(md_code("pendulum"), "`pendulum`");
        assert_eq!(md_code("a`b"), "``a`b``");
        assert_eq!(md_code("`x"), "`` `x ``");
        assert_eq!(md_code(""), "`  `");
        assert_eq!(md_code("a\nb\\n"), "`a\\nb\\\\n`");
        assert_eq!(md_cell_code("a|b"), "`a\\|b`");
        assert_eq!(md_text("proved"), "proved");
        assert_eq!(md_text("a*b*\n[x](y)"), "a\\*b\\*\\\\n\\[x\\](y)");
    }

    #[test]
    fn smt_comments_are_one_printable_line() {
        assert_eq!(smt_comment("x in [0, 1]"), "; x in [0, 1]\n");
        let c = smt_comment("a\n(assert false)\r\0ü");
        assert_eq!(c.lines().count(), 1);
        assert!(c.trim_end().chars().all(|c| (' '..='~').contains(&c)));
    }
}
