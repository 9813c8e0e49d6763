//! The text as an editor shows it: line terminators, invisible and look-alike characters,
//! braces in hook comments, an unclosed `{`.

use silo_lang::{MemLoader, check};

/// (line, column, code, message) of every diagnostic of `text` checked as `a.silo`.
fn diags(text: &str) -> Vec<(usize, usize, String, String)> {
    let out = check("a.silo", &MemLoader::new(&[("a.silo", text)]));
    out.diagnostics
        .iter()
        .map(|d| {
            let (l, c) = out.sources.line_col(d.span.file, d.span.start);
            (l, c, d.code.to_string(), d.message.clone())
        })
        .collect()
}

const HEAD: &str = "import \"std/paper2018.silo\"\nexperiment a {\n  grains { count = 100 }";

/// A comment ends where the editor ends its line: the line after it is read (its mistake is
/// found, on the line the editor shows it on).
#[test]
fn every_line_terminator_ends_a_comment() {
    for end in ["\n", "\r\n", "\r", "\u{2028}", "\u{2029}"] {
        let text = format!("{HEAD} // a comment{end}  silo {{ width = -3 cm }}\n}}\n");
        let got = diags(&text);
        assert_eq!(got.len(), 1, "{end:?}: {got:?}");
        assert_eq!(
            (got[0].0, got[0].2.as_str()),
            (4, "E0301"),
            "{end:?}: {got:?}"
        );
    }
}

/// A file saved with classic Mac OS line ends (CR only) checks as the same file with LF ends:
/// the same diagnostics at the same lines and columns, and the same plan.
#[test]
fn a_cr_only_file_checks_as_the_file_it_looks_like() {
    let lf = format!(
        "{HEAD}   // N\n  seed = 3\n  stage settle {{ until time > 0.5 s # short\n    probe wall_forces every 100 steps }}\n  let unused = 2\n}}\n"
    );
    let cr = lf.replace('\n', "\r");
    assert_eq!(diags(&lf), diags(&cr));
    assert_eq!(diags(&lf).len(), 1, "{:?}", diags(&lf)); // the unused `let`, line 7
    assert_eq!(diags(&lf)[0].0, 7);
    let plan = |t: &str| {
        let out = check("a.silo", &MemLoader::new(&[("a.silo", t)]));
        format!("{:?}", out.experiments[0].plans)
    };
    let fixed = |t: &str| t.replace("  let unused = 2", "");
    assert_eq!(plan(&fixed(&lf)), plan(&fixed(&cr)));
}

/// Invisible and look-alike characters are named by code point, at their own column, with what
/// to type instead.
#[test]
fn look_alike_characters_are_named_by_code_point() {
    for (line, col, name, fix) in [
        (
            "  grains { count\u{a0}= 100 }",
            17,
            "U+00A0 NO-BREAK SPACE",
            "a plain space",
        ),
        (
            "  grains { co\u{200b}unt = 100 }",
            14,
            "U+200B ZERO WIDTH SPACE",
            "delete it",
        ),
        (
            "  grains { friction = 0.\u{430} }",
            25,
            "U+0430 CYRILLIC SMALL LETTER A",
            "`a`",
        ),
        (
            "  grains { fr\u{456}ction = 0.3 }",
            14,
            "U+0456 CYRILLIC SMALL LETTER BYELORUSSIAN-UKRAINIAN I",
            "`i`",
        ),
        (
            "  grains { friction = \u{2212}0.3 }",
            23,
            "U+2212 MINUS SIGN",
            "`-`",
        ),
        (
            "  grains { friction = 0.3 \u{2013} 0.1 }",
            27,
            "U+2013 EN DASH",
            "`-`",
        ),
        (
            "  grains { count \u{ff1d} 100 }",
            18,
            "U+FF1D FULLWIDTH EQUALS SIGN",
            "`=`",
        ),
        (
            "  silo { width = 20\u{a0}cm }",
            20,
            "U+00A0 NO-BREAK SPACE",
            "a plain space",
        ),
        (
            "  grains { radius = 0.5 cm \u{b1}\u{a0}0.1 cm }",
            29,
            "U+00A0 NO-BREAK SPACE",
            "a plain space",
        ),
    ] {
        let text = format!("import \"std/paper2018.silo\"\nexperiment a {{\n{line}\n}}\n");
        let got = diags(&text);
        assert_eq!(got.len(), 1, "{line:?}: {got:?}");
        let (l, c, code, msg) = &got[0];
        assert_eq!(
            (*l, *c, code.as_str()),
            (3, col, "E0001"),
            "{line:?}: {got:?}"
        );
        assert!(msg.contains(name), "{line:?}: {msg}");
        let out = check("a.silo", &MemLoader::new(&[("a.silo", &text)]));
        let help = out.diagnostics[0].help.clone().unwrap_or_default();
        assert!(help.contains(fix), "{line:?}: {help}");
    }
}

/// Non-ASCII text in comments and strings is fine, and so are `±`, `·` and `µs`.
#[test]
fn non_ascii_in_comments_and_units_is_fine() {
    let text = format!(
        "{HEAD} // μ = 0.6, « Janssen » — fig. 3\u{a0}here\n  silo {{ width = 20 cm }} # ½\n  contact {{ t_coll = 100 µs }}\n  grains {{ density = 4 g·cm^-2; radius = 0.5 cm ± 0.1 cm }}\n}}\n"
    );
    assert!(diags(&text).is_empty(), "{:?}", diags(&text));
}

/// A tab between a number and its unit is whitespace, as a space is.
#[test]
fn a_tab_between_number_and_unit_is_whitespace() {
    let text = format!("{HEAD}\n  silo {{ width = 20\tcm }}\n}}\n");
    assert!(diags(&text).is_empty(), "{:?}", diags(&text));
    let out = check("a.silo", &MemLoader::new(&[("a.silo", &text)]));
    assert!((out.experiments[0].plans[0].silo.width - 20.0).abs() < 1e-12);
}

/// Braces in a hook's rhai comments and strings do not count; an unclosed `{` is reported
/// where it is, not at the end of the file.
#[test]
fn braces_in_hook_comments_and_unclosed_braces() {
    let hook = |body: &str| {
        format!(
            "{HEAD}\n  hook on_sample every 100 steps in lower = rhai {{\n{body}\n  }}\n  stage settle {{ until time > 0.1 s }}\n}}\n"
        )
    };
    for body in [
        "    // if base_z < 0 {",
        "    /* } */ let a = 1;",
        "    let s = \"{\"; let c = '}';",
        "    let m = #{ a: 1 }; // }}",
    ] {
        let got = diags(&hook(body));
        assert!(got.is_empty(), "{body:?}: {got:?}");
    }
    let got = diags(&hook("    if time > 0.0 {\n    let a = 1;"));
    assert_eq!(got.len(), 1, "{got:?}");
    assert_eq!((got[0].0, got[0].2.as_str()), (5, "E0001"), "{got:?}");
    assert!(got[0].3.contains("never closed"), "{got:?}");
    let got = diags(&format!(
        "{HEAD}\n  stage lower {{\n    duration = 1 s\n}}\n"
    ));
    assert_eq!((got[0].0, got[0].1), (4, 15), "{got:?}");
}
