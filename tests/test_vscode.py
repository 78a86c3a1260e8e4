"""The VS Code extension (editors/vscode): its TextMate grammar tokenizes every shipped .hfa
file with nothing left over, its keywords are the language's, its client starts `hitab lsp`
(or the configured command), and the packaging script writes a .vsix that holds it all.

The grammar is run as VS Code runs it: vscode-textmate over the Oniguruma expressions
(vscode-oniguruma), with node. Both come from the extension's package-lock.json, installed by
`bash tools/bootstrap.sh test` (npm ci in editors/vscode); without node or them the tests fail
saying how to install them, never skip."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import zipfile
from pathlib import Path

import pytest

from hitab_dsl.language.highlight import reserved_words

ROOT = Path(__file__).resolve().parents[1]
EDITOR = ROOT / "editors" / "vscode"
GRAMMAR = EDITOR / "syntaxes" / "hfa.tmLanguage.json"
SHIPPED = sorted((ROOT / "library").rglob("*.hfa"))


def node() -> str:
    found = shutil.which("node")
    if found is None:
        pytest.fail("node is not installed: the VS Code extension's tests run its grammar with "
                    "node. Run `bash tools/bootstrap.sh setup` as root, or "
                    "`apt-get install nodejs npm`.", pytrace=False)
    if not (EDITOR / "node_modules" / "vscode-textmate").is_dir():
        pytest.fail("editors/vscode has no node_modules: run `bash tools/bootstrap.sh setup` "
                    "(or `npm ci` in editors/vscode).", pytrace=False)
    return found


def tokenize(*files: Path) -> dict:
    done = subprocess.run([node(), str(EDITOR / "test" / "tokenize.js"), *map(str, files)],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout)


def test_the_grammar_tokenizes_every_shipped_library_file_with_nothing_unknown() -> None:
    assert len(SHIPPED) >= 15
    result = tokenize(*SHIPPED)
    assert len(result) == len(SHIPPED)
    for file, found in result.items():
        assert found["invalid"] == [], f"{file}: {found['invalid'][:5]}"
        scopes = found["scopes"]
        for scope in ("keyword.declaration.hfa", "punctuation.hfa"):
            assert scopes.get(scope, 0) > 0, (file, scope, scopes)
    every = {scope for found in result.values() for scope in found["scopes"]}
    assert {"comment.line.double-slash.hfa", "entity.name.type.hfa", "entity.name.label.hfa",
            "keyword.control.hfa", "constant.numeric.hfa", "string.quoted.double.hfa",
            "keyword.operator.hfa", "storage.type.hfa", "variable.other.hfa"} <= every


def test_what_no_rule_knows_is_marked_invalid(tmp_path: Path) -> None:
    """The check above can fail: a character the language has no use for is invalid.illegal,
    and a block comment or a string does not swallow the rest of the file."""
    path = tmp_path / "odd.hfa"
    path.write_text('hfa A { start state S: Forward; } @ $\n/* a\n comment */ import "x.hfa";\n')
    found = tokenize(path)[str(path)]
    assert [text for _, _, text in found["invalid"]] == ["@", "$"]
    assert [line for line, _, _ in found["invalid"]] == [1, 1]
    assert found["scopes"]["comment.block.hfa"] >= 2 and found["scopes"]["string.quoted.double.hfa"]


def test_the_grammars_keywords_are_the_languages() -> None:
    grammar = json.loads(GRAMMAR.read_text(encoding="utf-8"))
    words: set[str] = set()
    for rule in grammar["repository"]["main"]["patterns"]:
        alternatives = re.fullmatch(r"\\b\(\?:([a-z|]+)\)\\b", rule.get("match", ""))
        if alternatives:
            words |= set(alternatives.group(1).split("|"))
    assert words == set(reserved_words())


def test_the_client_starts_hitab_lsp_and_restarts_it_when_the_command_changes() -> None:
    def activate(*setting) -> dict:
        done = subprocess.run([node(), str(EDITOR / "test" / "activate.js"), *setting],
                              capture_output=True, text=True, timeout=60, check=False)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout)

    default = activate()
    assert [c["server"] for c in default["clients"]] == [{"command": "hitab", "args": ["lsp"]}] * 2
    assert default["clients"][0]["selector"] == [{"language": "hfa"}]
    assert default["stopped"] == 1 and "error" not in default  # stopped, then started again
    chosen = activate(json.dumps(["/x/.venv/bin/hitab", "lsp", "--stdio"]))
    assert chosen["clients"][0]["server"] == {"command": "/x/.venv/bin/hitab",
                                              "args": ["lsp", "--stdio"]}
    manifest = json.loads((EDITOR / "package.json").read_text(encoding="utf-8"))
    assert manifest["contributes"]["configuration"]["properties"]["hitab.command"]["default"] \
        == ["hitab", "lsp"]


def test_the_script_packages_a_vsix_with_the_grammar_and_the_client(tmp_path: Path) -> None:
    node()
    done = subprocess.run(["bash", str(EDITOR / "package.sh"), str(tmp_path)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    manifest = json.loads((EDITOR / "package.json").read_text(encoding="utf-8"))
    vsix = tmp_path / f"hitab-hfa-{manifest['version']}.vsix"
    assert done.stdout.strip() == f"wrote {vsix}"
    with zipfile.ZipFile(vsix) as archive:
        names = set(archive.namelist())
        assert {"extension.vsixmanifest", "extension/package.json", "extension/extension.js",
                "extension/syntaxes/hfa.tmLanguage.json",
                "extension/language-configuration.json"} <= names
        assert "extension/node_modules/vscode-languageclient/node.js" in names
        assert not any(name.startswith(("extension/test/", "extension/node_modules/vscode-textmate"))
                       for name in names)  # the tests' tools stay out
        assert archive.read("extension/syntaxes/hfa.tmLanguage.json") == GRAMMAR.read_bytes()
        described = archive.read("extension.vsixmanifest").decode("utf-8")
    assert 'Id="hitab-hfa"' in described and manifest["version"] in described
