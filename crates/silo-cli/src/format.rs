//! `silo fmt`: rewrites `.silo` files in the canonical layout (`silo_lang::fmt`), or with
//! `--check` lists those that are not in it (exit 1), as `cargo fmt --check` does.

use silo_lang::fmt::{FormatError, format};
use std::io::{Read as _, Write as _};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// `silo fmt` arguments.
#[derive(clap::Args)]
pub struct FmtArgs {
    /// Files or folders (recursively: every `.silo` file); `-` reads standard input and writes
    /// the formatted text to standard output (for editors).
    #[arg(required = true)]
    paths: Vec<PathBuf>,
    /// Change nothing: list the files that are not formatted and exit with 1 if there are any.
    #[arg(long)]
    check: bool,
}

/// Line and column (1-based, in characters) of byte `at` in `text`.
fn line_col(text: &str, at: usize) -> (usize, usize) {
    let before = &text[..at.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().unwrap_or("").chars().count() + 1;
    (line, col)
}

fn explain(name: &str, text: &str, e: &FormatError) -> String {
    match e {
        FormatError::Parse(d) => {
            let (l, c) = line_col(text, d.span.start);
            format!(
                "error: {name}:{l}:{c}: cannot format a file that does not parse: {} (`silo check {name}` says more)",
                d.message
            )
        }
        FormatError::Internal(_) => format!("error: {name}: {e}"),
    }
}

pub fn fmt_cmd(a: FmtArgs) -> ExitCode {
    if a.paths.len() == 1 && a.paths[0] == Path::new("-") {
        let mut text = String::new();
        if let Err(e) = std::io::stdin().read_to_string(&mut text) {
            errln!("error: cannot read standard input: {e}");
            return ExitCode::from(2);
        }
        return match format(&text) {
            Ok(out) if a.check => {
                if out == text {
                    ExitCode::SUCCESS
                } else {
                    errln!("<stdin> is not formatted");
                    ExitCode::from(1)
                }
            }
            Ok(out) => {
                let mut o = std::io::stdout().lock();
                if let Err(e) = o.write_all(out.as_bytes()).and_then(|_| o.flush()) {
                    crate::stdout_failed(e);
                }
                ExitCode::SUCCESS
            }
            Err(e) => {
                errln!("{}", explain("<stdin>", &text, &e));
                ExitCode::from(2)
            }
        };
    }
    let files: Vec<PathBuf> = match silo_lang::loader::source_files(&a.paths) {
        Ok(f) => f
            .into_iter()
            .filter(|p| p.extension().is_some_and(|e| e == "silo"))
            .collect(),
        Err(e) => {
            errln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    let (mut changed, mut failed) = (0usize, 0usize);
    for f in &files {
        let name = f.display().to_string();
        let text = match std::fs::read_to_string(f) {
            Ok(t) => t,
            Err(e) => {
                errln!("error: {name}: cannot read: {e}");
                failed += 1;
                continue;
            }
        };
        match format(&text) {
            Ok(out) if out == text => {}
            Ok(out) => {
                changed += 1;
                if a.check {
                    errln!("would reformat: {name}");
                } else if let Err(e) = silo_io::write_atomic(f, out.as_bytes()) {
                    errln!("error: {name}: cannot write: {e}");
                    failed += 1;
                } else {
                    errln!("formatted: {name}");
                }
            }
            Err(e) => {
                errln!("{}", explain(&name, &text, &e));
                failed += 1;
            }
        }
    }
    let n = files.len();
    let s = |k: usize| if k == 1 { "" } else { "s" };
    errln!(
        "{n} file{}: {changed} {}{}",
        s(n),
        if a.check {
            "to reformat"
        } else {
            "reformatted"
        },
        if failed > 0 {
            format!(", {failed} that cannot be formatted")
        } else {
            String::new()
        }
    );
    if failed > 0 {
        ExitCode::from(2)
    } else if a.check && changed > 0 {
        ExitCode::from(1)
    } else {
        ExitCode::SUCCESS
    }
}
