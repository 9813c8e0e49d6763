//! `silo-lang`: the `.silo` experiment language. Parses (pest) into an AST with spans, loads
//! imports (the embedded `stdlib/`, files, or memory), checks names, units and physical ranges,
//! and lowers each experiment to one [`silo_plan::Plan`] per sweep point. Knows no engine.
//!
//! ```
//! use silo_lang::{check_source, MemLoader};
//! let out = check_source("demo.silo", r#"
//!     import "std/paper2018.silo"
//!     experiment demo { grains { count = 300 } }
//! "#, &MemLoader::default());
//! assert!(!out.has_errors());
//! assert_eq!(out.experiments[0].plans[0].grains.count, 300);
//! ```
#![forbid(unsafe_code)]

pub mod ast;
pub mod check;
pub mod diag;
pub mod fmt;
pub mod hooks;
pub mod lints;
pub mod loader;
mod overrides;
pub mod parse;
pub mod units;

pub use check::{Checked, Lowered, check, check_with};
pub use diag::{Diagnostic, Severity, Sources, Span};
pub use loader::{FsLoader, Loader, MemLoader};
/// The plan the checker lowers to (the `silo-plan` crate), for users of the language alone
/// (the language server prices sweeps and reads the hook API through it).
pub use silo_plan as plan;

/// Checks in-memory source `text` named `name` (imports resolve through `loader`).
pub fn check_source(name: &str, text: &str, loader: &MemLoader) -> Checked {
    let mut l = loader.clone();
    l.files.insert(name.to_string(), text.to_string());
    check(name, &l)
}
