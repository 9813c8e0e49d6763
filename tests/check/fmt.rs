//! `silo fmt` never changes what a file means: every example, stdlib file and checker fixture
//! is formatted (in a copy of its folder, so that its imports resolve alike), and the formatted
//! file must check to the same diagnostics (code, severity, line) and lower to the same plans;
//! a second pass changes nothing. Random whitespace (spaces, tabs, blank lines) put between the
//! tokens of the examples formats back to the canonical text.

use super::root;
use proptest::prelude::*;
use silo_lang::fmt::{FormatError, format};
use silo_lang::{FsLoader, check};
use std::path::{Path, PathBuf};

fn silo_files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "silo"))
        .collect();
    v.sort();
    v
}

/// What a check says about `path`: the diagnostics (code, severity, line of their start, in
/// the root file) and the plans as JSON (with the folder's path taken out).
fn meaning(path: &Path) -> (Vec<(String, String, usize)>, String) {
    let out = check(&path.to_string_lossy(), &FsLoader);
    let text = std::fs::read_to_string(path).unwrap();
    let diags = out
        .diagnostics
        .iter()
        .map(|d| {
            let line = if d.span.file == 0 {
                text[..d.span.start.min(text.len())].matches('\n').count() + 1
            } else {
                0
            };
            (d.code.to_string(), format!("{:?}", d.severity), line)
        })
        .collect();
    let plans: Vec<_> = out
        .experiments
        .iter()
        .map(|e| (&e.name, &e.plans))
        .collect();
    let json = serde_json::to_string(&plans).unwrap();
    let dir = path.parent().unwrap().to_string_lossy().into_owned();
    (diags, json.replace(&dir, "DIR"))
}

#[test]
fn formatting_keeps_every_file_meaning_the_same() {
    let tmp = std::env::temp_dir().join(format!("silo-fmt-{}", std::process::id()));
    let mut formatted = 0;
    for dir in [
        "examples",
        "examples/paper",
        "stdlib",
        "tests/check/fixtures",
    ] {
        let src = root().join(dir);
        let dst = tmp.join(dir);
        std::fs::create_dir_all(&dst).unwrap();
        // The whole folder first, so that relative imports find their files.
        for e in std::fs::read_dir(&src).unwrap() {
            let p = e.unwrap().path();
            if p.is_file() {
                std::fs::copy(&p, dst.join(p.file_name().unwrap())).unwrap();
            }
        }
        for f in silo_files(&src) {
            let text = std::fs::read_to_string(&f).unwrap();
            let out = match format(&text) {
                Ok(o) => o,
                // Fixtures of syntax errors do not parse; nothing else may fail.
                Err(FormatError::Parse(d)) if dir == "tests/check/fixtures" => {
                    let (diags, _) = meaning(&f);
                    assert!(
                        diags.iter().any(|x| x.1 == "Error"),
                        "{}: fmt refuses it ({}) but the checker does not",
                        f.display(),
                        d.message
                    );
                    continue;
                }
                Err(e) => panic!("{}: {e}", f.display()),
            };
            assert_eq!(
                format(&out).unwrap(),
                out,
                "{}: a second pass changes the file",
                f.display()
            );
            let g = dst.join(f.file_name().unwrap());
            std::fs::write(&g, &out).unwrap();
            let (a, b) = (meaning(&f), meaning(&g));
            assert_eq!(a.0, b.0, "{}: the diagnostics changed", f.display());
            // Plans name their source folder; compare them with it taken out.
            let (pa, pb) = (
                a.1.replace(&root().join(dir).to_string_lossy().into_owned(), "DIR"),
                b.1,
            );
            assert_eq!(pa, pb, "{}: the plans changed", f.display());
            std::fs::copy(&f, &g).unwrap();
            formatted += 1;
        }
    }
    let _ = std::fs::remove_dir_all(&tmp);
    assert!(formatted > 30, "only {formatted} files formatted");
}

/// The committed examples and the stdlib are in the canonical layout (`silo fmt --check`).
#[test]
fn examples_and_stdlib_are_formatted() {
    for dir in ["examples", "examples/paper", "stdlib"] {
        for f in silo_files(&root().join(dir)) {
            let text = std::fs::read_to_string(&f).unwrap();
            assert!(
                format(&text).unwrap() == text,
                "{} is not formatted: run `silo fmt {}`",
                f.display(),
                f.display()
            );
        }
    }
}

/// Re-spaces `text`: between tokens (at the whitespace already there) a run of spaces, a tab,
/// or trailing spaces before a line break, chosen by `picks`; never inside strings or comments.
fn respace(text: &str, picks: &[u8]) -> String {
    let mut out = String::new();
    let mut k = 0;
    let (mut in_str, mut in_comment) = (false, false);
    let mut prev = '\n';
    for c in text.chars() {
        match c {
            '"' if !in_comment => in_str = !in_str,
            '/' if !in_str && prev == '/' => in_comment = true,
            '\n' => in_comment = false,
            _ => {}
        }
        if c == ' ' && !in_str && !in_comment {
            let p = picks[k % picks.len()];
            k += 1;
            out.push_str(match p % 5 {
                0 => " ",
                1 => "   ",
                2 => "\t",
                3 => " \t ",
                _ => " ",
            });
        } else if c == '\n' && !in_str {
            let p = picks[k % picks.len()];
            k += 1;
            out.push_str(if p.is_multiple_of(7) { "  \n" } else { "\n" });
        } else {
            out.push(c);
        }
        prev = c;
    }
    out
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    #[test]
    fn random_whitespace_formats_back(picks in proptest::collection::vec(any::<u8>(), 1..64)) {
        for f in silo_files(&root().join("examples")) {
            let text = std::fs::read_to_string(&f).unwrap();
            // Skip files with rhai blocks: their inner spacing is the script's own.
            if text.contains("rhai") {
                continue;
            }
            let canonical = format(&text).unwrap();
            let messy = respace(&canonical, &picks);
            let got = format(&messy).unwrap();
            prop_assert_eq!(got, canonical, "{}", f.display());
        }
    }
}
