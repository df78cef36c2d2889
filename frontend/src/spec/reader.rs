//! Typed reads out of the spanned TOML tree; every error names the origin,
//! the line and column and the field.

use std::collections::BTreeMap;
use std::ops::Range;

use symbolic::{Graph, Id};
use toml::de::{DeTable, DeValue};
use toml::Spanned;

use super::SpecError;

/// 1-based (line, column) of byte `offset` in `src`; columns count characters.
pub(super) fn line_col(src: &str, offset: usize) -> (usize, usize) {
    let mut off = offset.min(src.len());
    while !src.is_char_boundary(off) {
        off -= 1;
    }
    let before = &src[..off];
    let line = before.matches('\n').count() + 1;
    let col = before
        .rfind('\n')
        .map_or(before.chars().count(), |p| before[p + 1..].chars().count())
        + 1;
    (line, col)
}

pub(super) type Val<'i> = Spanned<DeValue<'i>>;

/// Reads typed values out of the spanned TOML tree, producing positioned errors.
pub(super) struct Reader<'s> {
    /// The TOML text.
    pub(super) src: &'s str,
    /// Where it came from, for error messages.
    pub(super) origin: &'s str,
}

impl<'s> Reader<'s> {
    pub(super) fn err(&self, offset: usize, field: &str, message: impl Into<String>) -> SpecError {
        let (line, column) = line_col(self.src, offset);
        SpecError::Field {
            origin: self.origin.to_string(),
            line,
            column,
            field: field.to_string(),
            message: message.into(),
        }
    }

    pub(super) fn check_keys(
        &self,
        table: &DeTable<'_>,
        allowed: &[&str],
        prefix: &str,
    ) -> Result<(), SpecError> {
        for (k, _) in table.iter() {
            let key: &str = k.get_ref();
            if !allowed.contains(&key) {
                let field = if prefix.is_empty() {
                    key.to_string()
                } else {
                    format!("{prefix}.{key}")
                };
                let place = if prefix.is_empty() {
                    "at the top level".to_string()
                } else {
                    format!("in [{prefix}]")
                };
                return Err(self.err(
                    k.span().start,
                    &field,
                    format!(
                        "unknown key `{key}` {place} (known keys: {})",
                        allowed.join(", ")
                    ),
                ));
            }
        }
        Ok(())
    }

    pub(super) fn get<'t, 'i>(table: &'t DeTable<'i>, key: &str) -> Option<&'t Val<'i>> {
        table.get(key)
    }

    pub(super) fn require<'t, 'i>(
        &self,
        table: &'t DeTable<'i>,
        span: &Range<usize>,
        key: &str,
    ) -> Result<&'t Val<'i>, SpecError> {
        Self::get(table, key)
            .ok_or_else(|| self.err(span.start, key, "missing (this field is required)"))
    }

    pub(super) fn number(&self, v: &Val<'_>, field: &str) -> Result<f64, SpecError> {
        let x = match v.get_ref() {
            DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
                .map(|x| x as f64)
                .map_err(|_| {
                    self.err(v.span().start, field, format!("integer {i} out of range"))
                })?,
            DeValue::Float(fl) => {
                let s = fl.as_str();
                s.parse::<f64>()
                    .map_err(|_| self.err(v.span().start, field, format!("bad float '{s}'")))?
            }
            other => {
                return Err(self.err(
                    v.span().start,
                    field,
                    format!("expected a number, found {}", other.type_str()),
                ))
            }
        };
        if !x.is_finite() {
            return Err(self.err(
                v.span().start,
                field,
                format!("expected a finite number, found {x}"),
            ));
        }
        Ok(x)
    }

    pub(super) fn uint(&self, v: &Val<'_>, field: &str) -> Result<u64, SpecError> {
        match v.get_ref() {
            DeValue::Integer(i) => u64::from_str_radix(i.as_str(), i.radix()).map_err(|_| {
                self.err(
                    v.span().start,
                    field,
                    format!("expected a non-negative integer, found {i}"),
                )
            }),
            other => Err(self.err(
                v.span().start,
                field,
                format!(
                    "expected a non-negative integer, found {}",
                    other.type_str()
                ),
            )),
        }
    }

    pub(super) fn positive_usize(&self, v: &Val<'_>, field: &str) -> Result<usize, SpecError> {
        let x = self.uint(v, field)?;
        if x == 0 {
            return Err(self.err(v.span().start, field, "must be at least 1"));
        }
        usize::try_from(x).map_err(|_| self.err(v.span().start, field, "too large"))
    }

    pub(super) fn boolean(&self, v: &Val<'_>, field: &str) -> Result<bool, SpecError> {
        v.get_ref().as_bool().ok_or_else(|| {
            self.err(
                v.span().start,
                field,
                format!("expected true or false, found {}", v.get_ref().type_str()),
            )
        })
    }

    pub(super) fn string<'a>(&self, v: &'a Val<'_>, field: &str) -> Result<&'a str, SpecError> {
        v.get_ref().as_str().ok_or_else(|| {
            self.err(
                v.span().start,
                field,
                format!("expected a string, found {}", v.get_ref().type_str()),
            )
        })
    }

    /// One of the spellings in `options`, mapped to its value; anything else
    /// is an error listing the spellings (`expected "a" or "b", found "c"`).
    pub(super) fn choice<T: Copy>(
        &self,
        v: &Val<'_>,
        field: &str,
        options: &[(&str, T)],
    ) -> Result<T, SpecError> {
        let got = self.string(v, field)?;
        if let Some((_, value)) = options.iter().find(|(name, _)| *name == got) {
            return Ok(*value);
        }
        let quoted: Vec<String> = options.iter().map(|(n, _)| format!("\"{n}\"")).collect();
        let listed = match quoted.split_last() {
            Some((last, [])) => last.clone(),
            Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
            None => String::new(),
        };
        Err(self.err(
            v.span().start,
            field,
            format!("expected {listed}, found \"{got}\""),
        ))
    }

    pub(super) fn array<'t, 'i>(
        &self,
        v: &'t Val<'i>,
        field: &str,
    ) -> Result<&'t [Val<'i>], SpecError> {
        match v.get_ref() {
            DeValue::Array(a) => Ok(a),
            other => Err(self.err(
                v.span().start,
                field,
                format!("expected an array, found {}", other.type_str()),
            )),
        }
    }

    /// An array of exactly `len` entries (`what` says why, e.g. "one per state").
    pub(super) fn array_len<'t, 'i>(
        &self,
        v: &'t Val<'i>,
        field: &str,
        len: usize,
        what: &str,
    ) -> Result<&'t [Val<'i>], SpecError> {
        let a = self.array(v, field)?;
        if a.len() != len {
            let s = if len == 1 { "entry" } else { "entries" };
            return Err(self.err(
                v.span().start,
                field,
                format!("expected {len} {s} ({what}), found {}", a.len()),
            ));
        }
        Ok(a)
    }

    pub(super) fn widths(&self, v: &Val<'_>, field: &str) -> Result<Vec<usize>, SpecError> {
        self.array(v, field)?
            .iter()
            .enumerate()
            .map(|(i, e)| self.positive_usize(e, &format!("{field}[{i}]")))
            .collect()
    }

    pub(super) fn names(
        &self,
        v: &Val<'_>,
        field: &str,
        reserved: &[String],
    ) -> Result<Vec<String>, SpecError> {
        let a = self.array(v, field)?;
        if a.is_empty() {
            return Err(self.err(v.span().start, field, "expected at least one name"));
        }
        let mut out: Vec<String> = Vec::new();
        for (i, e) in a.iter().enumerate() {
            let f = format!("{field}[{i}]");
            let s = self.string(e, &f)?;
            self.identifier(s, e.span().start, &f)?;
            if out.iter().any(|o| o == s) || reserved.iter().any(|o| o == s) {
                return Err(self.err(e.span().start, &f, format!("name '{s}' is used twice")));
            }
            out.push(s.to_string());
        }
        Ok(out)
    }

    pub(super) fn identifier(&self, s: &str, offset: usize, field: &str) -> Result<(), SpecError> {
        // the rule lives in symbolic, shared with the model file loaders
        symbolic::names::check_identifier(s).map_err(|e| self.err(offset, field, e.to_string()))
    }

    /// Byte offset in the source where the decoded body of the string value
    /// `v` starts, if the body appears verbatim (no escapes).
    pub(super) fn string_body_start(&self, v: &Val<'_>, decoded: &str) -> Option<usize> {
        let span = v.span();
        let raw = self.src.get(span.clone())?;
        let open = if raw.starts_with("\"\"\"") || raw.starts_with("'''") {
            3
        } else if raw.starts_with('"') || raw.starts_with('\'') {
            1
        } else {
            return None;
        };
        let mut start = open;
        if open == 3 {
            if raw[start..].starts_with("\r\n") {
                start += 2;
            } else if raw[start..].starts_with('\n') {
                start += 1;
            }
        }
        let body = raw.get(start..raw.len().checked_sub(open)?)?;
        (body == decoded).then_some(span.start + start)
    }

    /// Byte offset where the text of an expression entry starts (inside the
    /// quotes when the string has no escapes), for messages about the whole
    /// expression.
    pub(super) fn expression_start(&self, v: &Val<'_>) -> usize {
        match v.get_ref().as_str() {
            Some(text) => self.string_body_start(v, text).unwrap_or(v.span().start),
            None => v.span().start,
        }
    }

    /// A constant entry: a number, or an expression of the spec's `[params]`
    /// (e.g. `"a * sqrt(2 * grav * h0) - 1e-5"`), evaluated once in f64, so
    /// that bounds about an operating point need not be worked out by hand.
    /// A name that is not a parameter (a state, an input) is an error naming it.
    pub(super) fn constant(
        &self,
        v: &Val<'_>,
        field: &str,
        params: &BTreeMap<String, f64>,
    ) -> Result<f64, SpecError> {
        if matches!(v.get_ref(), DeValue::Integer(_) | DeValue::Float(_)) {
            return self.number(v, field);
        }
        let mut g = Graph::new();
        let id = self.expression(v, field, &mut g, |g, name| {
            Ok(params.get(name).map(|x| g.constant(*x)))
        })?;
        let x = g.eval(&[id], &[])[0];
        if !x.is_finite() {
            return Err(self.err(
                v.span().start,
                field,
                format!("evaluates to {x}, not a finite number"),
            ));
        }
        Ok(x)
    }

    /// An array of `len` [`Reader::constant`] entries (`field[i]` in errors).
    pub(super) fn constants(
        &self,
        v: &Val<'_>,
        field: &str,
        len: usize,
        what: &str,
        params: &BTreeMap<String, f64>,
    ) -> Result<Vec<f64>, SpecError> {
        self.array_len(v, field, len, what)?
            .iter()
            .enumerate()
            .map(|(i, e)| self.constant(e, &format!("{field}[{i}]"), params))
            .collect()
    }

    /// Parse an expression entry (a string or a number) into `graph`.
    pub(super) fn expression<F>(
        &self,
        v: &Val<'_>,
        field: &str,
        graph: &mut Graph,
        mut resolve: F,
    ) -> Result<Id, SpecError>
    where
        F: FnMut(&mut Graph, &str) -> Result<Option<Id>, String>,
    {
        if matches!(v.get_ref(), DeValue::Integer(_) | DeValue::Float(_)) {
            let x = self.number(v, field)?;
            return Ok(graph.constant(x));
        }
        let text = self.string(v, field).map_err(|_| {
            self.err(
                v.span().start,
                field,
                format!(
                    "expected an expression string or a number, found {}",
                    v.get_ref().type_str()
                ),
            )
        })?;
        let mut special: Option<String> = None;
        let result = symbolic::parse::parse_expr(graph, text, |g, name| match resolve(g, name) {
            Ok(id) => id,
            Err(msg) => {
                special.get_or_insert(msg);
                None
            }
        });
        result.map_err(|e| {
            let message = match (&special, e.message.starts_with("unknown symbol")) {
                (Some(s), true) => s.clone(),
                _ => e.message.clone(),
            };
            match self.string_body_start(v, text) {
                Some(start) => {
                    // byte offset of (line, column) inside the expression text
                    let mut off = 0;
                    for (i, l) in text.split('\n').enumerate() {
                        if i + 1 == e.line {
                            off += l
                                .char_indices()
                                .nth(e.column - 1)
                                .map_or(l.len(), |(b, _)| b);
                            break;
                        }
                        off += l.len() + 1;
                    }
                    self.err(start + off, field, message)
                }
                None => self.err(
                    v.span().start,
                    field,
                    format!(
                        "{message} (at line {}, column {} of the expression)",
                        e.line, e.column
                    ),
                ),
            }
        })
    }
}

/// The table at `v`, or an error naming `field`.
pub(super) fn sub_table<'t, 'i>(
    rd: &Reader<'_>,
    v: &'t Val<'i>,
    field: &str,
) -> Result<&'t DeTable<'i>, SpecError> {
    match v.get_ref() {
        DeValue::Table(t) => Ok(t),
        other => Err(rd.err(
            v.span().start,
            field,
            format!("expected a table, found {}", other.type_str()),
        )),
    }
}
