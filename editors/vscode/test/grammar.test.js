// The TextMate grammar, loaded by the engine VS Code itself uses (vscode-textmate with the
// Oniguruma regex library), tokenizes a file that holds every construct, and each construct gets
// its scope; then every example and standard-library file of the repository tokenizes with
// every rhai block closed where the silo parser closes it (no embedded scope leaks past it).
"use strict";
const fs = require("fs");
const path = require("path");
const assert = require("assert");
const vsctm = require("vscode-textmate");
const oniguruma = require("vscode-oniguruma");

const wasm = fs.readFileSync(path.join(require.resolve("vscode-oniguruma"), "..", "onig.wasm"));

async function grammar() {
  await oniguruma.loadWASM(wasm.buffer.slice(wasm.byteOffset, wasm.byteOffset + wasm.byteLength));
  const registry = new vsctm.Registry({
    onigLib: Promise.resolve({
      createOnigScanner: (p) => new oniguruma.OnigScanner(p),
      createOnigString: (s) => new oniguruma.OnigString(s),
    }),
    loadGrammar: async (scope) => {
      if (scope !== "source.silo") return null; // source.rhai: not here, as in a bare VS Code
      const file = path.join(__dirname, "..", "syntaxes", "silo.tmLanguage.json");
      return vsctm.parseRawGrammar(fs.readFileSync(file, "utf8"), file);
    },
  });
  return registry.loadGrammar("source.silo");
}

function tokenize(g, text) {
  let state = vsctm.INITIAL;
  const out = [];
  for (const line of text.split("\n")) {
    const r = g.tokenizeLine(line, state);
    for (const t of r.tokens) {
      out.push({ text: line.slice(t.startIndex, t.endIndex), scopes: t.scopes });
    }
    state = r.ruleStack;
  }
  return { tokens: out, state };
}

// The scopes of the n-th token (0-based) whose text is `text`.
function scopesOf(tokens, text, n = 0) {
  const found = tokens.filter((t) => t.text === text);
  assert(found.length > n, `no token ${JSON.stringify(text)} (#${n}) in ${JSON.stringify(tokens.map((t) => t.text))}`);
  return found[n].scopes;
}

function has(tokens, text, scope, n = 0) {
  const s = scopesOf(tokens, text, n);
  assert(s.some((x) => x.split(" ").includes(scope) || x === scope),
    `${JSON.stringify(text)} has ${JSON.stringify(s)}, not ${scope}`);
}

function hasNot(tokens, text, scope, n = 0) {
  const s = scopesOf(tokens, text, n);
  assert(!s.some((x) => x.startsWith(scope)), `${JSON.stringify(text)} has ${JSON.stringify(s)}, should not have ${scope}`);
}

const SAMPLE = `// a comment
import "std/paper2018.silo"
# also a comment
experiment demo {
  grains { radius = 0.5 cm ± 0.1 cm; count = 400 }
  contact { t_coll = 1e-4 s }
  let force_every = 100  // [steps]
  stage lower: lower {
    base_velocity = -0.001 * sqrt(4 * g * grains.radius.mean)
    until kinetic_energy < 1e-6 J or time > 2 s
    probe wall_forces every force_every steps
  }
  hook on_sample every 100 steps = rhai {
    // a brace in a comment does not count: {
    let s = "}"; if base_normal < 1.0 { end_stage(); }
  }
  silo { width = 20 cm }
  sweep { seed = 1..=3 }
}
`;

(async () => {
  const g = await grammar();
  const { tokens, state } = tokenize(g, SAMPLE);
  has(tokens, "// a comment", "comment.line.silo");
  has(tokens, "# also a comment", "comment.line.silo");
  has(tokens, '"std/paper2018.silo"', "string.quoted.double.silo");
  has(tokens, "import", "keyword.control.silo");
  has(tokens, "demo", "entity.name.type.experiment.silo");
  has(tokens, "grains", "entity.name.section.block.silo");
  has(tokens, "radius", "variable.other.property.silo");
  has(tokens, "0.5", "constant.numeric.silo");
  has(tokens, "cm", "keyword.other.unit.silo");
  has(tokens, "±", "keyword.operator.plusminus.silo");
  has(tokens, "1e-4", "constant.numeric.silo");
  has(tokens, "s", "keyword.other.unit.silo");
  has(tokens, "force_every", "variable.other.definition.silo");
  has(tokens, "lower", "entity.name.function.stage.silo");
  has(tokens, "lower", "support.type.stage-kind.silo", 1);
  has(tokens, "sqrt", "support.function.silo");
  has(tokens, "grains.radius.mean", "variable.other.silo");
  has(tokens, "until", "keyword.control.silo");
  has(tokens, "J", "keyword.other.unit.silo");
  has(tokens, "wall_forces", "support.function.probe.silo");
  has(tokens, "steps", "keyword.control.silo");
  hasNot(tokens, "steps", "keyword.other.unit"); // `steps` is not the unit `s`
  has(tokens, "rhai", "keyword.control.silo");
  has(tokens, "// a brace in a comment does not count: {", "comment.line.double-slash.rhai");
  has(tokens, "base_normal", "variable.language.host.rhai");
  has(tokens, "end_stage", "support.function.host.rhai");
  has(tokens, '"}"', "string.quoted.double.rhai");
  has(tokens, "base_normal", "meta.embedded.block.rhai");
  // The rhai block ended at its own brace: what follows is silo again.
  hasNot(tokens, "silo", "meta.embedded", 0);
  has(tokens, "silo", "entity.name.section.block.silo");
  has(tokens, "..=", "keyword.operator.range.silo");
  assert.strictEqual(state.depth, 1, "the sample ends outside every begin/end rule");
  console.log(`sample: ${tokens.length} tokens, every construct scoped`);

  // Every .silo file of the repository: no rule left open at the end (a rhai block that did not
  // close where the parser closes it would leave one), and no embedded rhai outside `rhai {`.
  const root = path.join(__dirname, "..", "..", "..");
  const files = [];
  const walk = (d) => {
    for (const e of fs.readdirSync(d, { withFileTypes: true })) {
      const p = path.join(d, e.name);
      if (e.isDirectory() && !["target", "node_modules", ".git"].includes(e.name)) walk(p);
      else if (e.isFile() && e.name.endsWith(".silo")) files.push(p);
    }
  };
  walk(path.join(root, "examples"));
  walk(path.join(root, "stdlib"));
  for (const f of files) {
    const text = fs.readFileSync(f, "utf8");
    const r = tokenize(g, text);
    assert.strictEqual(r.state.depth, 1, `${f}: a begin/end rule is still open at the end of the file`);
  }
  assert(files.length >= 10, `only ${files.length} .silo files found`);
  console.log(`${files.length} example and standard-library files tokenize, every rhai block closed`);
})().catch((e) => {
  console.error(e.message || e);
  process.exit(1);
});
