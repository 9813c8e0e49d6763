#!/usr/bin/env bash
# Drives `silo lsp' from Emacs: eglot (Debian 12: Emacs 28 with the elpa-eglot package; built
# into Emacs 29+), batch mode, configured by editors/emacs/silo.el exactly as docs/editors.md
# tells users (tests/editors/emacs.el checks a diagnostic, a hover, a completion, a quick fix
# and formatting). Installs Debian's emacs-nox and elpa-eglot if missing.
# Usage: scripts/emacs-test.sh [SILO_BINARY=target/release/silo]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=$(realpath "${1:-target/release/silo}")
if ! command -v emacs >/dev/null || ! emacs --batch --eval "(require 'eglot)" >/dev/null 2>&1; then
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq emacs-nox elpa-eglot >/dev/null 2>&1 \
    || { apt-get update -qq >/dev/null && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq emacs-nox elpa-eglot >/dev/null; }
fi
emacs --version | head -1
SILO_BIN=$bin timeout 180 emacs --batch -l tests/editors/emacs.el 2>&1 | grep -v "^Loading "
exit "${PIPESTATUS[0]}"
