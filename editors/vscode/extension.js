// The client: starts `hitab lsp` (the language server of hitab_dsl) for .hfa files and
// restarts it when the command setting changes. Everything the editor shows about a file,
// beyond colours, comes from the server, so it is the same as `hitab validate` says.
"use strict";

const vscode = require("vscode");
const { LanguageClient } = require("vscode-languageclient/node");

let client;

function serverOptions() {
  const command = vscode.workspace.getConfiguration("hitab").get("command") || ["hitab", "lsp"];
  const [program, ...args] = command;
  return { command: program, args };
}

async function start(context) {
  client = new LanguageClient("hitab", "HiTAB language server", serverOptions(), {
    documentSelector: [{ language: "hfa" }],
    synchronize: { fileEvents: vscode.workspace.createFileSystemWatcher("**/*.hfa") },
  });
  try {
    await client.start();
  } catch (error) {
    const command = vscode.workspace.getConfiguration("hitab").get("command");
    vscode.window.showErrorMessage(
      `HiTAB: could not start the language server (${JSON.stringify(command)}): ${error.message}. ` +
      "Install hitab_dsl with its lsp extra (pip install 'hitab_dsl[lsp]') and set hitab.command " +
      "to that environment's hitab.");
  }
  context.subscriptions.push({ dispose: () => client && client.stop() });
}

async function activate(context) {
  await start(context);
  context.subscriptions.push(vscode.workspace.onDidChangeConfiguration(async (event) => {
    if (event.affectsConfiguration("hitab.command")) {
      if (client) {
        await client.stop();
      }
      await start(context);
    }
  }));
}

function deactivate() {
  return client ? client.stop() : undefined;
}

module.exports = { activate, deactivate };
