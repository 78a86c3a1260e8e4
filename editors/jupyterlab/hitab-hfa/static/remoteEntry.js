// The hitab-hfa JupyterLab extension, written by hand (no build step): a federated module
// container as JupyterLab loads one (a global `_JUPYTERLAB[name]` with `init(shareScope)` and
// `get(module)`), whose one plugin registers the HFA language (mime type text/x-hfa, files
// *.hfa, highlighting as a CodeMirror stream language) and the .hfa file type. jupyterlab-lsp
// then sends .hfa documents to the server whose spec claims text/x-hfa: hitab lsp
// (hitab_dsl/lsp/jupyter.py). JupyterLab's own packages come from the share scope it passes
// to init, so this file imports nothing.
var _JUPYTERLAB;
(function () {
  "use strict";

  var NAME = "hitab-hfa";
  var MIME = "text/x-hfa";
  // hitab_dsl/language/highlight.py's lists (tests/test_jupyterlab_lsp.py keeps them equal).
  var DECLARATIONS = ["format", "import", "world", "agent", "flag", "target", "behavior",
                      "feature", "hfa", "controller", "layout", "state"];
  var TYPES = ["boolean", "categorical", "continuous", "angle", "int", "float", "bool"];
  var CONSTANTS = ["true", "false"];
  var KEYWORDS = ["once", "raises", "within", "features", "start", "direct", "any", "from",
                  "learned", "provenance", "if", "else", "samples", "not", "and", "or", "in",
                  "raised", "over", "roots", "agents", "controllers", "level", "runs"];

  var shared = null;

  function newest(versions) {
    // The highest version JupyterLab shares (it shares one of each of these).
    return Object.keys(versions).sort(function (a, b) {
      var x = a.split(/[.+-]/).map(Number), y = b.split(/[.+-]/).map(Number);
      for (var i = 0; i < Math.max(x.length, y.length); i++) {
        if ((x[i] || 0) !== (y[i] || 0)) return (x[i] || 0) - (y[i] || 0);
      }
      return 0;
    }).pop();
  }

  function load(pkg) {
    var versions = shared && shared[pkg];
    if (!versions) {
      return Promise.reject(new Error(NAME + ": JupyterLab does not share " + pkg));
    }
    return Promise.resolve(versions[newest(versions)].get()).then(function (factory) {
      return factory();
    });
  }

  // The .hfa tokens, as hitab_dsl's Pygments lexer has them.
  var hfaStream = {
    name: "hfa",
    startState: function () { return { comment: false, declared: null }; },
    token: function (stream, state) {
      if (state.comment) {
        if (stream.skipTo("*/")) { stream.match("*/"); state.comment = false; }
        else { stream.skipToEnd(); }
        return "comment";
      }
      if (stream.eatSpace()) return null;
      if (stream.match("//")) { stream.skipToEnd(); return "comment"; }
      if (stream.match("/*")) { state.comment = true; return "comment"; }
      if (stream.match(/^"([^"\\]|\\.)*"?/)) return "string";
      if (stream.match(/^-?[0-9]+(\.[0-9]+)?([eE][+-]?[0-9]+)?\b/)) return "number";
      var word = stream.match(/^[A-Za-z_][A-Za-z0-9_]*/);
      if (word) {
        var text = word[0], after = state.declared;
        state.declared = null;
        if (DECLARATIONS.indexOf(text) >= 0) { state.declared = text; return "keyword"; }
        if (TYPES.indexOf(text) >= 0) return "typeName";
        if (CONSTANTS.indexOf(text) >= 0) return "atom";
        if (KEYWORDS.indexOf(text) >= 0) return "keyword";
        if (after === "state") return "labelName";
        if (after) return "def";
        return "variableName";
      }
      state.declared = null;
      if (stream.match(/^(->|<=|>=|==|!=|<|>|=|\|)/)) return "operator";
      if (stream.match(/^[{}()\[\];:,.]/)) return "punctuation";
      stream.next();
      return "invalid";
    },
    languageData: { commentTokens: { line: "//", block: { open: "/*", close: "*/" } } }
  };

  function extension() {
    return Promise.all([load("@jupyterlab/codemirror"), load("@codemirror/language")])
      .then(function (modules) {
        var codemirror = modules[0], language = modules[1];
        var plugin = {
          id: NAME + ":language",
          description: "The HFA language and file type (.hfa) for the editor and jupyterlab-lsp.",
          autoStart: true,
          requires: [codemirror.IEditorLanguageRegistry],
          activate: function (app, languages) {
            languages.addLanguage({
              name: "hfa",
              displayName: "HFA (HiTAB behaviors)",
              mime: MIME,
              extensions: ["hfa"],
              load: function () {
                return Promise.resolve(new language.LanguageSupport(
                  language.StreamLanguage.define(hfaStream)));
              }
            });
            app.docRegistry.addFileType({
              name: "hfa",
              displayName: "HFA (HiTAB behaviors)",
              extensions: [".hfa"],
              mimeTypes: [MIME],
              contentType: "file",
              fileFormat: "text"
            });
          }
        };
        return { __esModule: true, "default": [plugin] };
      });
  }

  _JUPYTERLAB = _JUPYTERLAB === undefined ? {} : _JUPYTERLAB;
  _JUPYTERLAB[NAME] = {
    init: function (scope) { shared = scope; },
    get: function (module) {
      if (module !== "./extension") {
        return Promise.reject(new Error('Module "' + module + '" does not exist in container.'));
      }
      return extension().then(function (exports) { return function () { return exports; }; });
    }
  };
})();
