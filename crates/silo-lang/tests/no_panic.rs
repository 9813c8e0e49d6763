//! No input panics the parser or the checker: random bytes, and random mutations of valid files.

use proptest::prelude::*;
use silo_lang::{MemLoader, check_source};

const SEEDS: &[&str] = &[
    include_str!("../../../examples/quickstart.silo"),
    include_str!("../../../examples/table1_mu06.silo"),
    include_str!("../../../tests/check/fixtures/clean.silo"),
    include_str!("../../../tests/check/fixtures/rhai.silo"),
];

fn run(text: &str) {
    let out = check_source("fuzz.silo", text, &MemLoader::default());
    for d in &out.diagnostics {
        let _ = out.sources.render_human(d);
        let _ = out.sources.render_github(d);
        let _ = out.sources.to_json(d);
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        run(&String::from_utf8_lossy(&bytes));
    }

    #[test]
    fn mutated_files_never_panic(
        seed in 0..SEEDS.len(),
        edits in proptest::collection::vec((any::<prop::sample::Index>(), 0u8..3, proptest::sample::select(vec!["", " ", ";", "{", "}", "(", ")", "=", "±", "0", "1e999", "-", "*", "/", "^", "cm", "s", "..=", "[", "]", "\"", "µ", "\n", "stage ", "probe ", "let x = ", "hook on_sample = rhai {", "sweep {"])), 1..8),
    ) {
        let mut text: Vec<char> = SEEDS[seed].chars().collect();
        for (at, op, s) in edits {
            let i = at.index(text.len().max(1)).min(text.len());
            match op {
                0 => { text.splice(i..i, s.chars()); }
                1 => { if i < text.len() { text.remove(i); } }
                _ => { if i < text.len() { text.splice(i..i + 1, s.chars()); } }
            }
        }
        run(&text.into_iter().collect::<String>());
    }
}

/// Deep nesting is refused with a diagnostic, not a stack overflow.
#[test]
fn deep_nesting_is_a_diagnostic() {
    let text = format!(
        "experiment x {{ silo {{ width = {}1{} }} }}",
        "(".repeat(100_000),
        ")".repeat(100_000)
    );
    let out = check_source("deep.silo", &text, &MemLoader::default());
    assert!(out.diagnostics.iter().any(|d| d.code == "E0001"));
}
