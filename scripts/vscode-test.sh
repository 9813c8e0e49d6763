#!/usr/bin/env bash
# The VS Code extension (editors/vscode): its dependencies from the npm registry (the committed
# package-lock.json), the grammar test (test/grammar.test.js: VS Code's own TextMate engine,
# vscode-textmate + Oniguruma, on a sample of every construct and on every example and stdlib
# file), and `vsce package` into editors/vscode/silo.vsix (not published), whose contents are
# checked. Usage: scripts/vscode-test.sh
set -euo pipefail
cd "$(dirname "$0")/../editors/vscode"
node --version
npm ci --no-audit --no-fund --loglevel=error
npm test
rm -f silo.vsix
npm run --silent package
listing=$(unzip -l silo.vsix)
for f in extension/package.json extension/extension.js extension/language-configuration.json \
         extension/syntaxes/silo.tmLanguage.json extension/node_modules/vscode-languageclient/package.json; do
  grep -q " $f\$" <<<"$listing" || { echo "silo.vsix lacks $f"; exit 1; }
done
if grep -q "extension/test/" <<<"$listing"; then echo "silo.vsix carries the tests"; exit 1; fi
echo "packaged: $(du -h silo.vsix | cut -f1) editors/vscode/silo.vsix"
