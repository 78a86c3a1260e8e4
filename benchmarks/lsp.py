"""Benchmark: how long the language server (`hitab lsp`) takes to show diagnostics after an edit.

Generates the library of benchmarks/validate_library.py (same generator, same seed) at two
sizes, about 2,000 and about 20,000 lines, starts `hitab lsp` over stdio as an editor does, opens
one file in the middle of the library, then makes ``--edits`` edits to it, one at a time (each
a different text, so nothing is answered from a cache: the file is re-parsed and the library
re-resolved and re-checked). For each edit it measures the wall time from sending
``textDocument/didChange`` to receiving that file's ``textDocument/publishDiagnostics``, which
includes the server's debounce (``hitab_dsl.lsp.server.DEBOUNCE``, 50 ms). It prints the
median and the spread, the debounce, and the time of the first check (the open, every file
parsed).

    .venv/bin/python benchmarks/lsp.py                 # both sizes, 15 edits each
    .venv/bin/python benchmarks/lsp.py --edits 30 --sizes 2000
    .venv/bin/python benchmarks/lsp.py --profile       # cProfile of one check in-process

Target (issue 24): within 200 ms for the 2,000-line library on the 2-core reference machine;
the 20,000-line one stays usable. Figures are printed, never asserted. Needs the test extra
(pytest-lsp's client): `bash tools/bootstrap.sh setup`.
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import io
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import validate_library  # noqa: E402  (the generator, beside this file)
from lsprotocol import types as t  # noqa: E402
from pygls.protocol import default_converter  # noqa: E402
from pytest_lsp import LanguageClient, client_capabilities  # noqa: E402
from pytest_lsp.client import DEFAULT_CLIENT_FEATURES, register_lsp_features  # noqa: E402

from hitab_dsl.lsp.server import DEBOUNCE  # noqa: E402

SERVER = [sys.executable, "-m", "hitab_dsl.cli.main", "lsp"]


def generate(folder: Path, lines: int) -> tuple[Path, int]:
    """A library of about ``lines`` lines in ``folder``; (the file to edit, lines written)."""
    # About 500 lines of world, controllers and layouts, then about 30.6 lines per HFA.
    hfas = max(10, round((lines - 500) / 30.6))
    validate_library.generate(folder, hfas=hfas, files=10)
    files = sorted(folder.glob("*.hfa"))
    total = sum(len(p.read_text(encoding="utf-8").splitlines()) for p in files)
    middle = [p for p in files if p.name.startswith("hfas")]
    return (middle[len(middle) // 2] if middle else files[0]), total


class Client(LanguageClient):
    """pytest-lsp's client, noting when each publication arrives and which version it checked
    (an empty diagnostics list is always the same object, so identity cannot tell them apart)."""

    def __init__(self) -> None:
        super().__init__(converter_factory=default_converter)
        self.arrived: dict[str, tuple[int | None, float]] = {}  # uri -> (version, time)


def make_client() -> Client:
    client = Client()

    def publish(client: Client, params: t.PublishDiagnosticsParams) -> None:
        client.diagnostics[params.uri] = params.diagnostics
        client.arrived[params.uri] = (params.version, time.perf_counter())

    register_lsp_features(client, {**DEFAULT_CLIENT_FEATURES,
                                   t.TEXT_DOCUMENT_PUBLISH_DIAGNOSTICS: publish})
    return client


async def wait_for(client: Client, uri: str, version: int, timeout: float = 120.0) -> float:
    """When diagnostics for ``version`` of ``uri`` arrived."""
    start = time.perf_counter()
    while client.arrived.get(uri, (None, 0.0))[0] != version:
        if time.perf_counter() - start > timeout:
            raise TimeoutError(f"no diagnostics for {uri} within {timeout} s")
        await asyncio.sleep(0.001)
    return client.arrived[uri][1]


async def measure(path: Path, edits: int) -> tuple[float, list[float], int]:
    client = make_client()
    await client.start_io(*SERVER)
    try:
        await client.initialize_session(t.InitializeParams(
            capabilities=client_capabilities("visual-studio-code"),
            root_uri=path.parent.as_uri()))
        uri, text = path.as_uri(), path.read_text(encoding="utf-8")
        sent = time.perf_counter()
        client.text_document_did_open(t.DidOpenTextDocumentParams(
            t.TextDocumentItem(uri=uri, language_id="hfa", version=1, text=text)))
        first = await wait_for(client, uri, 1) - sent
        errors = sum(d.severity == t.DiagnosticSeverity.Error for d in client.diagnostics[uri])
        times = []
        for number in range(edits):
            edited = text + f"// edit {number}\n"  # a new text each time: no cache can answer
            sent = time.perf_counter()
            client.text_document_did_change(t.DidChangeTextDocumentParams(
                text_document=t.VersionedTextDocumentIdentifier(version=number + 2, uri=uri),
                content_changes=[t.TextDocumentContentChangeWholeDocument(text=edited)]))
            times.append(await wait_for(client, uri, number + 2) - sent)
            await asyncio.sleep(0.02)  # let the other files' notifications drain
        await client.shutdown_session()
        return first, times, errors
    finally:
        await client.stop()


def profile(path: Path) -> str:
    """cProfile of one check after one edit, in this process (what a change costs)."""
    from hitab_dsl.lsp.workspace import Checker, absolute

    checker = Checker()
    text = path.read_text(encoding="utf-8")
    checker.check(absolute(path), {absolute(path): text})
    profiler = cProfile.Profile()
    profiler.enable()
    checker.check(absolute(path), {absolute(path): text + "// edit\n"})
    profiler.disable()
    out = io.StringIO()
    pstats.Stats(profiler, stream=out).sort_stats("cumulative").print_stats(20)
    return out.getvalue()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 20000],
                        help="library sizes in lines (about)")
    parser.add_argument("--edits", type=int, default=15)
    parser.add_argument("--profile", action="store_true")
    args = parser.parse_args(argv)
    print(f"debounce: {DEBOUNCE * 1000:.0f} ms (included in every figure below)")
    for size in args.sizes:
        with tempfile.TemporaryDirectory(prefix="hitab-lsp-bench-") as scratch:
            path, lines = generate(Path(scratch), size)
            first, times, errors = asyncio.run(measure(path, args.edits))
            times_ms = sorted(x * 1000 for x in times)
            print(f"{lines:,}-line library ({len(list(Path(scratch).glob('*.hfa')))} files), "
                  f"editing {path.name}: diagnostics after a change, median "
                  f"{statistics.median(times_ms):.0f} ms (min {times_ms[0]:.0f}, max "
                  f"{times_ms[-1]:.0f}, {len(times_ms)} edits); first check on open "
                  f"{first * 1000:.0f} ms; {errors} error(s) in the file")
            if args.profile:
                print(profile(path))
    return 0


if __name__ == "__main__":
    sys.exit(main())
