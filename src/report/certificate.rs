//! The certificate's section of the run report: a `certificate.json`'s
//! fields as Markdown lines.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;
use emit::escape::{md_code, md_text};

/// A certificate's summary as Markdown lines: the verdict first, then every
/// other top-level scalar field of `certificate.json` (the format belongs
/// to the verifier; unknown fields are shown as they are).
pub fn certificate_markdown(path: &Path) -> anyhow::Result<String> {
    certificate_markdown_of(path, &read_json(path)?)
}

/// A file's JSON (the report shows certificates field by field).
pub(super) fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    let text = koopcert_io::read_to_string(path)?;
    serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))
}

/// [`certificate_markdown`] of a certificate already in memory as JSON
/// (`path` is where it was written, named in the summary).
pub fn certificate_markdown_of(path: &Path, v: &serde_json::Value) -> anyhow::Result<String> {
    let obj = v
        .as_object()
        .with_context(|| format!("{}: expected a JSON object", path.display()))?;
    let mut s = String::new();
    let verdict = obj
        .get("verdict")
        .and_then(|v| v.as_str())
        .unwrap_or("(no verdict field)");
    // every string here comes from the certificate file: escaped on the way in
    let _ = writeln!(
        s,
        "- verdict: **{}** (from {})",
        md_text(verdict),
        md_code(&path.display().to_string())
    );
    for (k, val) in obj {
        if k == "verdict" {
            continue;
        }
        let shown = match val {
            serde_json::Value::String(x) => Some(x.clone()),
            serde_json::Value::Number(x) => Some(x.to_string()),
            serde_json::Value::Bool(x) => Some(x.to_string()),
            serde_json::Value::Object(o)
                if o.len() <= 8 && o.values().all(|v| !v.is_object() && !v.is_array()) =>
            {
                Some(
                    o.iter()
                        .map(|(a, b)| format!("{a} = {b}"))
                        .collect::<Vec<_>>()
                        .join(", "),
                )
            }
            serde_json::Value::Array(a) if a.len() <= 8 && a.iter().all(|v| v.is_number()) => {
                Some(serde_json::to_string(a).unwrap_or_default())
            }
            _ => None,
        };
        if let Some(x) = shown {
            let _ = writeln!(s, "- {}: {}", md_text(k), md_text(&x));
        }
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn certificate_markdown_escapes_every_field() {
        let tmp = tempfile::tempdir().unwrap();
        let cert = tmp.path().join("certificate.json");
        std::fs::write(
            &cert,
            r#"{"verdict": "x\n# pwned", "a\n- b": "`c`|d", "e": {"f\n": "[g](h)"}}"#,
        )
        .unwrap();
        let md = certificate_markdown(&cert).unwrap();
        assert_eq!(md.lines().count(), 3, "{md}");
        assert!(md.lines().all(|l| l.starts_with("- ")), "{md}");
        assert!(!md.contains("[g](h)") && !md.contains("`c`"), "{md}");
    }
}
