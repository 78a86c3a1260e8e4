#!/usr/bin/env bash
# The project's one set-up script: everything a fresh Debian machine with Python 3.11 needs.
#
#   bash tools/bootstrap.sh demo        the main job, a few minutes: validate, compile and render every
#                                       library; run both worlds briefly (out/*.gif); retrain the forage
#                                       behaviors; a reduced experiment 1 with its report (out/exp1)
#   bash tools/bootstrap.sh test [ARGS] run the test suite (ARGS go to pytest unchanged)
#   bash tools/bootstrap.sh setup       only the set-up steps below
#   bash tools/bootstrap.sh lab         start JupyterLab on the notebooks (set-up first)
#   bash tools/bootstrap.sh bench [ARGS] install the benchmark extra (Mesa), run
#                                       benchmarks/engine.py (ARGS go to it)
#   bash tools/bootstrap.sh docs        build the documentation site into site/ (mkdocs --strict;
#                                       open site/index.html)
#
# Set-up, each step skipped when already done, so a re-run is fast:
#   1. Graphviz's `dot` (apt-get as root; otherwise a hint, and rendering falls back to DOT text)
#   2. .venv made with Python 3.11+
#   3. `pip install -e '.[test,notebook]'` (JupyterLab, jupyterlab-lsp and the widget stack
#      included; the test extra holds the docs extra, MkDocs, since the suite builds the site),
#      redone only when pyproject.toml or the JupyterLab extension it installs
#      (editors/jupyterlab) changed since the last install (their sha256 is kept in
#      .venv/.hitab-install-stamp)
#   4. for `test` and `setup`: Debian's chromium, which the browser test drives, and openssl,
#      which makes the TLS test's certificates (apt-get as root; otherwise a hint, and that
#      test fails saying so)
#   5. for `test` and `setup`: Debian's nodejs and npm, and the VS Code extension's npm
#      packages (`npm ci` in editors/vscode, from its package-lock.json; redone when the lock
#      changes), which its tests tokenize with and package with
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

VENV="$ROOT/.venv"
STAMP="$VENV/.hitab-install-stamp"

say() { printf '[bootstrap] %s\n' "$*" >&2; }
die() { printf '[bootstrap] error: %s\n' "$*" >&2; exit 1; }

usage() {
    # The comment block at the top of this file, up to its first line of code.
    awk 'NR > 1 && /^#/ { sub(/^# ?/, ""); print; next } NR > 1 { exit }' "${BASH_SOURCE[0]}" >&2
}

is_root() { [ "$(id -u)" -eq 0 ]; }

apt_updated=0
apt_install() {
    # apt_install PACKAGE...: quiet, non-interactive; `apt-get update` once per run.
    if [ "$apt_updated" -eq 0 ]; then
        say "apt-get update"
        DEBIAN_FRONTEND=noninteractive apt-get update -qq >/dev/null
        apt_updated=1
    fi
    say "apt-get install -y $*"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "$@" >/dev/null
}

ensure_dot() {
    if command -v dot >/dev/null 2>&1; then
        return
    fi
    if is_root && command -v apt-get >/dev/null 2>&1; then
        apt_install graphviz
        command -v dot >/dev/null 2>&1 || die "installed graphviz but \`dot\` is still not on PATH"
    else
        say "Graphviz \`dot\` not found; diagrams will be written as DOT text instead of SVG."
        say "  to draw them: sudo apt-get install graphviz   (or your system's graphviz package)"
    fi
}

# The interpreter for the venv: python3.11, else python3 if it is 3.11 or newer.
find_python() {
    local candidate
    for candidate in python3.11 python3; do
        if command -v "$candidate" >/dev/null 2>&1 &&
            "$candidate" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' \
                2>/dev/null; then
            echo "$candidate"
            return
        fi
    done
    die "Python 3.11 or newer is needed (found: $(python3 -V 2>&1 || echo 'no python3'))"
}

ensure_venv() {
    if [ -x "$VENV/bin/python" ] && "$VENV/bin/python" -c 'import sys' 2>/dev/null; then
        return
    fi
    local python
    python="$(find_python)"
    say "creating .venv with $("$python" -V 2>&1)"
    if ! "$python" -m venv "$VENV" 2>/dev/null; then
        # Debian's own Python ships venv/ensurepip in a separate package.
        rm -rf "$VENV"
        if is_root && command -v apt-get >/dev/null 2>&1; then
            local minor
            minor="$("$python" -c 'import sys; print(f"{sys.version_info[0]}.{sys.version_info[1]}")')"
            apt_install "python${minor}-venv" || apt_install python3-venv
            "$python" -m venv "$VENV"
        else
            die "'$python -m venv' failed; install your system's python3-venv package"
        fi
    fi
}

pyproject_hash() {
    # pyproject.toml and the files the install copies (the JupyterLab extension for .hfa):
    # a change to either installs again.
    "$VENV/bin/python" -c '
import hashlib, pathlib, sys
digest = hashlib.sha256()
for path in [pathlib.Path(sys.argv[1]), *sorted(pathlib.Path(sys.argv[2]).rglob("*"))]:
    if path.is_file():
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
print(digest.hexdigest())' "$ROOT/pyproject.toml" "$ROOT/editors/jupyterlab"
}

ensure_installed() {
    local want have=""
    want="$(pyproject_hash)"
    [ -f "$STAMP" ] && have="$(cat "$STAMP")"
    if [ "$want" = "$have" ] && [ -x "$VENV/bin/hitab" ]; then
        return
    fi
    if [ -z "$have" ]; then
        say "pip install -e '.[test,notebook]': the package, its tests' tools, JupyterLab (about a minute the first time)"
    else
        say "pip install -e '.[test,notebook]' (pyproject.toml changed since the last install)"
    fi
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -e "$ROOT[test,notebook]"
    printf '%s\n' "$want" >"$STAMP"
}

# ensure_debian PROGRAM PACKAGE WHAT: the Debian package a test needs (apt-get as root; else a
# hint, and WHAT fails saying so).
ensure_debian() {
    local program="$1" package="$2" what="$3"
    if [ -x "$program" ] || command -v "$program" >/dev/null 2>&1; then
        return
    fi
    if is_root && command -v apt-get >/dev/null 2>&1; then
        apt_install "$package" || say "apt-get could not install $package; $what will fail saying so"
    else
        say "$package not found ($program); $what will fail."
        say "  to install it: sudo apt-get install $package"
    fi
}

# The system browser the browser test drives (tests/test_browser.py); Playwright is told its
# path, so no browser is ever downloaded (HITAB_CHROMIUM: another Chromium binary).
CHROMIUM="${HITAB_CHROMIUM:-/usr/bin/chromium}"
ensure_chromium() { ensure_debian "$CHROMIUM" chromium "the browser test (tests/test_browser.py)"; }
# openssl makes the certificates of the TLS cluster test.
ensure_openssl() { ensure_debian openssl openssl "the TLS cluster test (tests/test_tls.py)"; }

# The VS Code extension's packages (its grammar's tokenizer, the language client, vsce), from
# its lock file; the stamp keeps the lock's sha256 so an unchanged lock costs nothing.
ensure_editor_packages() {
    local editor="$ROOT/editors/vscode" want
    ensure_debian node nodejs "the VS Code extension's tests (tests/test_vscode.py)"
    ensure_debian npm npm "the VS Code extension's tests (tests/test_vscode.py)"
    command -v npm >/dev/null 2>&1 || return 0
    want="$(sha256sum "$editor/package-lock.json" | cut -d' ' -f1)"
    if [ -d "$editor/node_modules" ] && [ "$(cat "$editor/node_modules/.hitab-stamp" 2>/dev/null)" = "$want" ]; then
        return
    fi
    say "npm ci in editors/vscode (the VS Code extension's packages)"
    (cd "$editor" && npm ci --no-audit --no-fund --loglevel=error >/dev/null) ||
        { say "npm ci failed in editors/vscode; the VS Code extension's tests will fail saying so"; return 0; }
    printf '%s\n' "$want" >"$editor/node_modules/.hitab-stamp"
}

setup() {
    ensure_dot
    ensure_venv
    ensure_installed
}

# ---- demo ---------------------------------------------------------------------------------

bundle_keys() {
    # bundle_keys BUNDLE SECTION: the names under "hfas" or "layouts", one a line, sorted.
    "$VENV/bin/python" -c '
import json, sys
with open(sys.argv[1], encoding="utf-8") as handle:
    names = json.load(handle).get(sys.argv[2]) or {}
print("\n".join(sorted(names)))
' "$1" "$2"
}

demo() {
    local hitab="$VENV/bin/hitab" out="$ROOT/out"
    [ -d library ] || die "no library/ folder in $ROOT"

    say "hitab validate library/"
    "$hitab" validate library/

    # Library folders: every directory under library/ that holds .hfa files of its own.
    local found
    found="$(find library -name '*.hfa' -type f -printf '%h\n' | LC_ALL=C sort -u)"
    [ -n "$found" ] || die "no .hfa files under library/"
    local -a libs
    mapfile -t libs <<<"$found"

    mkdir -p "$out"
    local -a summary=()
    local dir lib bundle names name count
    for dir in "${libs[@]}"; do
        lib="${dir#library/}"
        lib="${lib//\//_}"            # nested folders: library/a/b -> a_b
        bundle="$out/$lib.bundle.json"
        rm -rf "${out:?}/$lib"        # no stale diagrams of HFAs that are gone
        mkdir -p "$out/$lib"

        say "hitab compile $dir -o out/$lib.bundle.json"
        "$hitab" compile "$dir" -o "$bundle"
        [ -s "$bundle" ] || die "hitab compile exited 0 but wrote no bundle for $dir"

        # File names with `-` cannot clash with HFA names (names are letters, digits and _).
        say "hitab render $dir: uses-graph, HFAs, layouts -> out/$lib/"
        render "$dir" "$out/$lib/uses-graph.svg"
        count=1
        names="$(bundle_keys "$bundle" hfas)"
        while IFS= read -r name; do
            [ -n "$name" ] || continue
            render "$dir" "$out/$lib/$name.svg" --hfa "$name"
            count=$((count + 1))
        done <<<"$names"
        names="$(bundle_keys "$bundle" layouts)"
        while IFS= read -r name; do
            [ -n "$name" ] || continue
            render "$dir" "$out/$lib/layout-$name.svg" --layout "$name"
            count=$((count + 1))
        done <<<"$names"
        summary+=("out/$lib.bundle.json, and $count diagram(s) in out/$lib/")
    done

    # Both worlds of the paper, briefly: ten Level 1 groups foraging (section 5) and the robot
    # team under its controller (section 4), each printing its metric and drawing a GIF.
    if [ -f library/forage/worlds/exp1.toml ]; then
        # 3,000 steps, long enough to see boxes delivered (the first comes in near 1,800).
        say "hitab run library/forage/worlds/exp1.toml --layout Groups10x5 -> out/forage.gif"
        "$hitab" run library/forage/worlds/exp1.toml --library library/forage \
            --layout Groups10x5 --steps 3000 --every 15 --render "$out/forage.gif"
        summary+=("out/forage.gif: 50 agents under ten Level 1 controllers, 3,000 steps")
    fi
    if [ -f library/patrol/worlds/patrol.toml ]; then
        say "hitab run library/patrol/worlds/patrol.toml --layout FourRobotsUnderController -> out/patrol.gif"
        "$hitab" run library/patrol/worlds/patrol.toml --library library/patrol \
            --layout FourRobotsUnderController --steps 1000 --render "$out/patrol.gif"
        summary+=("out/patrol.gif: four robots under the patrol controller, 1,000 steps")
    fi

    # Retrain the forage behaviors from the shipped traces (agents bottom-up, then the two
    # controllers), in a copy of the library, and compare with the shipped trained files.
    if [ -d library/forage/traces ]; then
        retrain_forage "$out/retrained/forage"
        summary+=("out/retrained/forage: the forage library retrained from its shipped traces ($retrained)")
    fi

    # A reduced experiment 1 (10 runs x 10,000 steps per treatment) on the embedded Dask
    # cluster, with its figure and t-test table; the full reproduction is in docs/experiments.md.
    if [ -f library/forage/experiments/exp1.toml ]; then
        say "hitab experiment library/forage/experiments/exp1.toml --runs 10 --steps 10000 -> out/exp1"
        "$hitab" experiment library/forage/experiments/exp1.toml --runs 10 --steps 10000 \
            --out "$out/exp1" --fresh --report
        summary+=("out/exp1/: a reduced experiment 1 (10 runs x 10,000 steps): exp1.png, report.md")
        summary+=("the full reproduction (100 runs x 100,000 steps): docs/experiments.md, library/forage/experiments/results/")
    fi

    local svg dots
    svg="$(find "$out" -name '*.svg' -type f | wc -l)"
    dots="$(find "$out" -name '*.dot' -type f | wc -l)"
    echo
    echo "demo: ${#libs[@]} librar$([ "${#libs[@]}" -eq 1 ] && echo y || echo ies) validated; wrote"
    local line
    for line in "${summary[@]}"; do
        echo "  $line"
    done
    echo "  ($svg .svg and $dots .dot file(s) in out/ in all)"
}

retrain_forage() {
    # retrain_forage COPY: train the forage HFAs from library/forage/traces into a copy of the
    # library, in dependency order (as tools/make_trained_library.py does), then compare.
    local copy="$1" hitab="$VENV/bin/hitab" traces="$ROOT/library/forage/traces"
    rm -rf "$copy"
    mkdir -p "$(dirname "$copy")"
    cp -r library/forage "$copy"
    rm -rf "$copy/experiments"
    rm -f "$copy"/goto_trained.hfa "$copy"/wander_trained.hfa "$copy"/return_with_box_trained.hfa \
        "$copy"/forage_trained.hfa
    say "hitab train: Goto, Wander, ReturnWithBox, Forage, then the controllers -> ${copy#"$ROOT"/} (warnings in train.log)"
    exec 3>&2 2>"$copy/train.log"
    "$hitab" train "$copy" --hfa Goto --traces "$traces/goto.jsonl" \
        -o "$copy/goto_trained.hfa" --name GotoTrained >/dev/null
    "$hitab" train "$copy" --hfa Wander --traces "$traces/wander.jsonl" \
        -o "$copy/wander_trained.hfa" --name WanderTrained >/dev/null
    "$hitab" train "$copy" --hfa ReturnWithBox --traces "$traces/return_with_box.jsonl" \
        -o "$copy/return_with_box_trained.hfa" --name ReturnWithBoxTrained --use Goto=GotoTrained \
        >/dev/null
    "$hitab" train "$copy" --hfa Forage --traces "$traces/forage.jsonl" \
        -o "$copy/forage_trained.hfa" --name ForageTrained --use Wander=WanderTrained \
        --use ReturnWithBox=ReturnWithBoxTrained >/dev/null
    "$hitab" train "$copy" --hfa ForageL1.ControlForage --traces "$traces/control_forage_l1.jsonl" \
        --name ControlForageTrained >/dev/null
    "$hitab" train "$copy" --hfa ForageLN.ControlForage --traces "$traces/control_forage_ln.jsonl" \
        --name ControlForageTrained >/dev/null
    exec 2>&3 3>&-
    local file same=0 total=0
    for file in goto_trained.hfa wander_trained.hfa return_with_box_trained.hfa forage_trained.hfa \
        controllers.hfa; do
        total=$((total + 1))
        cmp -s "$copy/$file" "library/forage/$file" && same=$((same + 1))
    done
    retrained="$same of $total files identical to the shipped ones"
    say "retrained: $retrained"
}

render() {
    # render LIBRARY OUTPUT [OPTIONS...]: `hitab render`, then make sure it wrote something
    # (an .svg, or DOT text when `dot` is missing).
    local dir="$1" target="$2"
    shift 2
    rm -f "$target" "${target%.svg}.dot"
    "$VENV/bin/hitab" render "$dir" "$@" -o "$target"
    if [ ! -s "$target" ] && [ ! -s "${target%.svg}.dot" ]; then
        die "hitab render $dir${*:+ $*} -o ${target#"$ROOT"/} exited 0 but wrote nothing"
    fi
}

# ---- main ---------------------------------------------------------------------------------

command="${1:-}"
[ $# -gt 0 ] && shift
case "$command" in
    demo)
        setup
        demo
        ;;
    test)
        setup
        ensure_chromium
        ensure_openssl
        ensure_editor_packages
        exec "$VENV/bin/python" -m pytest "$@"
        ;;
    setup)
        setup
        ensure_chromium
        ensure_openssl
        ensure_editor_packages
        say "ready: $VENV"
        ;;
    bench)
        setup
        say "pip install -e '.[bench]' (Mesa, for the comparison)"
        "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check -e "$ROOT[bench]"
        exec "$VENV/bin/python" "$ROOT/benchmarks/engine.py" "$@"
        ;;
    docs)
        setup
        say "mkdocs build --strict -> site/ (open site/index.html)"
        NO_MKDOCS_2_WARNING=1 "$VENV/bin/python" -m mkdocs build --strict --clean \
            -f "$ROOT/mkdocs.yml" -d "$ROOT/site" "$@"
        say "site: $ROOT/site/index.html"
        ;;
    lab)
        setup
        say "JupyterLab on notebooks/ (Ctrl-C stops it)"
        exec "$VENV/bin/jupyter" lab --notebook-dir="$ROOT/notebooks" "$@"
        ;;
    -h | --help | help)
        usage
        ;;
    *)
        usage
        exit 2
        ;;
esac
