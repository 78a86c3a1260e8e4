// Tokenizes .hfa files with the extension's TextMate grammar, as VS Code does (vscode-textmate
// over the Oniguruma regular expressions VS Code uses), and prints one JSON object: per file,
// how many tokens each scope got and every token scoped invalid.illegal (line, column, text).
// Usage: node test/tokenize.js FILE... (tests/test_vscode.py runs it on the shipped libraries).
"use strict";

const fs = require("fs");
const path = require("path");
const oniguruma = require("vscode-oniguruma");
const textmate = require("vscode-textmate");

const HERE = path.resolve(__dirname, "..");
const GRAMMAR = path.join(HERE, "syntaxes", "hfa.tmLanguage.json");

async function main(files) {
  const wasm = fs.readFileSync(path.join(path.dirname(require.resolve("vscode-oniguruma")),
                                         "onig.wasm"));
  await oniguruma.loadWASM(wasm.buffer.slice(wasm.byteOffset, wasm.byteOffset + wasm.byteLength));
  const registry = new textmate.Registry({
    onigLib: Promise.resolve({
      createOnigScanner: (patterns) => new oniguruma.OnigScanner(patterns),
      createOnigString: (text) => new oniguruma.OnigString(text),
    }),
    loadGrammar: async (scopeName) => scopeName === "source.hfa"
      ? textmate.parseRawGrammar(fs.readFileSync(GRAMMAR, "utf8"), GRAMMAR) : null,
  });
  const grammar = await registry.loadGrammar("source.hfa");
  const out = {};
  for (const file of files) {
    const lines = fs.readFileSync(file, "utf8").split(/\r?\n/);
    const scopes = {};
    const invalid = [];
    let state = textmate.INITIAL;
    lines.forEach((line, index) => {
      const result = grammar.tokenizeLine(line, state);
      for (const token of result.tokens) {
        const scope = token.scopes[token.scopes.length - 1];
        scopes[scope] = (scopes[scope] || 0) + 1;
        if (token.scopes.some((s) => s.startsWith("invalid"))) {
          invalid.push([index + 1, token.startIndex + 1, line.slice(token.startIndex, token.endIndex)]);
        }
      }
      state = result.ruleStack;
    });
    out[file] = { scopes, invalid };
  }
  process.stdout.write(JSON.stringify(out) + "\n");
}

main(process.argv.slice(2)).catch((error) => {
  process.stderr.write(`tokenize.js: ${error.stack || error}\n`);
  process.exit(1);
});
