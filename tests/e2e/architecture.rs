//! The crate boundaries of ARCHITECTURE.md ("What may depend on what"),
//! checked against the manifests, so the table cannot drift from the code.

use std::collections::BTreeSet;
use std::path::Path;
use std::process::Command;

/// The workspace crates each crate's `[dependencies]` may name, as
/// ARCHITECTURE.md's table states them. Dev- and build-dependencies are not
/// boundaries (tests may use anything).
const ALLOWED: &[(&str, &str, &[&str])] = &[
    ("engine", "granflux-engine", &[]),
    ("analysis", "granflux-analysis", &[]),
    ("spec", "granflux-spec", &["granflux-engine", "granflux-analysis"]),
    ("format", "granflux-format", &["granflux-engine", "granflux-spec"]),
    ("proto", "granflux-proto", &["granflux-engine", "granflux-spec"]),
    (
        "coordinator",
        "granflux-coordinator",
        &["granflux-engine", "granflux-analysis", "granflux-spec", "granflux-format", "granflux-proto"],
    ),
    ("worker", "granflux-worker", &["granflux-engine", "granflux-spec", "granflux-proto"]),
    ("testkit", "granflux-testkit", &[]),
    ("figures", "granflux-figures", &["granflux-analysis"]),
    ("dashboard", "granflux-dashboard", &["granflux-analysis", "granflux-proto"]),
    ("alloc", "granflux-alloc", &[]),
];

/// The `granflux-*` names in the `[dependencies]` table of a manifest.
fn workspace_dependencies(manifest: &str) -> BTreeSet<String> {
    let mut out = BTreeSet::new();
    let mut in_deps = false;
    for line in manifest.lines() {
        let line = line.trim();
        if line.starts_with('[') {
            in_deps = line == "[dependencies]";
            continue;
        }
        if in_deps && line.starts_with("granflux-") {
            let name: String = line.chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '-').collect();
            out.insert(name);
        }
    }
    out
}

#[test]
fn every_crate_depends_only_on_what_architecture_md_allows() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let members = std::fs::read_to_string(root.join("Cargo.toml")).unwrap();
    for (dir, name, allowed) in ALLOWED {
        let manifest = std::fs::read_to_string(root.join(dir).join("Cargo.toml")).unwrap();
        assert!(manifest.contains(&format!("name = \"{name}\"")), "{dir}/Cargo.toml is not {name}");
        assert!(members.contains(&format!("\"{dir}\"")), "{dir} is not a workspace member");
        let found = workspace_dependencies(&manifest);
        let allowed: BTreeSet<String> = allowed.iter().map(|s| s.to_string()).collect();
        let extra: Vec<_> = found.difference(&allowed).collect();
        assert!(extra.is_empty(), "{name} depends on {extra:?}, which ARCHITECTURE.md does not allow");
    }
    // Every workspace member is in the table.
    let listed: BTreeSet<&str> = ALLOWED.iter().map(|(d, _, _)| *d).collect();
    let start = members.find("members = [").unwrap();
    let end = start + members[start..].find(']').unwrap();
    for m in members[start..end].split('"').skip(1).step_by(2) {
        assert!(listed.contains(m), "workspace member {m} is not in the architecture table");
    }
}

/// The worker runs on compute nodes: it must not link the coordinator's
/// database or the Parquet stack (ARCHITECTURE.md, `worker/`).
#[test]
fn the_worker_links_no_database_and_no_parquet() {
    let out = Command::new(env!("CARGO"))
        .args(["tree", "-p", "granflux-worker", "-e", "normal", "--prefix", "none", "--offline"])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cargo tree runs");
    assert!(out.status.success(), "cargo tree failed: {}", String::from_utf8_lossy(&out.stderr));
    let tree = String::from_utf8(out.stdout).unwrap();
    assert!(tree.contains("granflux-engine"), "cargo tree output looks wrong:\n{tree}");
    for banned in ["granflux-coordinator", "sqlx", "arrow", "parquet", "granflux-format"] {
        assert!(
            !tree.lines().any(|l| l.split_whitespace().next().is_some_and(|c| c.starts_with(banned))),
            "granflux-worker links {banned}"
        );
    }
}

/// Every repository path a document or a comment names exists, so a clone
/// can follow its own references (paths of the crates' and docs' folders
/// ending in a file extension; resolved from the root or from the citing
/// file's folder).
#[test]
fn every_path_the_code_and_docs_cite_exists() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new("git").args(["ls-files"]).current_dir(root).output().expect("git runs");
    assert!(out.status.success(), "git ls-files failed");
    let files = String::from_utf8(out.stdout).unwrap();
    let roots = [
        "engine/",
        "analysis/",
        "coordinator/",
        "worker/",
        "proto/",
        "format/",
        "spec/",
        "src/",
        "tests/",
        "docs/",
        "examples/",
        "deploy/",
        "testkit/",
        "assets/",
        "figures/",
        "dashboard/",
        "alloc/",
    ];
    let exts = [".rs", ".md", ".toml", ".py", ".sh", ".sbatch", ".yaml", ".proto", ".sql", ".ttf", ".txt"];
    let mut missing = Vec::new();
    for file in files.lines().filter(|f| exts.iter().any(|e| f.ends_with(e))) {
        let Ok(text) = std::fs::read_to_string(root.join(file)) else { continue };
        let bytes = text.as_bytes();
        for r in roots {
            let mut from = 0;
            while let Some(i) = text[from..].find(r).map(|i| i + from) {
                from = i + r.len();
                // A path starts here only if not inside a longer word or path.
                if i > 0 && (bytes[i - 1].is_ascii_alphanumeric() || b"_./-".contains(&bytes[i - 1])) {
                    continue;
                }
                let end = text[i..]
                    .find(|c: char| !(c.is_ascii_alphanumeric() || "_./-".contains(c)))
                    .map_or(text.len(), |e| i + e);
                let path = text[i..end].trim_end_matches('.');
                if !exts.iter().any(|e| path.ends_with(e)) || path.contains("..") {
                    continue;
                }
                let beside = Path::new(file).parent().unwrap_or(Path::new("")).join(path);
                if !root.join(path).exists() && !root.join(&beside).exists() {
                    missing.push(format!("{file}: {path}"));
                }
            }
        }
    }
    assert!(missing.is_empty(), "references to files that are not in the repository:\n{}", missing.join("\n"));
}

/// Every fenced code block of the Markdown files is closed: an open fence
/// turns the rest of a page into code (the README's Python block once
/// swallowed the dashboard's section).
#[test]
fn every_code_block_in_the_markdown_files_is_closed() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let out = Command::new("git").args(["ls-files", "*.md"]).current_dir(root).output().expect("git runs");
    assert!(out.status.success(), "git ls-files failed");
    let mut open = Vec::new();
    for file in String::from_utf8(out.stdout).unwrap().lines() {
        let Ok(text) = std::fs::read_to_string(root.join(file)) else { continue };
        let mut opened_at = None;
        for (n, line) in text.lines().enumerate() {
            if line.trim_start().starts_with("```") {
                opened_at = if opened_at.is_some() { None } else { Some(n + 1) };
            }
        }
        if let Some(n) = opened_at {
            open.push(format!("{file}:{n}"));
        }
    }
    assert!(open.is_empty(), "code blocks opened and never closed: {open:?}");
}
