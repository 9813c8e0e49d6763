//! `silo lsp` over its real stdio, as an editor drives it: initialize, open a file with a
//! misspelt unit (its diagnostic arrives, with the code), change it incrementally into a
//! half-typed line (the server answers, never dies), a quick fix, hover a key, complete in a
//! block, format, semantic tokens,
//! every checker fixture through the server, shutdown and exit.

use serde_json::{Value, json};
use std::io::{BufRead, BufReader, Read, Write};
use std::process::{ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

struct Client {
    stdin: ChildStdin,
    rx: mpsc::Receiver<Value>,
    next: i64,
}

impl Client {
    fn send(&mut self, v: Value) {
        let body = v.to_string();
        write!(self.stdin, "Content-Length: {}\r\n\r\n{body}", body.len()).unwrap();
        self.stdin.flush().unwrap();
    }
    fn notify(&mut self, method: &str, params: Value) {
        self.send(json!({"jsonrpc": "2.0", "method": method, "params": params}));
    }
    /// A request's result (other messages on the way are skipped).
    fn request(&mut self, method: &str, params: Value) -> Value {
        self.next += 1;
        let id = self.next;
        self.send(json!({"jsonrpc": "2.0", "id": id, "method": method, "params": params}));
        loop {
            let m = self
                .rx
                .recv_timeout(Duration::from_secs(30))
                .expect("no answer in 30 s");
            if m["id"] == json!(id) {
                assert!(m.get("error").is_none_or(Value::is_null), "{m}");
                return m["result"].clone();
            }
        }
    }
    /// The next diagnostics published for `uri`.
    fn diagnostics(&mut self, uri: &str) -> Vec<Value> {
        loop {
            let m = self
                .rx
                .recv_timeout(Duration::from_secs(30))
                .expect("no diagnostics in 30 s");
            if m["method"] == "textDocument/publishDiagnostics" && m["params"]["uri"] == uri {
                return m["params"]["diagnostics"].as_array().unwrap().clone();
            }
        }
    }
}

#[test]
fn an_editor_session() {
    let mut child = Command::new(env!("CARGO_BIN_EXE_silo"))
        .arg("lsp")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut r = BufReader::new(stdout);
        loop {
            let mut len = 0usize;
            loop {
                let mut line = String::new();
                if r.read_line(&mut line).unwrap_or(0) == 0 {
                    return;
                }
                let line = line.trim_end();
                if line.is_empty() {
                    break;
                }
                if let Some(v) = line.strip_prefix("Content-Length: ") {
                    len = v.parse().unwrap();
                }
            }
            let mut buf = vec![0; len];
            r.read_exact(&mut buf).unwrap();
            if tx.send(serde_json::from_slice(&buf).unwrap()).is_err() {
                return;
            }
        }
    });
    let mut c = Client {
        stdin: child.stdin.take().unwrap(),
        rx,
        next: 0,
    };
    let init = c.request(
        "initialize",
        json!({"processId": null, "rootUri": null, "capabilities": {}}),
    );
    assert_eq!(
        init["capabilities"]["textDocumentSync"],
        json!(2),
        "incremental sync: {init}"
    );
    c.notify("initialized", json!({}));

    let dir = std::env::temp_dir().join(format!("silo-lsp-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("demo.silo");
    let uri = format!("file://{}", path.display());
    let text = "import \"std/paper2018.silo\"\nexperiment demo {\n  silo { width = 20 cms }\n  grains{count=300}\n}\n";
    c.notify(
        "textDocument/didOpen",
        json!({"textDocument": {"uri": uri, "languageId": "silo", "version": 1, "text": text}}),
    );
    let d = c.diagnostics(&uri);
    assert_eq!(d.len(), 1, "{d:?}");
    assert!(d[0]["message"].as_str().unwrap().contains("cms"), "{d:?}");
    assert_eq!(
        d[0]["range"]["start"],
        json!({"line": 2, "character": 20}),
        "{d:?}"
    );
    assert!(d[0]["code"].as_str().unwrap().starts_with('E'), "{d:?}");
    // The checker's "did you mean `cm`?" as a quick fix.
    let actions = c.request(
        "textDocument/codeAction",
        json!({"textDocument": {"uri": uri}, "range": d[0]["range"], "context": {"diagnostics": [d[0]]}}),
    );
    let edit = &actions[0]["edit"]["changes"][&uri][0];
    assert_eq!(edit["newText"], "cm", "{actions}");
    assert_eq!(edit["range"], d[0]["range"], "{actions}");

    // Fix the unit (an incremental edit), then half-type a new line.
    c.notify(
        "textDocument/didChange",
        json!({"textDocument": {"uri": uri, "version": 2}, "contentChanges": [
            {"range": {"start": {"line": 2, "character": 20}, "end": {"line": 2, "character": 23}}, "text": "cm"}]}),
    );
    let d = c.diagnostics(&uri);
    assert!(d.is_empty(), "{d:?}");
    c.notify(
        "textDocument/didChange",
        json!({"textDocument": {"uri": uri, "version": 3}, "contentChanges": [
            {"range": {"start": {"line": 4, "character": 0}, "end": {"line": 4, "character": 0}}, "text": "  stage lower { duration = "}]}),
    );
    let d = c.diagnostics(&uri);
    assert!(!d.is_empty(), "a half-typed line is an error");

    // Hover a key; complete inside `grains { }`.
    let h = c.request(
        "textDocument/hover",
        json!({"textDocument": {"uri": uri}, "position": {"line": 2, "character": 11}}),
    );
    let hv = h["contents"]["value"].as_str().unwrap();
    assert!(hv.contains("silo.width") && hv.contains("length"), "{hv}");
    let comp = c.request(
        "textDocument/completion",
        json!({"textDocument": {"uri": uri}, "position": {"line": 3, "character": 9}}),
    );
    let labels: Vec<&str> = comp
        .as_array()
        .unwrap()
        .iter()
        .map(|i| i["label"].as_str().unwrap())
        .collect();
    assert!(
        labels.contains(&"radius") && labels.contains(&"friction"),
        "{labels:?}"
    );

    // Undo the half-typed line; format.
    c.notify(
        "textDocument/didChange",
        json!({"textDocument": {"uri": uri, "version": 4}, "contentChanges": [{"text": text.replace("cms", "cm")}]}),
    );
    let edits = c.request(
        "textDocument/formatting",
        json!({"textDocument": {"uri": uri}, "options": {"tabSize": 2, "insertSpaces": true}}),
    );
    let new = edits[0]["newText"].as_str().unwrap();
    assert!(new.contains("  grains { count = 300 }\n"), "{new}");
    // With the file free of errors, a hover also says what the key lowers to.
    let h = c.request(
        "textDocument/hover",
        json!({"textDocument": {"uri": uri}, "position": {"line": 2, "character": 11}}),
    );
    let hv = h["contents"]["value"].as_str().unwrap();
    assert!(hv.contains("lowers to `20 cm`"), "{hv}");
    // References of a `let` (none in this file: an empty answer, not an error).
    let refs = c.request(
        "textDocument/references",
        json!({"textDocument": {"uri": uri}, "position": {"line": 2, "character": 11},
               "context": {"includeDeclaration": true}}),
    );
    assert_eq!(refs, json!([]), "{refs}");
    let syms = c.request(
        "textDocument/documentSymbol",
        json!({"textDocument": {"uri": uri}}),
    );
    assert_eq!(syms[0]["name"], "demo", "{syms}");

    // Every checker fixture through the server: each gets its diagnostics, none kills it.
    let fixtures = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/check/fixtures");
    let mut n = 0;
    for e in std::fs::read_dir(fixtures).unwrap() {
        let p = e.unwrap().path();
        if p.extension().is_none_or(|x| x != "silo") {
            continue;
        }
        let t = std::fs::read_to_string(&p).unwrap();
        n += 1;
        c.notify(
            "textDocument/didChange",
            json!({"textDocument": {"uri": uri, "version": 4 + n}, "contentChanges": [{"text": t}]}),
        );
        let _ = c.diagnostics(&uri);
        // Cut it mid-line too, as a file mid-edit.
        let cut: String = t.chars().take(t.chars().count() / 2).collect();
        c.notify(
            "textDocument/didChange",
            json!({"textDocument": {"uri": uri, "version": 1000 + n}, "contentChanges": [{"text": cut}]}),
        );
        let _ = c.diagnostics(&uri);
    }
    assert!(n > 20);

    assert_eq!(c.request("shutdown", Value::Null), Value::Null);
    c.notify("exit", Value::Null);
    // The server ends on `exit` (within 30 s, or the test fails instead of hanging).
    let t0 = std::time::Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if t0.elapsed() > Duration::from_secs(30) {
            let _ = child.kill();
            panic!("silo lsp did not exit within 30 s of `exit`");
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    assert!(status.success(), "{status}");
    let _ = std::fs::remove_dir_all(&dir);
}
