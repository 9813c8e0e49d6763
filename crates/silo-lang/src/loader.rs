//! Where imported files come from: the embedded standard library (`std/…`), the file system
//! (paths relative to the importing file), or memory (tests).

use std::collections::HashMap;
use std::path::{Path, PathBuf};

/// The standard library, embedded in the binary: `import "std/paper2018.silo"` works with no
/// files on disk.
pub const STDLIB: &[(&str, &str)] = &[
    (
        "std/paper2018.silo",
        include_str!("../../../stdlib/paper2018.silo"),
    ),
    (
        "std/lower_in_steps.rhai",
        include_str!("../../../stdlib/lower_in_steps.rhai"),
    ),
    (
        "std/stop_at_avalanche.rhai",
        include_str!("../../../stdlib/stop_at_avalanche.rhai"),
    ),
];

/// Resolves and reads imports.
pub trait Loader {
    /// Resolves `path` as written in `from` (a resolved name, or `None` for the root) to a
    /// canonical name and the file's text; `Err` says why it cannot be read.
    fn load(&self, path: &str, from: Option<&str>) -> Result<(String, String), String>;
}

fn stdlib(path: &str) -> Option<(String, String)> {
    STDLIB
        .iter()
        .find(|(p, _)| *p == path)
        .map(|(p, t)| (p.to_string(), t.to_string()))
}

/// Files on disk plus the embedded standard library.
#[derive(Debug, Default, Clone)]
pub struct FsLoader;

impl Loader for FsLoader {
    fn load(&self, path: &str, from: Option<&str>) -> Result<(String, String), String> {
        if path.starts_with("std/") {
            return stdlib(path).ok_or_else(|| {
                format!(
                    "the standard library has no `{path}` (it has: {})",
                    STDLIB
                        .iter()
                        .map(|(p, _)| *p)
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            });
        }
        let full = resolve(path, from);
        let ext = full.extension().and_then(|e| e.to_str()).unwrap_or("");
        if from.is_some() && !matches!(ext, "silo" | "rhai") {
            // Never read (and so never quote in a diagnostic) what is not ours to read.
            return Err(format!(
                "`{}` is not a .silo or .rhai file; only those can be imported",
                full.display()
            ));
        }
        let meta = std::fs::metadata(&full)
            .map_err(|e| format!("cannot read `{}`: {e}", full.display()))?;
        if !meta.is_file() {
            return Err(format!("`{}` is not a regular file", full.display()));
        }
        if meta.len() > MAX_FILE_BYTES {
            return Err(format!(
                "`{}` is {} bytes, more than the {MAX_FILE_BYTES} a source file may have",
                full.display(),
                meta.len()
            ));
        }
        let bytes =
            std::fs::read(&full).map_err(|e| format!("cannot read `{}`: {e}", full.display()))?;
        let text = String::from_utf8(bytes).map_err(|e| {
            let at = e.utf8_error().valid_up_to();
            let before = &e.as_bytes()[..at];
            let line = 1 + before.iter().filter(|&&b| b == b'\n').count();
            let col = 1 + before.iter().rev().take_while(|&&b| b != b'\n').count();
            format!(
                "`{}` is not UTF-8 text: byte 0x{:02X} at line {line}, column {col}; \
                 save the file as UTF-8",
                full.display(),
                e.as_bytes()[at]
            )
        })?;
        // A UTF-8 byte-order mark (some Windows editors write one) is not part of the text.
        let text = match text.strip_prefix('\u{feff}') {
            Some(t) => t.to_string(),
            None => text,
        };
        Ok((full.to_string_lossy().into_owned(), text))
    }
}

/// Where [`FsLoader`] looks for `path` as written in `from` (a resolved name; `None` for the
/// root): relative to the importing file, with `.` and `..` resolved, so that a cycle through
/// `sub/a.silo` and `../b.silo` is seen as one file each time. (`std/…` is embedded, not here.)
pub fn resolve(path: &str, from: Option<&str>) -> PathBuf {
    match from.filter(|f| !f.starts_with("std/")) {
        Some(f) => normalize(&Path::new(f).parent().unwrap_or(Path::new("")).join(path)),
        None => PathBuf::from(path),
    }
}

/// Largest source file read [bytes].
pub const MAX_FILE_BYTES: u64 = 4 << 20;

/// `a/b/../c/./d` → `a/c/d`, without touching the file system (a leading `..` stays).
fn normalize(p: &Path) -> PathBuf {
    use std::path::Component;
    let mut out = PathBuf::new();
    for c in p.components() {
        match c {
            Component::CurDir => {}
            Component::ParentDir => {
                if matches!(out.components().next_back(), Some(Component::Normal(_))) {
                    out.pop();
                } else if !matches!(out.components().next_back(), Some(Component::RootDir)) {
                    out.push("..");
                }
            }
            other => out.push(other.as_os_str()),
        }
    }
    out
}

/// In-memory files (for tests), plus the standard library.
#[derive(Debug, Default, Clone)]
pub struct MemLoader {
    /// name → text.
    pub files: HashMap<String, String>,
}

impl MemLoader {
    /// A loader holding `files`.
    pub fn new(files: &[(&str, &str)]) -> MemLoader {
        MemLoader {
            files: files
                .iter()
                .map(|(n, t)| (n.to_string(), t.to_string()))
                .collect(),
        }
    }
}

impl Loader for MemLoader {
    fn load(&self, path: &str, _from: Option<&str>) -> Result<(String, String), String> {
        if let Some(f) = stdlib(path) {
            return Ok(f);
        }
        self.files
            .get(path)
            .map(|t| (path.to_string(), t.clone()))
            .ok_or_else(|| format!("no file `{path}`"))
    }
}

/// The text as an editor shows it, with every line terminator a `\n`: a bare CR (classic Mac
/// OS), U+2028 LINE SEPARATOR and U+2029 PARAGRAPH SEPARATOR end a line (and so a comment)
/// exactly where the editor breaks it, instead of hiding the line after them inside the
/// comment. CRLF is kept (its `\n` ends the line). Byte offsets do not move: a CR becomes
/// one `\n`, and each three-byte separator two spaces and a `\n`.
pub fn normalize_line_ends(text: &str) -> std::borrow::Cow<'_, str> {
    if !text.contains(['\r', '\u{2028}', '\u{2029}']) {
        return std::borrow::Cow::Borrowed(text);
    }
    let mut out = String::with_capacity(text.len());
    let mut chars = text.chars().peekable();
    while let Some(c) = chars.next() {
        match c {
            '\r' if chars.peek() != Some(&'\n') => out.push('\n'),
            '\u{2028}' | '\u{2029}' => out.push_str("  \n"),
            c => out.push(c),
        }
    }
    std::borrow::Cow::Owned(out)
}

/// A loader whose texts come back with [`normalize_line_ends`] applied: the one view of every
/// file that the checker, the hooks and the run share.
pub(crate) struct LineEnds<'a>(pub &'a dyn Loader);

impl Loader for LineEnds<'_> {
    fn load(&self, path: &str, from: Option<&str>) -> Result<(String, String), String> {
        self.0.load(path, from).map(|(name, text)| {
            let text = match normalize_line_ends(&text) {
                std::borrow::Cow::Borrowed(_) => text,
                std::borrow::Cow::Owned(t) => t,
            };
            (name, text)
        })
    }
}

/// The `.silo` and `.rhai` files of `paths` (files as given, folders recursively, sorted), as
/// `silo check` reads them; a folder reached twice (a symlink loop, or a link to a folder
/// already listed) is read once.
pub fn source_files(paths: &[PathBuf]) -> Result<Vec<PathBuf>, String> {
    collect_from(paths, &mut std::collections::HashSet::new())
}

fn collect_from(
    paths: &[PathBuf],
    seen: &mut std::collections::HashSet<PathBuf>,
) -> Result<Vec<PathBuf>, String> {
    let mut out = Vec::new();
    for p in paths {
        if p.is_dir() {
            let real = std::fs::canonicalize(p).unwrap_or_else(|_| p.clone());
            if !seen.insert(real) {
                continue;
            }
            let mut entries: Vec<PathBuf> = std::fs::read_dir(p)
                .map_err(|e| format!("cannot read folder {}: {e}", p.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .collect();
            entries.sort();
            let files: Vec<PathBuf> = entries
                .iter()
                .filter(|e| {
                    e.is_file() && e.extension().is_some_and(|x| x == "silo" || x == "rhai")
                })
                .cloned()
                .collect();
            out.extend(files);
            let dirs: Vec<PathBuf> = entries.into_iter().filter(|e| e.is_dir()).collect();
            out.extend(collect_from(&dirs, seen)?);
        } else if p.exists() {
            out.push(p.clone());
        } else {
            return Err(format!("no such file or folder: {}", p.display()));
        }
    }
    Ok(out)
}
