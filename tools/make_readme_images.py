"""Draw the README's notebook-tour pictures into docs/images/.

- ``figure3-patrol.png``: the trained Patrol of library/patrol, as notebook 01 draws it
  (Figure 3 style, learned thresholds rounded);
- ``forage-world.png``: the foraging world of the first experiment after 1,500 steps of ten
  trained Level 1 groups (layout Groups10x5), agents coloured by state, with their sight;
- ``panel.png``: the demonstrator panel in JupyterLab, from the browser test's screenshot
  (out/test-artifacts/browser-panel.png: run ``bash tools/bootstrap.sh test
  tests/test_browser.py`` first), scaled down.

    .venv/bin/python tools/make_readme_images.py
"""

from __future__ import annotations

import io
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IMAGES = ROOT / "docs" / "images"
SCREENSHOT = ROOT / "out" / "test-artifacts" / "browser-panel.png"


def main() -> int:
    from PIL import Image

    from hitab_dsl.atomic import atomic_write
    from hitab_dsl.model import load_library
    from hitab_dsl.notebook import studies
    from hitab_dsl.notebook.diagram import Figure
    from hitab_dsl.viz.world_plot import draw_forage

    IMAGES.mkdir(parents=True, exist_ok=True)
    patrol = load_library(ROOT / "library" / "patrol")
    figure = Figure(patrol, "PatrolTrained")
    figure.dot.attr("graph", dpi="72")
    print(figure.save(IMAGES / "figure3-patrol.png"))

    forage = load_library(ROOT / "library" / "forage")
    _, frames = studies.record_run(forage, ROOT / "library" / "forage" / "worlds" / "exp1.toml",
                                   "Groups10x5", steps=1500, every=1500,
                                   substitute=studies.TRAINED_FORAGE)
    picture = draw_forage(frames[-1], rays=True)
    buffer = io.BytesIO()
    picture.savefig(buffer, format="png", dpi=70)
    atomic_write(IMAGES / "forage-world.png", buffer.getvalue())
    print(f"wrote {IMAGES / 'forage-world.png'}")

    if SCREENSHOT.is_file():
        shot = Image.open(SCREENSHOT)
        width = 820
        shot = shot.resize((width, round(shot.height * width / shot.width)), Image.LANCZOS)
        buffer = io.BytesIO()
        shot.convert("RGB").quantize(colors=128).save(buffer, format="PNG", optimize=True)
        atomic_write(IMAGES / "panel.png", buffer.getvalue())
        print(f"wrote {IMAGES / 'panel.png'}")
    else:
        print(f"no {SCREENSHOT}: run the browser test first to refresh panel.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
