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

/// Deep and long inputs are refused with a diagnostic, never a stack overflow: a sum of 60 000
/// terms, 60 000 unary minus signs, a 20 000-long circular chain of `let`s; brackets inside a
/// comment do not count as nesting.
#[test]
fn deep_inputs_are_refused_not_crashed() {
    use silo_lang::{FsLoader, check};
    let d = std::env::temp_dir().join(format!("silo-deep-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let head = "import \"std/paper2018.silo\"\nexperiment deep {\n  grains { count = 10 }\n";
    let mut chain = String::new();
    for i in 0..20_000 {
        chain += &format!("  let a{i} = a{}\n", (i + 1) % 20_000);
    }
    chain += "  silo { width = 20 cm + a0 * 0 }\n";
    let cases = [
        (
            "sum",
            format!("  let x = {}1\n", "1 + ".repeat(60_000)),
            true,
        ),
        ("neg", format!("  let x = {}1\n", "-".repeat(60_000)), true),
        ("chain", chain, true),
        ("comment", format!("  // {}\n", "(".repeat(140)), false),
    ];
    for (name, body, bad) in cases {
        let f = d.join(format!("{name}.silo"));
        std::fs::write(&f, format!("{head}{body}}}\n")).unwrap();
        // On a thread with a small (2 MiB) stack, as a worst case.
        let path = f.to_string_lossy().into_owned();
        let out = std::thread::Builder::new()
            .stack_size(2 << 20)
            .spawn(move || check(&path, &FsLoader))
            .unwrap()
            .join()
            .unwrap_or_else(|_| panic!("{name}: the checker panicked"));
        assert_eq!(
            out.has_errors(),
            bad,
            "{name}: {:?}",
            out.diagnostics.first()
        );
    }
}
