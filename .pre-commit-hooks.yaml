# pre-commit hooks (https://pre-commit.com) for .silo experiments, as ruff ships its own:
#   repos:
#     - repo: https://github.com/<owner>/silo
#       rev: <tag or commit>
#       hooks: [{id: silo-fmt}, {id: silo-check}]
# `language: system`: the `silo` binary must be on PATH (cargo install --path crates/silo-cli).
- id: silo-fmt
  name: silo fmt
  description: Rewrite .silo files in the canonical layout (whitespace only; the plans stay the same).
  entry: silo fmt
  language: system
  files: \.silo$
- id: silo-fmt-check
  name: silo fmt --check
  description: Fail where a .silo file is not in the canonical layout, changing nothing.
  entry: silo fmt --check
  language: system
  files: \.silo$
- id: silo-check
  name: silo check
  description: Check .silo experiments and .rhai hook files (errors fail the commit).
  entry: silo check
  language: system
  files: \.(silo|rhai)$
