"""The documentation's inputs that the docs build does not check by itself cheaply.

``make docs`` executes every gallery example (a failing one fails the build); these tests keep
the gallery's layout and the README's animation in shape without running anything heavy.
"""

from __future__ import annotations

import ast
import re
from pathlib import Path

import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
GALLERY = ROOT / "examples" / "gallery"
EXAMPLES = sorted(GALLERY.glob("plot_*.py"))
README_GIF = ROOT / "docs" / "_static" / "track.gif"


def test_gallery_has_its_index_and_examples():
    assert (GALLERY / "README.rst").is_file()
    assert len(EXAMPLES) >= 6


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.name for p in EXAMPLES])
def test_example_opens_with_a_title(path):
    """sphinx-gallery takes an example's title from its docstring: a line underlined by '='."""
    assert re.fullmatch(r"plot_\d\d_[a-z0-9_]+\.py", path.name), path.name
    doc = ast.get_docstring(ast.parse(path.read_text(encoding="utf-8")))
    assert doc, f"{path.name} has no docstring"
    title, underline = doc.splitlines()[:2]
    assert title.strip() and set(underline.strip()) == {"="}
    assert len(underline.strip()) >= len(title.strip()), path.name


def test_readme_shows_the_animation():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "(docs/_static/track.gif)" in readme
    assert "make docs" in readme
    assert README_GIF.stat().st_size < 1.5e6
    with Image.open(README_GIF) as im:
        assert im.format == "GIF" and im.n_frames == 20
