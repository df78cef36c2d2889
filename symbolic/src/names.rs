//! The name rules of koopcert, in one place: the spec parser
//! (`frontend::spec`) and the loaders of `model.json` and `certificate.json`
//! (through [`crate::model::Model::validate`] and `verify::certificate`) all
//! call these functions, so a name that a spec file may not hold cannot enter
//! through a data file either.
//!
//! * State, input and parameter names are identifiers: ASCII letters, digits
//!   and `_`, not starting with a digit, not a function name of the
//!   expression syntax ([`crate::parse::FUNCTIONS`]).
//! * The system name is a slug: ASCII letters, digits, `_` and `-`, starting
//!   with a letter or digit. It becomes the generated crate's name and goes
//!   into file headers, so it may hold nothing that any of those formats
//!   treats specially (quotes, newlines, brackets, backticks, `;`, NUL, …).
//!
//! Both are at most [`MAX_NAME_LEN`] bytes (crates.io's limit on package
//! names is 64 characters).

use crate::parse::FUNCTIONS;

/// The longest name accepted, in bytes.
pub const MAX_NAME_LEN: usize = 64;

/// Why a name is refused. Messages show the name escaped
/// ([`shown`]), so that a hostile name cannot garble the terminal either.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// The name is empty.
    #[error("must not be empty")]
    Empty,
    /// The name is longer than [`MAX_NAME_LEN`] bytes.
    #[error("{shown} is {len} bytes long; at most {MAX_NAME_LEN} are allowed")]
    TooLong {
        /// The name, escaped and shortened.
        shown: String,
        /// Its length in bytes.
        len: usize,
    },
    /// Not an identifier.
    #[error("{shown} is not a valid name (letters, digits and '_', not starting with a digit)")]
    NotIdentifier {
        /// The name, escaped and shortened.
        shown: String,
    },
    /// A function name of the expression syntax.
    #[error("{shown} is a function name and cannot be used as a name")]
    FunctionName {
        /// The name.
        shown: String,
    },
    /// Not a slug (system names).
    #[error(
        "{shown} is not a valid system name (ASCII letters, digits, '_' and '-', starting with a letter or digit)"
    )]
    NotSlug {
        /// The name, escaped and shortened.
        shown: String,
    },
    /// The name occurs twice among the states and inputs.
    #[error("name {shown} is used twice")]
    Duplicate {
        /// The name.
        shown: String,
    },
}

/// `s` quoted and escaped for an error message (control characters and
/// quotes escaped, cut after 40 characters).
pub fn shown(s: &str) -> String {
    const KEEP: usize = 40;
    let mut out: String = s.chars().take(KEEP).flat_map(char::escape_debug).collect();
    if s.chars().count() > KEEP {
        out.push('…');
    }
    format!("'{out}'")
}

fn check_len(s: &str) -> Result<(), NameError> {
    if s.is_empty() {
        return Err(NameError::Empty);
    }
    if s.len() > MAX_NAME_LEN {
        return Err(NameError::TooLong {
            shown: shown(s),
            len: s.len(),
        });
    }
    Ok(())
}

/// Check a state, input or parameter name.
pub fn check_identifier(s: &str) -> Result<(), NameError> {
    // the character test comes first, so that "" reports as not an
    // identifier, as the spec parser always did
    let mut chars = s.chars();
    let ok = chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_');
    if !ok {
        return Err(NameError::NotIdentifier { shown: shown(s) });
    }
    check_len(s)?;
    if FUNCTIONS.contains(&s) {
        return Err(NameError::FunctionName { shown: shown(s) });
    }
    Ok(())
}

/// Check a system name (a slug).
pub fn check_system_name(s: &str) -> Result<(), NameError> {
    check_len(s)?;
    let mut chars = s.chars();
    let ok = chars.next().is_some_and(|c| c.is_ascii_alphanumeric())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
    if !ok {
        return Err(NameError::NotSlug { shown: shown(s) });
    }
    Ok(())
}

/// Check the state and input names of a system: each an identifier, all
/// distinct. On failure returns the field (`states[1]`, `inputs[0]`) and
/// the reason.
pub fn check_state_input_names(
    states: &[String],
    inputs: &[String],
) -> Result<(), (String, NameError)> {
    let all = states
        .iter()
        .enumerate()
        .map(|(i, s)| (format!("states[{i}]"), s))
        .chain(
            inputs
                .iter()
                .enumerate()
                .map(|(i, s)| (format!("inputs[{i}]"), s)),
        );
    let mut seen: Vec<&str> = Vec::new();
    for (field, s) in all {
        check_identifier(s).map_err(|e| (field.clone(), e))?;
        if seen.contains(&s.as_str()) {
            return Err((field, NameError::Duplicate { shown: shown(s) }));
        }
        seen.push(s);
    }
    Ok(())
}
