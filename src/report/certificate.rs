//! The certificate's section of the run report: a `certificate.json`'s
//! fields as Markdown lines.

use std::fmt::Write as _;
use std::path::Path;

use anyhow::Context as _;
use emit::escape::{md_code, md_text};

/// The title of the closed-loop certificate's section (report.md, the crate's README).
pub const HEADLINE_TITLE: &str = "Closed-loop certificate on the true plant (the headline)";

/// The title of the lifted-model certificate's section beside it.
pub const LIFTED_TITLE: &str = "Lifted-model certificate (the paper's claim, a step)";

/// The certificate summary of a controller crate's README: the closed-loop
/// certificate first (the headline) when there is one, then the lifted-model
/// one ([`certificate_markdown_of`] of `head`).
pub fn crate_certificate_summary(
    path: &Path,
    head: &serde_json::Value,
    closed: Option<&verify::closed_loop::ClosedLoopCertificate>,
) -> anyhow::Result<String> {
    let lifted = certificate_markdown_of(path, head)?;
    Ok(match closed {
        Some(cl) => format!(
            "### {HEADLINE_TITLE}\n\n{}\n### {LIFTED_TITLE}\n\n{lifted}",
            closed_loop_markdown(cl)
        ),
        None => lifted,
    })
}

/// [`crate_certificate_summary`] of a certificate file (`koopcert emit
/// --certificate`): any JSON object is summarised field by field; a
/// `closed_loop` section must be a closed-loop certificate.
pub fn crate_certificate_summary_of_file(path: &Path) -> anyhow::Result<String> {
    let v = read_json(path)?;
    let closed = match v.get("closed_loop") {
        None | Some(serde_json::Value::Null) => None,
        Some(cl) => Some(
            serde_json::from_value::<verify::closed_loop::ClosedLoopCertificate>(cl.clone())
                .with_context(|| {
                    format!(
                        "{}: field closed_loop is not a closed-loop certificate",
                        path.display()
                    )
                })?,
        ),
    };
    crate_certificate_summary(path, &v, closed.as_ref())
}

/// A file's JSON (the report shows certificates field by field).
pub(super) fn read_json(path: &Path) -> anyhow::Result<serde_json::Value> {
    let text = koopcert_io::read_to_string(path)?;
    serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))
}

/// The certificate's JSON without its leaf lists (no `leaves` key at the top
/// or in `closed_loop`): the fields a summary prints
/// ([`certificate_markdown_of`] never shows an array of objects), built from
/// [`verify::certificate::Certificate::without_leaves`] so that no JSON tree
/// of every leaf is made.
pub fn certificate_head(
    cert: &verify::certificate::Certificate,
) -> serde_json::Result<serde_json::Value> {
    let mut v = serde_json::to_value(cert.without_leaves())?;
    if let Some(obj) = v.as_object_mut() {
        obj.remove("leaves");
        if let Some(cl) = obj
            .get_mut("closed_loop")
            .and_then(serde_json::Value::as_object_mut)
        {
            cl.remove("leaves");
        }
    }
    Ok(v)
}

/// The certificate a run's report describes.
#[derive(Clone, Copy, Debug)]
pub struct ReportCertificate<'a> {
    /// Its file.
    pub path: &'a Path,
    /// Its JSON, or [`certificate_head`] of it: the fields the report prints.
    pub head: &'a serde_json::Value,
    /// Its closed-loop section, leaves included (the diagnosis reads the
    /// leaf that sets the level); `None` when it has none.
    pub closed_loop: Option<&'a verify::closed_loop::ClosedLoopCertificate>,
}

/// The closed-loop certificate (the headline when f and g are known) as
/// Markdown lines: verdict, law, level, ball, region, what limits it, the
/// search's size and the claim.
pub fn closed_loop_markdown(cl: &verify::closed_loop::ClosedLoopCertificate) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "- verdict: **{}**", md_text(cl.verdict.name()));
    if !cl.reason.is_empty() {
        let _ = writeln!(s, "- reason: {}", md_text(&cl.reason));
    }
    let scale = cl
        .law_scale
        .map(|k| format!(", applied to (σa, σb) with σ = {k}"))
        .unwrap_or_default();
    let _ = writeln!(
        s,
        "- controller: {}{}, ‖u‖₂ < ū = {}",
        md_code(cl.law.name()),
        md_text(&scale),
        cl.u_bar
    );
    if let Some(c) = cl.c {
        let _ = writeln!(
            s,
            "- level: Ω_c = {{x ∈ X : W(x) ≤ c}} with c = {c:.6e} (limited by {})",
            md_text(&cl.limited_by)
        );
        let _ = writeln!(
            s,
            "- region of attraction: {:.2} % of X certified (a lower bound), {:.2} % sampled ({} uniform points)",
            cl.certified_roa_percent, cl.sampled_roa_percent, cl.samples
        );
    }
    let ball = match &cl.ball_fit {
        Some(f) => format!("r = {} (fitted to W; the spec's r = {})", cl.r, f.spec_r),
        None => format!("r = {} (the spec's)", cl.r),
    };
    let _ = writeln!(
        s,
        "- ball B_r: {}, W ≤ c_r = {:.6e} on it",
        md_text(&ball),
        cl.c_r
    );
    let _ = writeln!(
        s,
        "- search: {} boxes, {} leaves, {} re-checked counterexamples",
        cl.boxes,
        cl.leaves.len(),
        cl.counterexamples.len()
    );
    let _ = writeln!(s, "- claim: {}", md_text(&cl.claim));
    s
}

/// A certificate's summary as Markdown lines, from its JSON (`path` is
/// where it was written, named in the summary): the verdict first, then
/// every other top-level scalar field (the format belongs to the verifier;
/// unknown fields are shown as they are).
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

    /// The head is the certificate's JSON less exactly its two leaf lists,
    /// and the summary printed from it is the one printed from the whole
    /// certificate.
    #[test]
    fn certificate_head_is_the_json_without_the_leaves() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("verify/benches/fixtures/pendulum/certificate.json");
        let mut cert: verify::certificate::Certificate =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        assert!(!cert.leaves.is_empty());
        let leaf = verify::closed_loop::ClLeaf {
            lo: vec![0.0, 0.0],
            hi: vec![0.5, 0.5],
            w_lo: 0.1,
            w_hi: 0.2,
            face_lo: None,
            status: verify::closed_loop::ClLeafStatus::Sublevel,
            w_form: Vec::new(),
        };
        cert.closed_loop = Some(verify::closed_loop::ClosedLoopCertificate {
            verdict: verify::VerdictKind::Proved,
            reason: String::new(),
            claim: "a claim".into(),
            law: symbolic::plant::ControlLaw::PlantLinSontag,
            law_scale: None,
            c: Some(1.0),
            c_r: 0.01,
            r: 0.1,
            ball_fit: None,
            u_bar: 2.0,
            limited_by: "the boundary of X".into(),
            certified_roa_percent: 50.0,
            sampled_roa_percent: 51.0,
            samples: 10,
            wdot_upper_max: Some(-1e-3),
            boxes: 3,
            counterexamples: Vec::new(),
            leaves: vec![leaf.clone(), leaf],
        });
        let full = serde_json::to_value(&cert).unwrap();
        let head = certificate_head(&cert).unwrap();
        let mut want = full.clone();
        let obj = want.as_object_mut().unwrap();
        assert!(obj.remove("leaves").is_some());
        let cl = obj["closed_loop"].as_object_mut().unwrap();
        assert_eq!(cl.remove("leaves").unwrap().as_array().unwrap().len(), 2);
        assert_eq!(head, want);
        assert_eq!(
            certificate_markdown_of(&path, &head).unwrap(),
            certificate_markdown_of(&path, &full).unwrap()
        );
    }

    #[test]
    fn certificate_markdown_escapes_every_field() {
        let tmp = tempfile::tempdir().unwrap();
        let cert = tmp.path().join("certificate.json");
        std::fs::write(
            &cert,
            r#"{"verdict": "x\n# pwned", "a\n- b": "`c`|d", "e": {"f\n": "[g](h)"}}"#,
        )
        .unwrap();
        let md = crate_certificate_summary_of_file(&cert).unwrap();
        assert_eq!(md.lines().count(), 3, "{md}");
        assert!(md.lines().all(|l| l.starts_with("- ")), "{md}");
        assert!(!md.contains("[g](h)") && !md.contains("`c`"), "{md}");
    }

    /// A crate's summary leads with the closed-loop certificate when the
    /// file has one; a `closed_loop` field that is not one is refused by name.
    #[test]
    fn crate_summary_puts_the_closed_loop_certificate_first() {
        let fixture = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("verify/benches/fixtures/pendulum/certificate.json");
        let mut v = read_json(&fixture).unwrap();
        let tmp = tempfile::tempdir().unwrap();
        let path = tmp.path().join("certificate.json");
        let cl = verify::closed_loop::ClosedLoopCertificate {
            verdict: verify::VerdictKind::Unknown,
            reason: "no level above c_r".into(),
            claim: "a claim".into(),
            law: symbolic::plant::ControlLaw::PlantLinSontag,
            law_scale: None,
            c: None,
            c_r: 0.01,
            r: 0.1,
            ball_fit: None,
            u_bar: 2.0,
            limited_by: "a box not proved decreasing".into(),
            certified_roa_percent: 0.0,
            sampled_roa_percent: 0.0,
            samples: 10,
            wdot_upper_max: None,
            boxes: 3,
            counterexamples: Vec::new(),
            leaves: Vec::new(),
        };
        v["closed_loop"] = serde_json::to_value(&cl).unwrap();
        std::fs::write(&path, serde_json::to_string(&v).unwrap()).unwrap();
        let md = crate_certificate_summary_of_file(&path).unwrap();
        let head = md
            .find("### Closed-loop certificate on the true plant (the headline)")
            .expect(&md);
        let lifted = md.find("### Lifted-model certificate").expect(&md);
        assert!(head < lifted, "{md}");
        assert!(md[head..lifted].contains("- verdict: **unknown**"), "{md}");
        assert!(
            md[head..lifted].contains("- reason: no level above c\\_r"),
            "{md}"
        );
        assert!(md[lifted..].contains("- verdict: **"), "{md}");
        // without the field: the lifted-model summary alone
        v.as_object_mut().unwrap().remove("closed_loop");
        std::fs::write(&path, serde_json::to_string(&v).unwrap()).unwrap();
        let md = crate_certificate_summary_of_file(&path).unwrap();
        assert!(
            !md.contains("Closed-loop certificate") && md.starts_with("- verdict: "),
            "{md}"
        );
        // a closed_loop field that is not a closed-loop certificate
        v["closed_loop"] = serde_json::json!({"verdict": "proved"});
        std::fs::write(&path, serde_json::to_string(&v).unwrap()).unwrap();
        let e = format!(
            "{:#}",
            crate_certificate_summary_of_file(&path).unwrap_err()
        );
        assert!(e.contains("certificate.json: field closed_loop"), "{e}");
    }
}
