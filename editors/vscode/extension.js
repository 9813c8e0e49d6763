// The silo extension: the language (.silo files, their grammar and brackets, in package.json)
// and an LSP client that starts `silo lsp` (diagnostics, hover, completion, go to definition,
// symbols, quick fixes, formatting, semantic tokens: docs/editors.md).
"use strict";
const vscode = require("vscode");
const { LanguageClient } = require("vscode-languageclient/node");

let client;

function activate(context) {
  const command = vscode.workspace.getConfiguration("silo").get("path") || "silo";
  const server = { command, args: ["lsp"] };
  client = new LanguageClient(
    "silo",
    "silo",
    { run: server, debug: server },
    { documentSelector: [{ language: "silo" }] },
  );
  client.start().catch((e) => {
    vscode.window.showErrorMessage(
      `silo: could not start \`${command} lsp\` (${e.message}). Install silo or set "silo.path".`,
    );
  });
  context.subscriptions.push({ dispose: () => client && client.stop() });
}

function deactivate() {
  return client ? client.stop() : undefined;
}

module.exports = { activate, deactivate };
