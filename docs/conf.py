"""Sphinx configuration of the smcmc documentation (``make docs``).

The build imports the package from this checkout's ``src`` (whatever is installed), executes
every gallery example (``examples/gallery``; a failing one fails the build) and writes two
generated pages' inputs before reading the sources: the command-line help of every subcommand
and the method options table, both from the code, so that they cannot drift from it.
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path.insert(0, str(ROOT / "src"))
# argparse wraps --help to the terminal's width; the generated pages must not depend on it.
os.environ["COLUMNS"] = "100"

import smcmc  # noqa: E402

project = "smcmc"
author = "the smcmc developers"
copyright = "the smcmc developers"
release = smcmc.__version__
version = release

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.mathjax",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
]

templates_path = ["_templates"]
exclude_patterns = ["_build", "_generated", "**.ipynb_checkpoints"]
html_theme = "pydata_sphinx_theme"
html_static_path = ["_static"]
html_title = f"smcmc {release}"
html_theme_options = {
    "show_toc_level": 2,
    "navigation_with_keys": False,
    "secondary_sidebar_items": ["page-toc"],
}
html_sidebars = {"**": ["sidebar-nav-bs"]}
html_show_sourcelink = False

# Docstrings are numpydoc; the classes' Attributes sections list their fields, so the member
# tables numpydoc would add again (and their stub pages) are left out.
autosummary_generate = True
autodoc_typehints = "none"
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
# The house style writes "Returns ... Path" and one-line helper docstrings; numpydoc's own
# validation of every docstring is not part of the build.
numpydoc_validation_checks: set[str] = set()

sphinx_gallery_conf = {
    "examples_dirs": [str(ROOT / "examples" / "gallery")],
    "gallery_dirs": [str(DOCS / "auto_examples")],
    # Every file whose name starts with plot_ runs, in file-name order (plot_01_..., ...).
    "filename_pattern": r"/plot_",
    "within_subsection_order": "FileNameSortKey",
    "abort_on_example_error": True,
    "download_all_examples": False,
    "remove_config_comments": True,
    "reset_modules": ("matplotlib",),
    "show_memory": False,
    "min_reported_time": 1,
}


def _cli_help() -> None:
    """``smcmc --help`` and ``smcmc COMMAND --help`` of every subcommand, as text files, and a
    section per subcommand (``cli-commands.rst``), so that a new subcommand appears by itself."""
    from smcmc import cli

    out = DOCS / "_generated"
    out.mkdir(exist_ok=True)
    parser = cli.build_parser()
    _write(out / "cli-smcmc.txt", parser.format_help())
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    sections = []
    for name, p in sub.choices.items():
        _write(out / f"cli-{name}.txt", p.format_help())
        title = f"smcmc {name}"
        sections += [title, "-" * len(title), "", p.description or "", "",
                     f".. literalinclude:: /_generated/cli-{name}.txt", "   :language: text", ""]
    _write(out / "cli-commands.rst", "\n".join(sections))


_PIPE = re.compile(r"(?<!\\)\|")


def _options_table() -> None:
    """The README's method options table (Markdown, from the methods' declarations) as an RST
    list table."""
    from smcmc.filters import options_table

    rows = []
    for line in options_table().splitlines():
        if not line.startswith("|") or set(line) <= set("|-"):
            continue
        rows.append([_rst_cell(c.strip()) for c in _PIPE.split(line)[1:-1]])
    head, body = rows[0], rows[1:]
    lines = [".. list-table::", "   :header-rows: 1", "   :widths: 10 14 16 10 50", ""]
    for row in (head, *body):
        lines.append("   * - " + (row[0] or " "))
        lines.extend("     - " + (c or " ") for c in row[1:])
    _write(DOCS / "_generated" / "options-table.rst", "\n".join(lines) + "\n")


def _rst_cell(text: str) -> str:
    """A Markdown cell as RST: code spans as literals; outside them ``*`` escaped (``\\|``,
    escaped already, means the same in both)."""
    parts = re.split(r"(`[^`]+`)", text)
    return "".join(
        f"`{p}`" if p.startswith("`") else p.replace("*", "\\*") for p in parts
    )


def _write(path: Path, text: str) -> None:
    # Rewrite only on change, so that Sphinx does not rebuild pages for nothing.
    if not path.exists() or path.read_text() != text:
        path.write_text(text)


_cli_help()
_options_table()
