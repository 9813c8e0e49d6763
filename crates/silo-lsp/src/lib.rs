//! `silo lsp`: a language server for `.silo` files over stdio, built on rust-analyzer's
//! `lsp-server` (the transport and the initialize/shutdown handshake, synchronous: the checker
//! is fast, so no async runtime is needed) and `lsp-types` (the protocol's types).
//!
//! What it answers (docs/editors.md):
//! - diagnostics on open and on every change (incremental sync; a burst of changes is checked
//!   once, after [`DEBOUNCE`] of quiet): exactly `silo check`'s, with the code, the help and,
//!   for a problem in an imported file, the import line of the open file as well;
//! - hover on a key (its unit, default and meaning from docs/language.md's key table, the same
//!   text the docs show) and on a `let` name (its definition);
//! - completion of the keys of the block at the cursor, stage settings, probe kinds, units
//!   after a number, `std/…` imports;
//! - go to definition of `let` names and imported files; document symbols (experiments,
//!   blocks, stages, sweeps); formatting (`silo fmt`);
//! - semantic tokens (keywords, keys, numbers, units, strings, comments, names), so that any
//!   LSP editor highlights `.silo` without a grammar;
//! - code actions for the fixes the checker suggests: its "did you mean `X`?" (a key, a unit,
//!   a name) and `round(…)`/`floor(…)`/`ceil(…)` around a computed grain count.
//!
//! A file mid-edit never stops the server: the checker runs under `catch_unwind`, and a
//! request it cannot answer gets an empty answer.

mod text;

use lsp_server::{Connection, ExtractError, Message, Notification, Request, RequestId, Response};
use lsp_types::notification::{
    DidChangeTextDocument, DidCloseTextDocument, DidOpenTextDocument, Notification as _,
    PublishDiagnostics,
};
use lsp_types::request::{
    CodeActionRequest, Completion, DocumentSymbolRequest, Formatting, GotoDefinition, HoverRequest,
    References, Request as _, SemanticTokensFullRequest,
};
use lsp_types::*;
use silo_lang::loader::{FsLoader, Loader};
use std::collections::{HashMap, HashSet};
use std::time::Duration;
pub use text::{offset_to_position, position_to_offset};

/// Quiet time after a change before the file is checked.
pub const DEBOUNCE: Duration = Duration::from_millis(150);

type Error = Box<dyn std::error::Error + Send + Sync>;

/// Runs the server on stdin/stdout until the client says `exit`.
pub fn run_stdio() -> Result<(), Error> {
    let (connection, io) = Connection::stdio();
    serve(&connection)?;
    // The writer thread ends when the last sender goes.
    drop(connection);
    io.join()?;
    Ok(())
}

/// The capabilities announced at `initialize`.
pub fn capabilities() -> ServerCapabilities {
    ServerCapabilities {
        text_document_sync: Some(TextDocumentSyncCapability::Kind(
            TextDocumentSyncKind::INCREMENTAL,
        )),
        hover_provider: Some(HoverProviderCapability::Simple(true)),
        completion_provider: Some(CompletionOptions {
            trigger_characters: Some(vec![".".into(), " ".into(), "\"".into(), "/".into()]),
            ..Default::default()
        }),
        definition_provider: Some(OneOf::Left(true)),
        references_provider: Some(OneOf::Left(true)),
        document_symbol_provider: Some(OneOf::Left(true)),
        document_formatting_provider: Some(OneOf::Left(true)),
        code_action_provider: Some(CodeActionProviderCapability::Simple(true)),
        semantic_tokens_provider: Some(SemanticTokensServerCapabilities::SemanticTokensOptions(
            SemanticTokensOptions {
                legend: SemanticTokensLegend {
                    token_types: text::TOKEN_TYPES.to_vec(),
                    token_modifiers: Vec::new(),
                },
                full: Some(SemanticTokensFullOptions::Bool(true)),
                ..Default::default()
            },
        )),
        ..Default::default()
    }
}

/// Serves one client on `connection` (also used by tests, over an in-memory connection).
pub fn serve(connection: &Connection) -> Result<(), Error> {
    let caps = serde_json::to_value(capabilities())?;
    connection.initialize(caps)?;
    let mut s = State::default();
    loop {
        let Ok(msg) = connection.receiver.recv() else {
            return Ok(());
        };
        if s.handle(connection, msg)? {
            return Ok(());
        }
        // Debounce: take what else arrives within DEBOUNCE before checking.
        while let Ok(msg) = connection.receiver.recv_timeout(DEBOUNCE) {
            if s.handle(connection, msg)? {
                return Ok(());
            }
        }
        s.publish(connection)?;
    }
}

struct Doc {
    text: String,
    version: i32,
}

#[derive(Default)]
struct State {
    docs: HashMap<String, Doc>,
    dirty: HashSet<String>,
    /// Files that were given diagnostics (cleared when they have none any more).
    published: HashSet<String>,
}

/// `file:///a/b%20c.silo` → `/a/b c.silo`; another scheme stays as it is.
pub fn uri_to_path(uri: &str) -> String {
    let Some(rest) = uri.strip_prefix("file://") else {
        return uri.to_string();
    };
    let b = rest.as_bytes();
    let mut out = Vec::with_capacity(b.len());
    let mut i = 0;
    while i < b.len() {
        if b[i] == b'%'
            && i + 2 < b.len()
            && let Ok(v) = u8::from_str_radix(&rest[i + 1..i + 3], 16)
        {
            out.push(v);
            i += 3;
            continue;
        }
        out.push(b[i]);
        i += 1;
    }
    String::from_utf8_lossy(&out).into_owned()
}

/// `/a/b c.silo` → `file:///a/b%20c.silo`.
pub fn path_to_uri(path: &str) -> String {
    let mut s = String::from("file://");
    for c in path.chars() {
        match c {
            'A'..='Z' | 'a'..='z' | '0'..='9' | '/' | '-' | '_' | '.' | '~' => s.push(c),
            _ => {
                let mut buf = [0u8; 4];
                for b in c.encode_utf8(&mut buf).bytes() {
                    s.push_str(&format!("%{b:02X}"));
                }
            }
        }
    }
    s
}

/// Open documents over the file system: an import of an open file reads the editor's text.
struct Overlay<'a> {
    docs: &'a HashMap<String, Doc>,
}

impl Loader for Overlay<'_> {
    fn load(&self, path: &str, from: Option<&str>) -> Result<(String, String), String> {
        if !path.starts_with("std/") {
            let full = silo_lang::loader::resolve(path, from)
                .to_string_lossy()
                .into_owned();
            if let Some(d) = self.docs.get(&full) {
                return Ok((full, d.text.clone()));
            }
        }
        FsLoader.load(path, from)
    }
}

fn uri(s: &str) -> Option<Uri> {
    s.parse().ok()
}

impl State {
    /// Handles one message; true when the client said `exit`.
    fn handle(&mut self, c: &Connection, msg: Message) -> Result<bool, Error> {
        match msg {
            Message::Request(req) => {
                if c.handle_shutdown(&req)? {
                    return Ok(true);
                }
                let id = req.id.clone();
                let result =
                    std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.request(req)))
                        .unwrap_or(serde_json::Value::Null);
                c.sender.send(Message::Response(Response {
                    id,
                    result: Some(result),
                    error: None,
                }))?;
            }
            Message::Notification(n) => {
                if n.method == "exit" {
                    return Ok(true);
                }
                self.notification(n);
            }
            Message::Response(_) => {}
        }
        Ok(false)
    }

    fn notification(&mut self, n: Notification) {
        match n.method.as_str() {
            DidOpenTextDocument::METHOD => {
                if let Ok(p) = serde_json::from_value::<DidOpenTextDocumentParams>(n.params) {
                    let path = uri_to_path(p.text_document.uri.as_str());
                    self.docs.insert(
                        path.clone(),
                        Doc {
                            text: p.text_document.text,
                            version: p.text_document.version,
                        },
                    );
                    self.dirty.insert(path);
                }
            }
            DidChangeTextDocument::METHOD => {
                if let Ok(p) = serde_json::from_value::<DidChangeTextDocumentParams>(n.params) {
                    let path = uri_to_path(p.text_document.uri.as_str());
                    if let Some(d) = self.docs.get_mut(&path) {
                        for ch in p.content_changes {
                            match ch.range {
                                Some(r) => {
                                    let a = position_to_offset(&d.text, r.start);
                                    let b = position_to_offset(&d.text, r.end).max(a);
                                    d.text.replace_range(a..b, &ch.text);
                                }
                                None => d.text = ch.text,
                            }
                        }
                        d.version = p.text_document.version;
                        self.dirty.insert(path.clone());
                        // The files that import it see the change too.
                        self.dirty.extend(self.docs.keys().cloned());
                    }
                }
            }
            DidCloseTextDocument::METHOD => {
                if let Ok(p) = serde_json::from_value::<DidCloseTextDocumentParams>(n.params) {
                    let path = uri_to_path(p.text_document.uri.as_str());
                    self.docs.remove(&path);
                    self.dirty.remove(&path);
                }
            }
            _ => {}
        }
    }

    /// Checks the changed files and publishes their diagnostics.
    fn publish(&mut self, c: &Connection) -> Result<(), Error> {
        let dirty: Vec<String> = self.dirty.drain().collect();
        for path in dirty {
            let Some(doc) = self.docs.get(&path) else {
                continue;
            };
            let diags = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                diagnostics(&path, &doc.text, &self.docs)
            }))
            .unwrap_or_else(|_| {
                vec![lsp_types::Diagnostic {
                    range: Range::default(),
                    severity: Some(DiagnosticSeverity::ERROR),
                    source: Some("silo".into()),
                    message: "internal error: the checker failed on this text (please report it)"
                        .into(),
                    ..Default::default()
                }]
            });
            let Some(u) = uri(&path_to_uri(&path)) else {
                continue;
            };
            let params = PublishDiagnosticsParams {
                uri: u,
                diagnostics: diags,
                version: Some(doc.version),
            };
            self.published.insert(path);
            c.sender.send(Message::Notification(Notification::new(
                PublishDiagnostics::METHOD.into(),
                params,
            )))?;
        }
        Ok(())
    }

    fn request(&self, req: Request) -> serde_json::Value {
        fn cast<R: lsp_types::request::Request>(
            req: Request,
        ) -> Result<(RequestId, R::Params), ExtractError<Request>> {
            req.extract(R::METHOD)
        }
        let null = serde_json::Value::Null;
        let doc_of = |u: &Uri| self.docs.get(&uri_to_path(u.as_str()));
        match req.method.as_str() {
            HoverRequest::METHOD => {
                let Ok((_, p)) = cast::<HoverRequest>(req) else {
                    return null;
                };
                let tp = p.text_document_position_params;
                let path = uri_to_path(tp.text_document.uri.as_str());
                let Some(d) = doc_of(&tp.text_document.uri) else {
                    return null;
                };
                // Lowered values (CGS), probe cadences, sweep prices: from the file as checked
                // now (milliseconds); none while it has errors.
                let checked = check_open(&path, &d.text, &self.docs);
                serde_json::to_value(text::hover(&d.text, tp.position, Some(&checked)))
                    .unwrap_or(null)
            }
            Completion::METHOD => {
                let Ok((_, p)) = cast::<Completion>(req) else {
                    return null;
                };
                let tp = p.text_document_position;
                let Some(d) = doc_of(&tp.text_document.uri) else {
                    return null;
                };
                serde_json::to_value(CompletionResponse::Array(text::complete(
                    &d.text,
                    tp.position,
                )))
                .unwrap_or(null)
            }
            References::METHOD => {
                let Ok((_, p)) = cast::<References>(req) else {
                    return null;
                };
                let tp = p.text_document_position;
                let Some(d) = doc_of(&tp.text_document.uri) else {
                    return null;
                };
                let u = tp.text_document.uri.clone();
                let locations: Vec<Location> =
                    text::references(&d.text, tp.position, p.context.include_declaration)
                        .into_iter()
                        .map(|range| Location {
                            uri: u.clone(),
                            range,
                        })
                        .collect();
                serde_json::to_value(locations).unwrap_or(null)
            }
            GotoDefinition::METHOD => {
                let Ok((_, p)) = cast::<GotoDefinition>(req) else {
                    return null;
                };
                let tp = p.text_document_position_params;
                let path = uri_to_path(tp.text_document.uri.as_str());
                let Some(d) = self.docs.get(&path) else {
                    return null;
                };
                match text::definition(&path, &d.text, tp.position) {
                    Some((target, range)) => uri(&path_to_uri(&target))
                        .map(|u| {
                            serde_json::to_value(GotoDefinitionResponse::Scalar(Location {
                                uri: u,
                                range,
                            }))
                            .unwrap_or(null.clone())
                        })
                        .unwrap_or(null),
                    None => null,
                }
            }
            DocumentSymbolRequest::METHOD => {
                let Ok((_, p)) = cast::<DocumentSymbolRequest>(req) else {
                    return null;
                };
                let Some(d) = doc_of(&p.text_document.uri) else {
                    return null;
                };
                serde_json::to_value(DocumentSymbolResponse::Nested(text::symbols(&d.text)))
                    .unwrap_or(null)
            }
            SemanticTokensFullRequest::METHOD => {
                let Ok((_, p)) = cast::<SemanticTokensFullRequest>(req) else {
                    return null;
                };
                let Some(d) = doc_of(&p.text_document.uri) else {
                    return null;
                };
                serde_json::to_value(SemanticTokensResult::Tokens(SemanticTokens {
                    result_id: None,
                    data: text::semantic_tokens(&d.text),
                }))
                .unwrap_or(null)
            }
            CodeActionRequest::METHOD => {
                let Ok((_, p)) = cast::<CodeActionRequest>(req) else {
                    return null;
                };
                let Some(d) = doc_of(&p.text_document.uri) else {
                    return null;
                };
                let actions: Vec<CodeActionOrCommand> = p
                    .context
                    .diagnostics
                    .iter()
                    .flat_map(|diag| text::fixes(&d.text, diag))
                    .map(|(title, range, new_text, diag)| {
                        // `WorkspaceEdit::changes` is lsp-types' own `HashMap<Uri, _>`; `Uri`
                        // caches parts of itself, which its hash and equality do not read.
                        #[allow(clippy::mutable_key_type)]
                        let mut changes = HashMap::new();
                        changes.insert(
                            p.text_document.uri.clone(),
                            vec![TextEdit { range, new_text }],
                        );
                        CodeActionOrCommand::CodeAction(CodeAction {
                            title,
                            kind: Some(CodeActionKind::QUICKFIX),
                            diagnostics: Some(vec![diag]),
                            edit: Some(WorkspaceEdit {
                                changes: Some(changes),
                                ..Default::default()
                            }),
                            is_preferred: Some(true),
                            ..Default::default()
                        })
                    })
                    .collect();
                serde_json::to_value(actions).unwrap_or(null)
            }
            Formatting::METHOD => {
                let Ok((_, p)) = cast::<Formatting>(req) else {
                    return null;
                };
                let Some(d) = doc_of(&p.text_document.uri) else {
                    return null;
                };
                match silo_lang::fmt::format(&d.text) {
                    Ok(f) if f != d.text => serde_json::to_value(vec![TextEdit {
                        range: Range {
                            start: Position::new(0, 0),
                            end: offset_to_position(&d.text, d.text.len()),
                        },
                        new_text: f,
                    }])
                    .unwrap_or(null),
                    Ok(_) => serde_json::json!([]),
                    Err(_) => null,
                }
            }
            _ => null,
        }
    }
}

/// The checker's result for the open file `path` (text `text`), other open files read from
/// the editor's buffers.
fn check_open(path: &str, text: &str, docs: &HashMap<String, Doc>) -> silo_lang::Checked {
    let mut all = docs
        .iter()
        .map(|(k, d)| {
            (
                k.clone(),
                Doc {
                    text: d.text.clone(),
                    version: d.version,
                },
            )
        })
        .collect::<HashMap<_, _>>();
    all.insert(
        path.to_string(),
        Doc {
            text: text.to_string(),
            version: 0,
        },
    );
    silo_lang::check(path, &Overlay { docs: &all })
}

/// The checker's diagnostics of the open file `path` (text `text`) as LSP diagnostics; a
/// problem in an imported file is shown at the import of it as well.
fn diagnostics(path: &str, text: &str, docs: &HashMap<String, Doc>) -> Vec<lsp_types::Diagnostic> {
    let out = check_open(path, text, docs);
    let root = out
        .sources
        .files
        .first()
        .map(|f| f.1.clone())
        .unwrap_or_default();
    let imports = silo_lang::parse::parse(&root, 0)
        .map(|f| f.imports)
        .unwrap_or_default();
    let mut v = Vec::new();
    for d in &out.diagnostics {
        let severity = Some(match d.severity {
            silo_lang::Severity::Error => DiagnosticSeverity::ERROR,
            silo_lang::Severity::Warning => DiagnosticSeverity::WARNING,
        });
        let mut message = d.message.clone();
        if let Some(h) = &d.help {
            message.push_str(&format!("\nhelp: {h}"));
        }
        let code = Some(NumberOrString::String(d.code.to_string()));
        if d.span.file == 0 {
            v.push(lsp_types::Diagnostic {
                range: Range {
                    start: offset_to_position(&root, d.span.start),
                    end: offset_to_position(&root, d.span.end.max(d.span.start)),
                },
                severity,
                code,
                source: Some("silo".into()),
                message,
                ..Default::default()
            });
            continue;
        }
        // In an imported file: at the import that brings it in (directly), with the place in
        // that file as related information.
        let (name, itext) = &out.sources.files[d.span.file];
        let at = imports
            .iter()
            .find(|i| {
                i.path == *name
                    || silo_lang::loader::resolve(&i.path, Some(path)).to_string_lossy() == *name
            })
            .or(imports.first())
            .map(|i| i.span)
            .unwrap_or_default();
        let irange = Range {
            start: offset_to_position(itext, d.span.start),
            end: offset_to_position(itext, d.span.end.max(d.span.start)),
        };
        let related = uri(&path_to_uri(name))
            .filter(|_| !name.starts_with("std/"))
            .map(|u| {
                vec![DiagnosticRelatedInformation {
                    location: Location {
                        uri: u,
                        range: irange,
                    },
                    message: d.message.clone(),
                }]
            });
        let (l, col) = (irange.start.line + 1, irange.start.character + 1);
        v.push(lsp_types::Diagnostic {
            range: Range {
                start: offset_to_position(&root, at.start),
                end: offset_to_position(&root, at.end.max(at.start)),
            },
            severity,
            code,
            source: Some("silo".into()),
            message: format!("in {name}:{l}:{col}: {message}"),
            related_information: related,
            ..Default::default()
        });
    }
    v
}
