// Loads extension.js as VS Code would, with the vscode API and the language client stubbed,
// and prints what it asked for (JSON): the server command it starts (from the hitab.command
// setting, given as argv[2] in JSON, or its default), the documents it serves, and whether a
// change of that setting restarts the server.
"use strict";

const Module = require("module");
const path = require("path");

const setting = process.argv[2] ? JSON.parse(process.argv[2]) : undefined;
const seen = { clients: [], stopped: 0 };
let onConfiguration;

class LanguageClient {
  constructor(id, name, server, client) {
    seen.clients.push({ id, name, server, selector: client.documentSelector });
  }
  start() { return Promise.resolve(); }
  stop() { seen.stopped += 1; return Promise.resolve(); }
}

const vscode = {
  workspace: {
    getConfiguration: () => ({ get: (key) => (key === "command" ? setting : undefined) }),
    createFileSystemWatcher: (glob) => ({ glob }),
    onDidChangeConfiguration: (listener) => { onConfiguration = listener; return { dispose() {} }; },
  },
  window: { showErrorMessage: (message) => { seen.error = message; } },
};

const load = Module._load;
Module._load = function (request, parent, isMain) {
  if (request === "vscode") return vscode;
  if (request === "vscode-languageclient/node") return { LanguageClient };
  return load.call(this, request, parent, isMain);
};

(async () => {
  const extension = require(path.resolve(__dirname, "..", "extension.js"));
  const context = { subscriptions: [] };
  await extension.activate(context);
  await onConfiguration({ affectsConfiguration: (key) => key === "hitab.command" });
  process.stdout.write(JSON.stringify(seen) + "\n");
})().catch((error) => {
  process.stderr.write(`activate.js: ${error.stack || error}\n`);
  process.exit(1);
});
