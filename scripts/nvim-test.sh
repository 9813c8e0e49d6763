#!/usr/bin/env bash
# Drives `silo lsp` from a real editor: Neovim's built-in LSP client, headless, configured by
# editors/nvim/silo.lua exactly as docs/editors.md tells users (tests/editors/nvim.lua checks a
# diagnostic, a hover, a completion, a quick fix and formatting). Installs Debian's neovim if it
# is missing. Usage: scripts/nvim-test.sh [SILO_BINARY=target/release/silo]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=$(realpath "${1:-target/release/silo}")
if ! command -v nvim >/dev/null; then
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq neovim >/dev/null 2>&1 \
    || { apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq neovim >/dev/null; }
fi
nvim --version | head -1
# Neovim prints through its own screen when headless; its `print` goes to stderr.
SILO_BIN=$bin timeout 120 nvim --headless -u NONE -i NONE -n \
  -c "lua vim.g.silo_cmd = { os.getenv('SILO_BIN'), 'lsp' }" \
  -c "luafile editors/nvim/silo.lua" -c "luafile tests/editors/nvim.lua" 2>&1
echo
