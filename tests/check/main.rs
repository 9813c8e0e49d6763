//! `silo check` against annotated fixtures: each `//~ CODE [CODE…]` comment says which
//! diagnostics must start on its line, and no others may appear. Files named `_*.silo` are
//! only imported, never checked on their own. Every `examples/` and `stdlib/` file must be
//! clean.

use silo_lang::{FsLoader, check};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

mod fmt;
mod promise;
mod text;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

fn annotations(path: &Path) -> BTreeSet<(String, usize, String)> {
    let text = std::fs::read_to_string(path).unwrap();
    let name = path.to_string_lossy().into_owned();
    let mut out = BTreeSet::new();
    for (i, line) in text.lines().enumerate() {
        if let Some((_, codes)) = line.split_once("//~") {
            for c in codes.split_whitespace() {
                out.insert((name.clone(), i + 1, c.to_string()));
            }
        }
    }
    out
}

#[test]
fn fixtures_report_exactly_their_annotated_diagnostics() {
    let dir = root().join("tests/check/fixtures");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let mut failures = Vec::new();
    for f in files
        .iter()
        .filter(|f| !f.file_name().unwrap().to_string_lossy().starts_with('_'))
    {
        let out = check(&f.to_string_lossy(), &FsLoader);
        let got: BTreeSet<(String, usize, String)> = out
            .diagnostics
            .iter()
            .map(|d| {
                let (line, _) = out.sources.line_col(d.span.file, d.span.start);
                (
                    out.sources.files[d.span.file].0.clone(),
                    line,
                    d.code.to_string(),
                )
            })
            .collect();
        let mut want = annotations(f);
        for (name, _) in &out.sources.files[1..] {
            if Path::new(name)
                .file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with('_'))
            {
                want.extend(annotations(Path::new(name)));
            }
        }
        if got != want {
            let rendered: String = out
                .diagnostics
                .iter()
                .map(|d| out.sources.render_human(d))
                .collect();
            failures.push(format!(
                "{}:\n  missing: {:?}\n  unexpected: {:?}\n{rendered}",
                f.display(),
                want.difference(&got).collect::<Vec<_>>(),
                got.difference(&want).collect::<Vec<_>>()
            ));
        }
    }
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn examples_and_stdlib_are_clean() {
    for dir in ["examples", "stdlib"] {
        for e in std::fs::read_dir(root().join(dir)).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "silo") {
                let out = check(&p.to_string_lossy(), &FsLoader);
                let rendered: String = out
                    .diagnostics
                    .iter()
                    .map(|d| out.sources.render_human(d))
                    .collect();
                assert!(out.diagnostics.is_empty(), "{}:\n{rendered}", p.display());
            }
        }
    }
}

/// The human rendering shows file:line:col, the source line and a caret under the span.
#[test]
fn human_rendering_points_at_the_span() {
    let f = root().join("tests/check/fixtures/units.silo");
    let out = check(&f.to_string_lossy(), &FsLoader);
    let d = out.diagnostics.iter().find(|d| d.code == "E0201").unwrap();
    let text = out.sources.render_human(d);
    assert!(text.contains("units.silo:3:"), "{text}");
    assert!(text.contains("silo { width = 20 s }"), "{text}");
    assert!(
        text.lines()
            .any(|l| l.trim_start_matches([' ', '|']).starts_with('^')),
        "{text}"
    );
    let j = out.sources.to_json(d);
    assert_eq!((j.line, j.column), (3, 18));
}

/// The quickstart lowers to the plan the engine expects.
#[test]
fn quickstart_lowers_to_the_paper_constants() {
    let out = check(
        &root().join("examples/quickstart.silo").to_string_lossy(),
        &FsLoader,
    );
    let p = &out.experiments[0].plans[0];
    assert_eq!(p.grains.count, 400);
    assert!((p.integrator.dt - 1e-4 / 150.0).abs() < 1e-18);
    assert!((p.silo.wall_friction - 0.6).abs() < 1e-15);
    assert_eq!(
        p.stages.iter().map(|s| s.name.as_str()).collect::<Vec<_>>(),
        ["fill", "settle", "lower"]
    );
    match &p.stages[2].kind {
        silo_plan::StageKind::Lower(l) => {
            assert!((l.base_velocity + 0.001 * (4.0f64 * 981.0 * 0.5).sqrt()).abs() < 1e-12)
        }
        k => panic!("{k:?}"),
    }
    let t1 = check(
        &root().join("examples/table1_mu06.silo").to_string_lossy(),
        &FsLoader,
    );
    assert_eq!(t1.experiments[0].plans.len(), 20 * 16);
}

/// docs/lints.md documents every lint of the registry, with its code, name and severity.
#[test]
fn lint_docs_match_the_registry() {
    let doc = std::fs::read_to_string(root().join("docs/lints.md")).unwrap();
    for l in silo_lang::lints::ALL {
        let sev = match l.severity {
            silo_lang::Severity::Error => "error",
            silo_lang::Severity::Warning => "warning",
        };
        let row = format!("| {} | {} | {sev} |", l.code, l.name);
        assert!(doc.contains(&row), "docs/lints.md lacks the row `{row}`");
    }
}

/// A settle stage's condition cadence: 2 000 steps by default, `check every N steps` or a time
/// (converted with dt), and `--set stage.settle.check=…` with or without the word `every`.
#[test]
fn settle_condition_cadence_lowers_to_the_plan() {
    let quick = root().join("examples/quickstart.silo");
    let quick = quick.to_string_lossy();
    let cadence = |overrides: &[&str]| {
        let sets: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
        let out = silo_lang::check_with(&quick, &FsLoader, &sets);
        assert!(
            out.diagnostics.is_empty(),
            "{overrides:?}: {:?}",
            out.diagnostics
        );
        match &out.experiments[0].plans[0].stages[1].kind {
            silo_plan::StageKind::Settle(s) => s.check_every,
            k => panic!("{k:?}"),
        }
    };
    assert_eq!(cadence(&[]), silo_plan::Settle::DEFAULT_CHECK_EVERY);
    assert_eq!(cadence(&["stage.settle.check=every 250 steps"]), 250);
    assert_eq!(cadence(&["stage.settle.check=40"]), 40);
    assert_eq!(cadence(&["stage.settle.check=1 ms"]), 1500);
}

/// `+-` is the ASCII spelling of `±` (docs/language.md): `0.5 cm +- 0.1 cm` is a mean and a
/// half-width, never `0.5 cm + (-0.1 cm)`; a real `+ -` with a space still subtracts.
#[test]
fn ascii_plus_minus_is_a_spread() {
    let d = std::env::temp_dir().join(format!("silo-pm-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    for (text, mean, half) in [
        ("0.5 cm +- 0.1 cm", 0.5, 0.1),
        ("0.5 cm ± 0.1 cm", 0.5, 0.1),
        ("0.5cm+-0.1cm", 0.5, 0.1),
        ("(0.3 cm + 0.2 cm) +- 0.05 cm", 0.5, 0.05),
        ("0.5 cm + -0.1 cm +- 0.02 cm", 0.4, 0.02),
    ] {
        let f = d.join("pm.silo");
        std::fs::write(
            &f,
            format!(
                "import \"std/paper2018.silo\"\nexperiment pm {{ grains {{ count = 10; radius = {text} }} }}\n"
            ),
        )
        .unwrap();
        let out = check(&f.to_string_lossy(), &FsLoader);
        assert!(out.diagnostics.is_empty(), "{text}: {:?}", out.diagnostics);
        let g = &out.experiments[0].plans[0].grains;
        assert!(
            (g.radius_mean - mean).abs() < 1e-12 && (g.radius_half_width - half).abs() < 1e-12,
            "{text}: {} ± {}",
            g.radius_mean,
            g.radius_half_width
        );
    }
}

/// Every ```silo block of docs/language.md passes `silo check`: a whole file as it is, a
/// fragment (no `experiment`) inside an experiment that imports the paper's defaults.
#[test]
fn language_doc_examples_pass_check() {
    let doc = std::fs::read_to_string(root().join("docs/language.md")).unwrap();
    let mut blocks = Vec::new();
    let mut cur: Option<String> = None;
    for line in doc.lines() {
        match (&mut cur, line.trim_start()) {
            (None, l) if l.starts_with("```silo") => cur = Some(String::new()),
            (Some(_), l) if l.starts_with("```") => blocks.push(cur.take().unwrap()),
            (Some(b), _) => {
                b.push_str(line);
                b.push('\n');
            }
            _ => {}
        }
    }
    assert!(blocks.len() >= 4, "found {} blocks", blocks.len());
    let d = std::env::temp_dir().join(format!("silo-docblocks-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    for (i, b) in blocks.iter().enumerate() {
        let text = if b.contains("experiment") {
            b.clone()
        } else {
            let count = if b.contains("count") {
                ""
            } else {
                "  grains { count = 50 }\n"
            };
            format!("import \"std/paper2018.silo\"\nexperiment doc {{\n{count}{b}}}\n")
        };
        let f = d.join(format!("block{i}.silo"));
        std::fs::write(&f, &text).unwrap();
        let out = check(&f.to_string_lossy(), &FsLoader);
        let errors: Vec<String> = out
            .diagnostics
            .iter()
            .filter(|d| d.severity == silo_lang::Severity::Error)
            .map(|d| out.sources.render_human(d))
            .collect();
        assert!(
            errors.is_empty(),
            "docs/language.md block {i}:\n{text}\n{errors:?}"
        );
    }
}

/// Imports are read safely: a cycle through `sub/a.silo` and `../b.silo` is one cycle error,
/// not hundreds; a file that is not .silo/.rhai is never read (so never quoted); a device
/// (`/dev/zero`) is refused, not read until memory runs out; a UTF-8 BOM is accepted.
#[test]
fn imports_are_read_safely() {
    let d = std::env::temp_dir().join(format!("silo-imports-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(d.join("sub")).unwrap();
    let w = |p: &str, t: &str| std::fs::write(d.join(p), t).unwrap();
    w("sub/a.silo", "import \"../b.silo\"\n");
    w("b.silo", "import \"sub/a.silo\"\n");
    w(
        "root.silo",
        "import \"std/paper2018.silo\"\nimport \"sub/a.silo\"\nexperiment r { grains { count = 10 } }\n",
    );
    let out = check(&d.join("root.silo").to_string_lossy(), &FsLoader);
    let cycles = out.diagnostics.iter().filter(|x| x.code == "E0502").count();
    assert!(
        cycles == 1 && out.diagnostics.len() == 1,
        "{:?}",
        out.diagnostics
    );
    w("secret.txt", "root:x:0:0:SECRET-LINE\n");
    for target in ["secret.txt", "/dev/zero"] {
        let text = format!("import \"{target}\"\nexperiment r {{ grains {{ count = 10 }} }}\n");
        w("imp.silo", &text);
        let out = check(&d.join("imp.silo").to_string_lossy(), &FsLoader);
        assert!(out.has_errors(), "{target}");
        for x in &out.diagnostics {
            let shown = out.sources.render_human(x);
            assert!(!shown.contains("SECRET"), "{shown}");
        }
    }
    w(
        "bom.silo",
        "\u{feff}import \"std/paper2018.silo\"\nexperiment b { grains { count = 10 } }\n",
    );
    let out = check(&d.join("bom.silo").to_string_lossy(), &FsLoader);
    assert!(out.diagnostics.is_empty(), "{:?}", out.diagnostics);
    // A file in another encoding (Latin-1 `µ` = 0xB5): where the first bad byte is and the
    // fix, whether it is the checked file or an import, never "check the path".
    std::fs::write(
        d.join("latin1.silo"),
        b"import \"std/paper2018.silo\"\n// 5 \xb5m\nexperiment l { grains { count = 10 } }\n",
    )
    .unwrap();
    w(
        "imports_latin1.silo",
        "import \"std/paper2018.silo\"\nimport \"latin1.silo\"\nexperiment r { grains { count = 10 } }\n",
    );
    for f in ["latin1.silo", "imports_latin1.silo"] {
        let out = check(&d.join(f).to_string_lossy(), &FsLoader);
        assert_eq!(out.diagnostics.len(), 1, "{f}: {:?}", out.diagnostics);
        let x = &out.diagnostics[0];
        assert!(
            x.message.contains("not UTF-8")
                && x.message.contains("0xB5 at line 2, column 6")
                && x.message.contains("save the file as UTF-8"),
            "{f}: {}",
            x.message
        );
        assert!(x.help.as_deref() != Some("check the path"), "{f}: {x:?}");
    }
}

/// A file that imports a library overrides the library's keys and `let`s (later files win), and
/// its experiments override the file; the plan holds the overriding values.
#[test]
fn an_importing_file_overrides_its_imports() {
    let dir = std::env::temp_dir().join(format!("silo-override-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(
        dir.join("lib.silo"),
        "import \"std/paper2018.silo\"\nsilo { width = 30 cm }\nlet n = 50\n",
    )
    .unwrap();
    let f = dir.join("top.silo");
    std::fs::write(
        &f,
        "import \"lib.silo\"\nsilo { width = 40 cm }\nlet n = 100\n\
         experiment a { grains { count = n } }\n\
         experiment b { grains { count = n } silo { width = 60 cm } }\n",
    )
    .unwrap();
    let out = check(&f.to_string_lossy(), &FsLoader);
    let rendered: String = out
        .diagnostics
        .iter()
        .map(|d| out.sources.render_human(d))
        .collect();
    assert!(out.diagnostics.is_empty(), "{rendered}");
    let plan = |k: usize| &out.experiments[k].plans[0];
    assert_eq!((plan(0).silo.width, plan(0).grains.count), (40.0, 100));
    assert_eq!(plan(1).silo.width, 60.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `contact.cap` reaches the plan, from the file or from `--set`; the default is `stop`.
#[test]
fn the_cap_rule_reaches_the_plan_from_the_file_and_from_set() {
    let fixture = root().join("tests/check/fixtures/cap.silo");
    let quick = root().join("examples/quickstart.silo");
    let cap_of = |file: &Path, sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let out = silo_lang::check_with(&file.to_string_lossy(), &FsLoader, &sets);
        (
            out.experiments.first().map(|e| e.plans[0].contact.cap),
            out.diagnostics,
        )
    };
    assert_eq!(cap_of(&quick, &[]).0, Some(silo_plan::CapRule::Stop));
    for rule in silo_plan::CapRule::ALL {
        let set = format!("contact.cap={}", rule.name());
        let (cap, diags) = cap_of(&quick, &[&set]);
        assert_eq!(cap, Some(rule), "{set}: {diags:?}");
    }
    let (cap, diags) = cap_of(&quick, &["contact.cap=clamps"]);
    assert_eq!(cap, None);
    assert!(
        diags
            .iter()
            .any(|d| d.code == "E0105" && d.help.as_deref() == Some("did you mean `clamp`?")),
        "{diags:?}"
    );
    // The fixture's first experiment sets `cap = clamp` in its contact block; it has errors
    // elsewhere, so check its text lowers when it is alone.
    let text = std::fs::read_to_string(&fixture).unwrap();
    let first: String = text.split("experiment typo").next().unwrap().into();
    let dir = std::env::temp_dir().join(format!("silo-cap-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let one = dir.join("clamped.silo");
    std::fs::write(&one, first).unwrap();
    assert_eq!(cap_of(&one, &[]).0, Some(silo_plan::CapRule::Clamp));
    std::fs::remove_dir_all(&dir).ok();
}

/// A `.rhai` hook file checked on its own (`silo check hooks/x.rhai`, or in a folder) is read
/// as hook code, not as `.silo`: its problems at its own lines and columns; the standard
/// library's hook files are clean.
#[test]
fn rhai_files_are_checked_as_hook_code() {
    let d = std::env::temp_dir().join(format!("silo-rhai-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    let f = d.join("bad.rhai");
    std::fs::write(&f, "fn f() { time }\nset_base_velocty(1.0);\nlet x = ;\n").unwrap();
    let out = check(&f.to_string_lossy(), &FsLoader);
    let at: Vec<(&str, (usize, usize))> = out
        .diagnostics
        .iter()
        .map(|x| (x.code, out.sources.line_col(x.span.file, x.span.start)))
        .collect();
    // A syntax error stops rhai's compile, so only it is reported.
    assert_eq!(at, vec![("E0601", (3, 9))], "{:?}", out.diagnostics);
    std::fs::write(&f, "fn f() { time }\nset_base_velocty(1.0);\n").unwrap();
    let out = check(&f.to_string_lossy(), &FsLoader);
    let at: Vec<(&str, (usize, usize))> = out
        .diagnostics
        .iter()
        .map(|x| (x.code, out.sources.line_col(x.span.file, x.span.start)))
        .collect();
    assert_eq!(
        at,
        vec![("E0602", (1, 10)), ("E0602", (2, 1))],
        "{:?}",
        out.diagnostics
    );
    for s in ["lower_in_steps.rhai", "stop_at_avalanche.rhai"] {
        let p = concat!(env!("CARGO_MANIFEST_DIR"), "/../stdlib/").to_string() + s;
        let out = check(&p, &FsLoader);
        assert!(out.diagnostics.is_empty(), "{s}: {:?}", out.diagnostics);
    }
    let _ = std::fs::remove_dir_all(&d);
}
