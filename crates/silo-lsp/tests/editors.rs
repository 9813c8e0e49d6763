//! The editor files stay true to the language: the VS Code grammar
//! (editors/vscode/syntaxes/silo.tmLanguage.json) names exactly the units of the parser
//! (silo.pest's `unit_name`) and exactly the hook host API (silo_lang::plan::hook_api), and
//! docs/editors.md shows the Neovim and Emacs configurations that CI's editor tests run
//! (editors/nvim/silo.lua, editors/emacs/silo.el) verbatim.

use std::collections::BTreeSet;

fn root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn read(p: &str) -> String {
    std::fs::read_to_string(root().join(p)).unwrap_or_else(|e| panic!("{p}: {e}"))
}

/// The alternatives of the first `(a|b|c)` group after `after` in `text`.
fn alternatives(text: &str, after: &str) -> BTreeSet<String> {
    let at = text.find(after).unwrap_or_else(|| panic!("no {after:?}"));
    let rest = &text[at + after.len()..];
    let open = rest.find('(').unwrap();
    let close = open + rest[open..].find(')').unwrap();
    rest[open + 1..close]
        .split('|')
        .map(|s| {
            s.trim()
                .trim_start_matches('(')
                .trim_start_matches("?:")
                .trim_matches('"')
                .to_string()
        })
        .collect()
}

#[test]
fn the_grammar_names_the_parsers_units_and_the_hook_api() {
    let g: serde_json::Value =
        serde_json::from_str(&read("editors/vscode/syntaxes/silo.tmLanguage.json")).unwrap();
    let repo = &g["repository"];
    let pest_units = alternatives(&read("crates/silo-lang/src/silo.pest"), "unit_name = @{");
    // The unit group follows the spaces after the number: `([ \t]*)((?:µs|…|J)…`.
    let grammar_units = alternatives(repo["quantity"]["match"].as_str().unwrap(), "([ \\t]*)");
    assert_eq!(grammar_units, pest_units, "units: grammar vs silo.pest");

    let rhai = repo["rhai"]["patterns"].as_array().unwrap();
    let by_name = |n: &str| {
        let m = rhai
            .iter()
            .find(|p| p["name"] == n)
            .unwrap_or_else(|| panic!("no rhai pattern {n}"));
        alternatives(m["match"].as_str().unwrap(), "\\b")
    };
    let vars: BTreeSet<String> = silo_lang::plan::hook_api::VARIABLES
        .iter()
        .map(|v| v.0.to_string())
        .collect();
    let funs: BTreeSet<String> = silo_lang::plan::hook_api::FUNCTIONS
        .iter()
        .map(|f| f.0.to_string())
        .collect();
    assert_eq!(by_name("variable.language.host.rhai"), vars);
    assert_eq!(by_name("support.function.host.rhai"), funs);
}

#[test]
fn the_docs_show_the_tested_editor_configurations() {
    let docs = read("docs/editors.md");
    for (file, lang) in [
        ("editors/nvim/silo.lua", "lua"),
        ("editors/emacs/silo.el", "elisp"),
    ] {
        let text = read(file);
        assert!(
            docs.contains(&format!("```{lang}\n{text}```")),
            "docs/editors.md must show {file} verbatim in a ```{lang} block"
        );
    }
}
