//! A fuzz loop for parse → check → lower (and the three renderers, and `silo fmt`), seeded from every fixture,
//! example and standard-library file: random edits, splices between files and byte noise,
//! each input run under `catch_unwind`. Deterministic for a given `--seed`.
//!
//!     cargo run --release -p silo-lang --example fuzz -- --inputs 1000000 --seed 1
//!
//! Prints the count of inputs, of panics and the time; writes each panicking input to
//! `target/fuzz-crashes/` and exits 1 if there was any. `.ci/run` runs a 20 000-input smoke.

use silo_lang::{MemLoader, check_source};
use std::path::Path;
use std::time::Instant;

/// xorshift64*: small, fast, reproducible.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const TOKENS: &[&str] = &[
    "",
    " ",
    ";",
    "{",
    "}",
    "(",
    ")",
    "=",
    "±",
    "+-",
    "0",
    "1e999",
    "-1",
    "*",
    "/",
    "^",
    "^-3",
    "cm",
    "s",
    "J",
    "µs",
    "..=",
    "..",
    "[",
    "]",
    "\"",
    "\n",
    "//",
    "stage ",
    "stage x : custom ",
    "probe wall_forces every 7 steps",
    "let x = ",
    "hook on_sample = rhai {",
    "}",
    "sweep {",
    "import \"std/paper2018.silo\"",
    "until ",
    " or ",
    "time > ",
    "kinetic_energy < ",
    "round(",
    "sqrt(",
    "grains.count",
    "seed = 1..=3",
    "check every 0 steps",
    "experiment e {",
    "0.5 cm ± ",
];

fn seeds(root: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for dir in [
        "tests/check/fixtures",
        "examples",
        "examples/paper",
        "stdlib",
    ] {
        let Ok(rd) = std::fs::read_dir(root.join(dir)) else {
            continue;
        };
        let mut files: Vec<_> = rd.filter_map(|e| e.ok().map(|e| e.path())).collect();
        files.sort();
        for f in files {
            if f.extension().is_some_and(|x| x == "silo" || x == "rhai")
                && let Ok(t) = std::fs::read_to_string(&f)
            {
                out.push(t);
            }
        }
    }
    out
}

fn mutate(rng: &mut Rng, seeds: &[String]) -> String {
    let mut text: Vec<char> = seeds[rng.below(seeds.len())].chars().collect();
    let edits = 1 + rng.below(8);
    for _ in 0..edits {
        let i = rng.below(text.len() + 1).min(text.len());
        match rng.below(6) {
            0 | 1 => {
                let t = TOKENS[rng.below(TOKENS.len())];
                text.splice(i..i, t.chars());
            }
            2 => {
                let n = rng.below(20).min(text.len() - i);
                text.drain(i..i + n);
            }
            3 => {
                // Splice a piece of another file in.
                let other: Vec<char> = seeds[rng.below(seeds.len())].chars().collect();
                let a = rng.below(other.len() + 1).min(other.len());
                let b = (a + rng.below(200)).min(other.len());
                text.splice(i..i, other[a..b].iter().copied());
            }
            4 => {
                if i < text.len() {
                    text[i] = char::from_u32((rng.next() % 0x2FF) as u32).unwrap_or('?');
                }
            }
            _ => {
                // Duplicate a stretch (repetition finds depth and size limits).
                let n = rng.below(40).min(text.len() - i);
                let piece: Vec<char> = text[i..i + n].to_vec();
                for _ in 0..rng.below(50) {
                    text.splice(i..i, piece.iter().copied());
                }
            }
        }
    }
    text.into_iter().collect()
}

fn run(text: &str) {
    let loader = MemLoader::default();
    let out = check_source("fuzz.silo", text, &loader);
    for d in &out.diagnostics {
        let _ = out.sources.render_human(d);
        let _ = out.sources.render_github(d);
        let _ = out.sources.to_json(d);
    }
    // `silo fmt`: a file that parses formats without changing a token, and a second pass
    // changes nothing (an internal error or a second change is a crash).
    match silo_lang::fmt::format(text) {
        Ok(f) => assert_eq!(silo_lang::fmt::format(&f).ok().as_deref(), Some(f.as_str())),
        Err(silo_lang::fmt::FormatError::Internal(m)) => panic!("fmt: {m}"),
        Err(silo_lang::fmt::FormatError::Parse(_)) => {}
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let arg = |k: &str, d: u64| {
        args.iter()
            .position(|a| a == k)
            .and_then(|i| args.get(i + 1))
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let inputs = arg("--inputs", 20_000);
    let mut rng = Rng(arg("--seed", 1).max(1));
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let seeds = seeds(&root);
    assert!(!seeds.is_empty(), "no seed files under {}", root.display());
    std::panic::set_hook(Box::new(|_| {}));
    let crashes = root.join("target/fuzz-crashes");
    let t0 = Instant::now();
    let mut panics = 0u64;
    for k in 0..inputs {
        let text = mutate(&mut rng, &seeds);
        if std::panic::catch_unwind(|| run(&text)).is_err() {
            panics += 1;
            let _ = std::fs::create_dir_all(&crashes);
            let _ = std::fs::write(crashes.join(format!("crash-{k}.silo")), &text);
        }
    }
    println!(
        "{inputs} inputs from {} seed files, {panics} panics, {:.1} s",
        seeds.len(),
        t0.elapsed().as_secs_f64()
    );
    if panics > 0 {
        eprintln!("panicking inputs in {}", crashes.display());
        std::process::exit(1);
    }
}
