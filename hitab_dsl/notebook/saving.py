"""Save what a panel (or any training session) taught into a folder the user names.

``save_training(session, "out/my-goto")`` writes

- ``out/my-goto/<lib>/``: a copy of the session's library (its ``.hfa`` files, folder layout
  kept) with the trained HFA added — a file of its own for an agent HFA, beside the original
  in its controller block for a controller HFA — so the folder is a library that loads on its
  own and the trained HFA can at once become a state of the next HFA
  (``load_library("out/my-goto/forage")``);
- ``out/my-goto/traces/<hfa>.jsonl``: the examples, a JSON Lines trace that ``hitab traces
  check`` and ``hitab train`` read;
- ``out/my-goto/hitab-panel.json``: what was written, with each file's sha256.

The library the session was loaded from is never written: a folder inside it is refused. In
the named folder, a file is replaced only when it is one this function wrote there before
(its hash is in the manifest) or already holds exactly what would be written; anything else
is refused, naming the file, unless ``overwrite=True``. Every file is written atomically.

The trained HFA is named ``<Name>Trained`` unless the library already has that name (the
shipped libraries hold their own trained HFAs): then ``<Name>Trained2``, ``3``, ... A later
save into the same folder reuses the name the manifest recorded, so saving again replaces the
earlier result instead of adding another.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hitab_dsl.atomic import atomic_write
from hitab_dsl.learning import export
from hitab_dsl.model import load_library
from hitab_dsl.model import model as m
from hitab_dsl.reading import PANEL_BYTES, read_capped, read_text

MANIFEST = "hitab-panel.json"
MANIFEST_FORMAT = 1


class SaveRefused(ValueError):
    """Saving would write over something it must not (or into the library itself)."""


@dataclass(frozen=True)
class Saved:
    """What :func:`save_training` wrote."""

    folder: Path
    library: Path  # the library copy holding the trained HFA
    trace: Path
    hfa_file: Path  # the .hfa file the trained HFA is in
    name: str  # the trained HFA's qualified name
    examples: int

    def __str__(self) -> str:
        return (f"saved {self.name} ({self.examples} examples) to {self.hfa_file}; trace "
                f"{self.trace}")


def _sha(data: str | bytes) -> str:
    payload = data.encode("utf-8") if isinstance(data, str) else data
    return hashlib.sha256(payload).hexdigest()


def library_root(library: m.Library) -> Path:
    """The folder that holds every file of ``library`` (its common parent)."""
    folders = [str(Path(p).resolve().parent) for p in library.files]
    if not folders:
        raise SaveRefused("the library has no files to copy")
    return Path(os.path.commonpath(folders))


def _read_manifest(folder: Path) -> dict[str, Any]:
    path = folder / MANIFEST
    if not path.is_file():
        return {}
    try:
        data = json.loads(read_text(path, PANEL_BYTES))
    except (OSError, json.JSONDecodeError) as error:  # reading.UnreadableInput too
        raise SaveRefused(f"{path} is not a manifest this panel wrote ({error}); remove it or "
                          "save into another folder") from None
    if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
        raise SaveRefused(f"{path} is not a manifest this panel wrote; remove it or save into "
                          "another folder")
    return data


def _free_name(library: m.Library, plain: str) -> str:
    taken = {n.lower() for n in library.all_hfas()} | {h.name.lower() for h in
                                                       library.all_hfas().values()}
    taken |= {n.lower() for n in library.behaviors}
    base = f"{plain}Trained"
    if base.lower() not in taken:
        return base
    number = 2
    while f"{base}{number}".lower() in taken:
        number += 1
    return f"{base}{number}"


def _snake(name: str) -> str:
    out = []
    for index, char in enumerate(name):
        if char.isupper() and index and (not name[index - 1].isupper()):
            out.append("_")
        out.append(char.lower())
    return "".join(out)


def save_training(session: Any, folder: str | Path, *, name: str | None = None,
                  overwrite: bool = False) -> Saved:
    """Save ``session``'s examples and trained HFA into ``folder`` (see the module docstring).
    ``session`` is a :class:`~hitab_dsl.runtime.session.TrainingSession` (or a controller
    session). Learns what is pending first; raises TrainingError when there is nothing to
    learn, SaveRefused when a file may not be written, HitabError when the trained HFA would
    not load."""
    folder = Path(folder)
    library = session.library
    root = library_root(library)
    target_root = folder.resolve()
    if target_root == root or target_root.is_relative_to(root):
        raise SaveRefused(f"{folder} is inside the library folder {root}: the panel saves a "
                          "copy of the library with the trained HFA, never into the library "
                          "itself (to rewrite a shipped file, use session.save(..., "
                          "replace=True) or `hitab train --replace`)")
    if folder.exists() and not folder.is_dir():
        raise SaveRefused(f"{folder} exists and is not a folder")
    manifest = _read_manifest(folder) if folder.is_dir() else {}
    ours: dict[str, str] = dict(manifest.get("files", {}))
    hfa = session.hfa
    if manifest and manifest.get("hfa") not in (None, hfa.qualified) and not overwrite:
        raise SaveRefused(f"{folder} holds the training of `{manifest.get('hfa')}`, not "
                          f"`{hfa.qualified}`; save into another folder, or pass "
                          "overwrite=True")
    session.learn()  # raises TrainingError when nothing can be learned yet

    copy = folder / root.name
    writes: list[tuple[Path, str]] = []
    for path, text in sorted(library.files.items()):
        relative = Path(path).resolve().relative_to(root)
        writes.append((copy / relative, text))
    trace = folder / "traces" / f"{hfa.qualified.replace('.', '_')}.jsonl"

    def check(path: Path, new: str | None) -> None:
        if overwrite or not path.exists():
            return
        if not path.is_file():
            raise SaveRefused(f"{path} exists and is not a file; remove it or save into "
                              "another folder")
        current = _sha(read_capped(path, PANEL_BYTES))
        key = path.relative_to(folder).as_posix()
        if ours.get(key) == current or (new is not None and _sha(new) == current):
            return
        raise SaveRefused(f"{path} exists and was not written by an earlier save into this "
                          "folder; save into another folder, or pass overwrite=True to "
                          "replace it")

    for path, text in writes:
        check(path, text)
    check(trace, None)
    copied = {p.resolve() for p, _ in writes}
    if copy.is_dir() and not overwrite:
        for extra in sorted(copy.rglob("*.hfa")):
            key = extra.relative_to(folder).as_posix()
            if extra.resolve() not in copied and key not in ours:
                raise SaveRefused(f"{extra} is not part of the library and was not written by "
                                  "an earlier save; it would be loaded with the copy. Remove "
                                  "it, save into another folder, or pass overwrite=True")

    for path, text in writes:
        atomic_write(path, text, make_parents=True)
    trace.parent.mkdir(parents=True, exist_ok=True)
    session.write_trace(trace, overwrite=True)  # check() above decided it may be replaced
    copied_library = load_library(copy)
    if not copied_library.ok:
        raise SaveRefused(f"the copy of the library in {copy} does not load: "
                          f"{copied_library.errors[0].location()}: "
                          f"{copied_library.errors[0].message}")

    plain = manifest.get("name") if manifest.get("hfa") == hfa.qualified else None
    new_name = name or (plain.split(".")[-1] if plain else None) or _free_name(copied_library,
                                                                                hfa.name)
    options: dict[str, Any] = {"new_name": new_name, "traces": [session.trace_id()]}
    if session.substitute:
        options["substitute"] = session.substitute
    if hfa.scope is None:
        out = copy / f"{_snake(new_name)}.hfa"
        check(out, None)
        built = export.save_trained_hfa(copied_library, hfa.qualified, session.estimator, out,
                                        **options)
    else:  # a controller's HFA goes beside the original, in the copy's controller file
        built = export.save_trained_hfa(copied_library, hfa.qualified, session.estimator, None,
                                        **options)
    hfa_file = Path(built.path) if built.path is not None else copy
    qualified = f"{hfa.scope}.{built.name}" if hfa.scope else built.name

    files = {p.relative_to(folder).as_posix(): _sha(read_capped(p, PANEL_BYTES))
             for p in [*(p for p, _ in writes), trace, hfa_file] if p.is_file()}
    record = {"format": MANIFEST_FORMAT, "hfa": hfa.qualified, "name": qualified,
              "library": copy.relative_to(folder).as_posix(),
              "trace": trace.relative_to(folder).as_posix(),
              "hfa_file": hfa_file.relative_to(folder).as_posix(),
              "examples": len(session.examples), "files": files}
    atomic_write(folder / MANIFEST, json.dumps(record, indent=2, sort_keys=True) + "\n")
    return Saved(folder, copy, trace, hfa_file, qualified, len(session.examples))


__all__ = ["MANIFEST", "SaveRefused", "Saved", "library_root", "save_training"]
