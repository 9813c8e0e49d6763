//! The documents that describe the tree stay true to it.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("the workspace root")
        .to_path_buf()
}

/// Every file under `dir`, relative to the workspace root, `/`-separated.
fn files_under(dir: &Path, base: &Path, out: &mut BTreeSet<String>) {
    let mut entries: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.expect("a folder entry").path())
        .collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            files_under(&p, base, out);
        } else {
            let rel = p.strip_prefix(base).expect("below the root");
            out.insert(rel.to_string_lossy().replace('\\', "/"));
        }
    }
}

/// docs/architecture.md lists every source file of every crate (its "Every source file"
/// section), and nothing that is not there.
#[test]
fn architecture_names_every_source_file() {
    let root = root();
    let mut tree = BTreeSet::new();
    for c in std::fs::read_dir(root.join("crates")).expect("crates/") {
        let src = c.expect("a crate").path().join("src");
        if src.is_dir() {
            files_under(&src, &root, &mut tree);
        }
    }
    let doc = std::fs::read_to_string(root.join("docs/architecture.md")).expect("the doc");
    let section = doc
        .split("## Every source file")
        .nth(1)
        .expect("docs/architecture.md has an \"Every source file\" section");
    let listed: BTreeSet<String> = section
        .lines()
        .filter_map(|l| l.strip_prefix("- `")?.split('`').next())
        .map(String::from)
        .collect();
    let missing: Vec<&String> = tree.difference(&listed).collect();
    let stale: Vec<&String> = listed.difference(&tree).collect();
    assert!(
        missing.is_empty() && stale.is_empty(),
        "docs/architecture.md, \"Every source file\": not listed {missing:?}; listed but gone {stale:?}"
    );
    assert!(
        tree.len() > 50,
        "{} files: the walk found the tree",
        tree.len()
    );
}

/// The layering the doc states: silo-analysis does not link the engine, silo-plan depends on no
/// silo crate, and only the command line depends on the runner.
#[test]
fn the_crates_depend_as_the_architecture_says() {
    let root = root();
    let manifest = |c: &str| {
        std::fs::read_to_string(root.join("crates").join(c).join("Cargo.toml"))
            .unwrap_or_else(|e| panic!("{c}: {e}"))
    };
    let deps = |c: &str| -> Vec<String> {
        let m = manifest(c);
        let body = m
            .split("[dependencies]")
            .nth(1)
            .unwrap_or("")
            .split("\n[")
            .next()
            .unwrap_or("")
            .to_string();
        body.lines()
            .filter_map(|l| l.split(['=', '.']).next())
            .map(|n| n.trim().to_string())
            .filter(|n| n.starts_with("silo-"))
            .collect()
    };
    assert!(deps("silo-plan").is_empty(), "{:?}", deps("silo-plan"));
    let analysis = manifest("silo-analysis");
    assert_eq!(deps("silo-analysis"), ["silo-io"]);
    assert!(
        analysis.contains("silo-io = { path = \"../silo-io\", default-features = false }"),
        "silo-analysis takes silo-io without its engine feature"
    );
    let io = manifest("silo-io");
    assert!(io.contains("silo-dem = { workspace = true, optional = true }"));
    for c in [
        "silo-dem",
        "silo-lang",
        "silo-io",
        "silo-script",
        "silo-cuda",
        "silo-analysis",
        "silo-lsp",
    ] {
        assert!(
            !deps(c)
                .iter()
                .any(|d| d == "silo-runner" || d == "silo-cli"),
            "{c} depends on a crate above it: {:?}",
            deps(c)
        );
    }
    assert!(deps("silo-cli").iter().any(|d| d == "silo-runner"));
    // The language server knows only the language.
    assert_eq!(deps("silo-lsp"), ["silo-lang"]);
}
