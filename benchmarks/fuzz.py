"""Fuzz every reader for longer than the suite does (tests/test_fuzz.py), and print what was
tried and found: inputs run, inputs a second, crashes (an exception other than the reader's
own located error), each saved for a regression case.

    python benchmarks/fuzz.py                       # every reader, 60 s each, mutations
    python benchmarks/fuzz.py --seconds 300 --only hfa trace
    python benchmarks/fuzz.py --engine atheris      # coverage-guided (pip install atheris)

Two engines over the same targets (tests/fuzzing.py):

- ``mutate`` (default, no extra package): random bytes, and the shipped files of the kind with
  random edits (bytes deleted, inserted, replaced; tokens of the format spliced in), from a
  fixed seed, so a run can be repeated;
- ``atheris``: libFuzzer's coverage-guided search, seeded with the same files, each target in
  its own process (libFuzzer ends the process it runs in); its final statistics are read back.

A crashing input is written to ``--crashes`` (default out/fuzz-crashes/) as ``<kind>-<sha>.bin``
with the exception beside it; the first line of each is printed. Exit code 1 when anything
crashed.
"""

from __future__ import annotations

import argparse
import hashlib
import random
import re
import subprocess
import sys
import time
import traceback
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "tests"))

from fuzzing import TARGETS, mutate, seeds  # noqa: E402  (the targets live with the tests)

TOKENS = [b"{", b"}", b"(", b")", b";", b"\"", b"//", b"/*", b"\n", b"\x00", b"\xff", b"hfa ",
          b"state ", b"start ", b"from ", b"any ", b"->", b"learned", b"if ", b"else",
          b"layout ", b"level ", b"over ", b"import ", b"[", b"]", b"=", b"[[boxes]]",
          b"[grid.world]", b"[mechanics]", b"1e309", b"-0", b"NaN", b"9" * 40, b"true",
          b"\"id\": 1", b"\"tick\": -1", b"PAR1", b"\xef\xbb\xbf", b"\\u0000"]


def _input(rng: random.Random, corpus: list[bytes]) -> bytes:
    if rng.random() < 0.2:
        return rng.randbytes(rng.randrange(400))
    edits = []
    for _ in range(rng.randrange(1, 8)):
        inserted = rng.choice(TOKENS) if rng.random() < 0.5 else rng.randbytes(rng.randrange(6))
        edits.append((rng.randrange(1 << 20), rng.randrange(9), inserted))
    return mutate(rng.choice(corpus), edits)


def run_mutate(kind: str, seconds: float, crashes: Path, seed: int) -> dict:
    target, corpus = TARGETS[kind], seeds(kind)
    rng = random.Random(f"{seed}-{kind}")
    tried, found = 0, []
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        data = _input(rng, corpus)
        tried += 1
        try:
            target(data)
        except Exception as error:  # a crash: what the fuzzer is for
            found.append(_save(kind, data, error, crashes))
    return {"kind": kind, "engine": "mutate", "tried": tried, "seconds": seconds,
            "crashes": found}


def _save(kind: str, data: bytes, error: BaseException, crashes: Path) -> str:
    crashes.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256(data).hexdigest()[:12]
    (crashes / f"{kind}-{digest}.bin").write_bytes(data)
    text = "".join(traceback.format_exception(error))
    (crashes / f"{kind}-{digest}.txt").write_text(text, encoding="utf-8")
    return f"{kind}-{digest}: {type(error).__name__}: {str(error).splitlines()[0][:100] if str(error) else ''}"


def run_atheris(kind: str, seconds: float, crashes: Path, seed: int) -> dict:
    """One target under libFuzzer, in a child process (it ends the process it runs in)."""
    corpus = crashes.parent / f"corpus-{kind}"
    corpus.mkdir(parents=True, exist_ok=True)
    for index, data in enumerate(seeds(kind)):
        (corpus / f"seed-{index}").write_bytes(data)
    crashes.mkdir(parents=True, exist_ok=True)
    result = subprocess.run(
        [sys.executable, __file__, "--child", kind, f"-max_total_time={int(seconds)}",
         f"-seed={seed}", "-print_final_stats=1", f"-artifact_prefix={crashes}/{kind}-",
         "-rss_limit_mb=4096", str(corpus)], capture_output=True, text=True)
    log = result.stdout + result.stderr
    tried = re.search(r"stat::number_of_executed_units:\s*(\d+)", log)
    coverage = re.findall(r"cov: (\d+)", log)
    found = [line for line in log.splitlines() if "Uncaught Python exception" in line
             or line.startswith(("Traceback", "==")) and "ERROR" in line]
    return {"kind": kind, "engine": "atheris", "tried": int(tried.group(1)) if tried else 0,
            "seconds": seconds, "coverage": int(coverage[-1]) if coverage else None,
            "crashes": found}


def _child(kind: str, argv: list[str]) -> None:
    import atheris

    target = TARGETS[kind]
    atheris.Setup([sys.argv[0], *argv], target)
    atheris.Fuzz()


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == "--child":
        _child(sys.argv[2], sys.argv[3:])
        return 0
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="per reader")
    parser.add_argument("--only", nargs="*", choices=sorted(TARGETS), default=None)
    parser.add_argument("--engine", choices=("mutate", "atheris"), default="mutate")
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--crashes", type=Path, default=Path("out/fuzz-crashes"))
    args = parser.parse_args()
    run = run_atheris if args.engine == "atheris" else run_mutate
    total = 0
    print(f"{'reader':12s} {'engine':8s} {'inputs':>10s} {'per s':>8s} {'crashes':>8s}")
    for kind in args.only or sorted(TARGETS):
        figures = run(kind, args.seconds, args.crashes, args.seed)
        rate = figures["tried"] / max(figures["seconds"], 1e-9)
        extra = f"  coverage {figures['coverage']}" if figures.get("coverage") else ""
        print(f"{kind:12s} {figures['engine']:8s} {figures['tried']:10,d} {rate:8.0f} "
              f"{len(figures['crashes']):8d}{extra}", flush=True)
        for line in sorted(set(figures["crashes"]))[:10]:
            print(f"    {line}")
        total += len(figures["crashes"])
    return 1 if total else 0


if __name__ == "__main__":
    sys.exit(main())
