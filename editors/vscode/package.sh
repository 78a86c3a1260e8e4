#!/usr/bin/env bash
# Packages the VS Code extension into a .vsix: bash editors/vscode/package.sh [OUT_DIR]
# (default: the repository's out/). Needs node and npm; installs the extension's npm packages
# from its package-lock.json first (npm ci), so the .vsix holds the locked language client.
set -euo pipefail
HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
ROOT="$(cd "$HERE/../.." && pwd)"
OUT="${1:-$ROOT/out}"
command -v npm >/dev/null 2>&1 || {
    echo "package.sh: npm is not installed (Debian: apt-get install nodejs npm)" >&2; exit 1; }
mkdir -p "$OUT"
OUT="$(cd "$OUT" && pwd)"
cd "$HERE"
[ -d node_modules ] || npm ci --no-audit --no-fund --loglevel=error
cp "$ROOT/LICENSE" LICENSE  # vsce wants one beside package.json (git ignores this copy)
version="$(node -p 'require("./package.json").version')"
target="$OUT/hitab-hfa-$version.vsix"
npx --no-install vsce package --allow-missing-repository --out "$target" >/dev/null
echo "wrote $target"
