#!/usr/bin/env bash
# The .pre-commit-hooks.yaml of this repository, driven by the real `pre-commit` tool (.ci/run):
# a scratch git repository uses this one's committed HEAD as its hook repository; a messy
# .silo file must fail `silo fmt` (the hook rewrites it), pass on the second run, and a file
# with an error must fail `silo check`. Needs `silo` built (target/release) and pip.
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
export PATH="$root/target/release:$PATH"
command -v pre-commit >/dev/null || python3 -m pip install --quiet --disable-pip-version-check --root-user-action=ignore pre-commit
tmp=$(mktemp -d) cache=$(mktemp -d)
trap 'rm -rf "$tmp" "$cache"' EXIT
cd "$tmp"
git init -q . && git config user.email ci@example.invalid && git config user.name ci
cat > .pre-commit-config.yaml <<YAML
repos:
  - repo: $root
    rev: $(git -C "$root" rev-parse HEAD)
    hooks: [{id: silo-fmt}, {id: silo-check}]
YAML
printf 'import "std/paper2018.silo"\nexperiment  demo{\ngrains{count=300}\n}\n' > messy.silo
git add -A
export PRE_COMMIT_HOME="$cache"
if pre-commit run --all-files > first.log 2>&1; then
  cat first.log; echo "pre-commit-test: a messy file passed silo fmt"; exit 1
fi
grep -q "files were modified by this hook" first.log || { cat first.log; echo "pre-commit-test: silo fmt did not rewrite"; exit 1; }
grep -q "experiment demo {" messy.silo || { cat messy.silo; exit 1; }
pre-commit run --all-files > second.log 2>&1 || { cat second.log; echo "pre-commit-test: the formatted file failed"; exit 1; }
printf 'import "std/paper2018.silo"\nexperiment bad {\n  silo { width = 20 cms }\n}\n' > bad.silo
git add -A
if pre-commit run --all-files > third.log 2>&1; then
  cat third.log; echo "pre-commit-test: silo check passed a file with an error"; exit 1
fi
echo "pre-commit-test: silo fmt and silo check hooks behave (pre-commit $(pre-commit --version | cut -d' ' -f2))"
