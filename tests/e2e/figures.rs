//! End-to-end test of `granflux figures` on the real binary: a tiny MD +
//! DSMC sweep with two N (so that every group has an extrapolation) run
//! with `granflux run`, then every figure drawn as PNG and SVG and checked
//! for being a real image with labelled axes; a second sweep without DSMC
//! or a second N skips the figures it cannot draw; bad input exits 2
//! naming the path.

use crate::common;

use std::path::Path;

use common::run;

/// Seconds on 2 cores: 8 jobs of a few hundred disks over 20 t*.
const SWEEP: &str = r#"
name = "figures-e2e"
tau = 20.0
sample_interval = 0.04
seeds = 2
seed = 5
relax = 10.0

[[scan]]
engine = "md"
alpha = [0.8]
n = [200, 300]

[[scan]]
engine = "dsmc"
alpha = [0.8]
n = [200, 300]
f = [5.0]
fictive_per_cell = [25.0]
dt = [0.02]
collisions = ["paper"]
"#;

/// The MD point at N = 200 again: its jobs are reused, nothing runs.
const MD_ONLY: &str = r#"
name = "md-only"
tau = 20.0
sample_interval = 0.04
seeds = 2
seed = 5
relax = 10.0

[[scan]]
engine = "md"
alpha = [0.8]
n = [200]
"#;

const STEMS: [&str; 6] = [
    "fig1_temperature",
    "fig2_correlation",
    "fig3_correlation_sizes",
    "fig4_nu_tilde",
    "fig5_nu_tilde_prime",
    "fig6_c_inf",
];

fn run_sweep(dir: &Path, data: &Path, name: &str, toml: &str) {
    let sweep = dir.join(format!("{name}.toml"));
    std::fs::write(&sweep, toml).unwrap();
    let out = run(&["run", sweep.to_str().unwrap(), "--data", data.to_str().unwrap(), "--workers", "2"]);
    assert!(out.status.success(), "granflux run {name}: {}", String::from_utf8_lossy(&out.stderr));
}

/// Checks that `text` is one `<svg>` element whose tags nest properly.
fn assert_well_formed_svg(path: &Path, text: &str) {
    let body = text
        .trim_start()
        .strip_prefix("<?xml")
        .map_or(text.trim_start(), |rest| &rest[rest.find("?>").expect("xml declaration ends") + 2..]);
    assert!(body.trim_start().starts_with("<svg"), "{} does not start with <svg", path.display());
    let mut open: Vec<String> = Vec::new();
    let mut rest = body;
    while let Some(start) = rest.find('<') {
        let end = rest[start..].find('>').unwrap_or_else(|| panic!("{}: unclosed tag", path.display())) + start;
        let tag = &rest[start + 1..end];
        if let Some(name) = tag.strip_prefix('/') {
            assert_eq!(open.pop().as_deref(), Some(name.trim()), "{}: mismatched </{name}>", path.display());
        } else if !tag.ends_with('/') && !tag.starts_with('!') && !tag.starts_with('?') {
            open.push(tag.split_whitespace().next().unwrap_or_default().to_string());
        }
        rest = &rest[end + 1..];
    }
    assert!(open.is_empty(), "{}: unclosed elements {open:?}", path.display());
}

/// The XML entities the SVG writer uses, decoded.
fn unescape(text: &str) -> String {
    text.replace("&apos;", "'").replace("&quot;", "\"").replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&")
}

/// The SVG's text as a reader sees it: the contents of its `<text>`
/// elements, decoded and joined. A subscript is an element of its own
/// (smaller, lowered), so "T_g" reads "Tg" here.
fn svg_text(svg: &str) -> String {
    let mut out = String::new();
    for part in svg.split("<text").skip(1) {
        let body = &part[part.find('>').map_or(0, |i| i + 1)..];
        let body = &body[..body.find("</text>").unwrap_or(body.len())];
        // Spaces at a run's ends are no-break spaces (SVG would drop them).
        let body = body.trim_matches(|c: char| c == '\n' || c == '\r' || c == ' ' || c == '\t');
        out.push_str(&unescape(body).replace('\u{a0}', " "));
    }
    out
}

#[test]
fn figures_are_drawn_from_a_stored_sweep() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data");
    run_sweep(dir.path(), &data, "main", SWEEP);

    let out_dir = dir.path().join("figs");
    let out = run(&["figures", data.to_str().unwrap(), "--out", out_dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let listed: Vec<&str> = std::str::from_utf8(&out.stdout).unwrap().lines().collect();
    assert_eq!(listed.len(), 12, "every figure as PNG and SVG: {listed:?}\n{stderr}");
    assert!(stderr.lines().last().unwrap_or_default().contains("6 of 7 drawn"), "{stderr}");
    // A shell-1 sweep has no k-spectrum: skipped with a line saying why.
    assert!(stderr.contains("k_spectrum: skipped, no analysed shell above 1"), "{stderr}");
    // Axis labels with units, per figure (SVG keeps the text).
    // Subscripts read inline here (T_g as "Tg", see svg_text); nu~ is ν̃.
    let labels: [&[&str]; 6] = [
        &["τ [t*]", "Tg / T0", "MD", "DSMC"],
        &["τ [t*]", "C⊥(τ) / C⊥(0)", "MD", "DSMC", "fit window: 0.8 ≥ C⊥(τ)/C⊥(0) ≥ 0.2", "exponential fitted"],
        &["τ [t*]", "C⊥(τ) / C⊥(0)", "N = 200", "N = 300"],
        &["10³/N", "ν̃ (dimensionless)", "Sonine"],
        &["10³/N", "ν̃′ (dimensionless)"],
        &[
            "α (restitution coefficient)",
            "c∞ (dimensionless)",
            "c = 1",
            "theory: coloured noise",
            "white-noise",
            "c by the weighted route",
        ],
    ];
    for (stem, want) in STEMS.iter().zip(labels) {
        let png = out_dir.join(format!("{stem}.png"));
        let svg = out_dir.join(format!("{stem}.svg"));
        for path in [&png, &svg] {
            assert!(listed.contains(&path.to_str().unwrap()), "{} not listed in {listed:?}", path.display());
        }
        let bytes = std::fs::read(&png).unwrap();
        assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{} is not a PNG", png.display());
        assert!(bytes.len() > 10_000, "{} is suspiciously small ({} bytes)", png.display(), bytes.len());
        let text = std::fs::read_to_string(&svg).unwrap();
        assert_well_formed_svg(&svg, &text);
        let text = svg_text(&text);
        for label in want {
            assert!(text.contains(label), "{} lacks the text {label:?}: {text}", svg.display());
        }
        assert!(!text.contains("Fig."), "{}: a figure number in the drawing: {text}", svg.display());
    }
    // No temporary file is left behind.
    let names: Vec<String> =
        std::fs::read_dir(&out_dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(names.len(), 12, "{names:?}");

    // One format only.
    let png_only = dir.path().join("png-only");
    let out = run(&["figures", data.to_str().unwrap(), "--out", png_only.to_str().unwrap(), "--format", "png"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let listed = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(listed.lines().count(), 6, "{listed}");
    assert!(listed.lines().all(|l| l.ends_with(".png")), "{listed}");

    // PDF, the text width: one page per figure, 504 pt wide.
    let pdf_dir = dir.path().join("pdf");
    let out = run(&[
        "figures",
        data.to_str().unwrap(),
        "--out",
        pdf_dir.to_str().unwrap(),
        "--format",
        "pdf",
        "--size",
        "double",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let listed = String::from_utf8_lossy(&out.stdout).into_owned();
    assert_eq!(listed.lines().count(), 6, "{listed}");
    for stem in STEMS {
        let path = pdf_dir.join(format!("{stem}.pdf"));
        let bytes = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(bytes.starts_with(b"%PDF-"), "{} is not a PDF", path.display());
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.contains("/Type /Pages") && text.contains("/Count 1"), "{}: not one page", path.display());
        assert!(text.contains("/MediaBox [0 0 504"), "{}: not 504 pt wide", path.display());
        assert!(text.trim_end().ends_with("%%EOF"), "{}: truncated", path.display());
    }

    // A sweep with MD at one N only: the figures needing DSMC or an
    // extrapolation are skipped with a note, the others are drawn.
    run_sweep(dir.path(), &data, "md-only", MD_ONLY);
    let partial = dir.path().join("partial");
    let out = run(&["figures", data.to_str().unwrap(), "--out", partial.to_str().unwrap(), "--sweep", "md-only"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    for skipped in ["fig3: skipped", "fig6: skipped"] {
        assert!(stderr.contains(skipped), "expected {skipped:?} in {stderr}");
    }
    for drawn in ["fig1_temperature.png", "fig2_correlation.svg", "fig4_nu_tilde.png"] {
        assert!(partial.join(drawn).is_file(), "{drawn} missing; {stderr}");
    }
    assert!(!partial.join("fig6_c_inf.png").exists());
    // By id, and `all` (the main sweep's points plus the reused ones once).
    for choice in ["1", "all"] {
        let o = dir.path().join(format!("by-{choice}"));
        let out = run(&["figures", data.to_str().unwrap(), "--out", o.to_str().unwrap(), "--sweep", choice]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success() && stderr.contains("6 of 7 drawn"), "--sweep {choice}: {stderr}");
    }
}

#[test]
fn bad_input_exits_2_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("figs");
    let out_arg = out_dir.to_str().unwrap();

    let missing = dir.path().join("no-such-dir");
    let out = run(&["figures", missing.to_str().unwrap(), "--out", out_arg]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(missing.to_str().unwrap()), "{stderr}");

    // A directory that is not a data directory is refused and left as it was.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    std::fs::write(empty.join("notes.txt"), "not granflux").unwrap();
    let out = run(&["figures", empty.to_str().unwrap(), "--out", out_arg]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains(empty.to_str().unwrap()) && stderr.contains("granflux.sqlite"), "{stderr}");
    assert_eq!(std::fs::read_dir(&empty).unwrap().count(), 1, "nothing is created in a foreign directory");
    assert!(!out_dir.exists(), "no output directory for refused input");

    let out = run(&["figures", empty.to_str().unwrap(), "--out", out_arg, "--format", "pdf"]);
    assert_eq!(out.status.code(), Some(2), "{}", String::from_utf8_lossy(&out.stderr));
}
