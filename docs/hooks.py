"""mkdocs hooks of granmix's documentation: generated content, so the pages cannot go stale.

Markers in the pages (HTML comments, invisible elsewhere) are replaced at build time:

* ``<!-- help: CMD -->``: the output of ``granmix CMD --help``;
* ``<!-- readme: HEADING -->``: the README section under that heading (to the next heading
  of the same or a higher level), links to the repository's files made absolute text;
* ``<!-- include: FILE -->``: a file of the repository (BENCHMARKS.md);
* ``<!-- paper: figures -->`` / ``<!-- paper: table1 -->``: the figures and Table 1 that
  ``granmix paper`` writes during the build (into the site, under ``paper/``).

``GRANMIX_DOCS_FAST=1`` skips ``granmix paper`` (the paper page then says so); with
``GRANMIX_DOCS_EXECUTE=false`` the tutorials are converted but not executed either.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_PAPER: dict = {}


def _fast() -> bool:
    return os.environ.get("GRANMIX_DOCS_FAST", "") not in ("", "0", "false")


def _help(command: str) -> str:
    from granmix.cli import build_parser

    os.environ.setdefault("COLUMNS", "96")
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    text = sub.choices[command].format_help()
    return f"```text\n$ granmix {command} --help\n{text.rstrip()}\n```"


def _readme_section(heading: str, depth: int = 0) -> str:
    lines = (ROOT / "README.md").read_text().splitlines()
    try:
        start = next(i for i, ln in enumerate(lines) if ln.strip() == heading)
    except StopIteration:
        raise RuntimeError(f"README.md has no heading {heading!r}") from None
    level = len(heading) - len(heading.lstrip("#"))
    out = []
    for ln in lines[start + 1:]:
        m = re.match(r"^(#+) ", ln)
        if m and len(m.group(1)) <= level:
            break
        out.append(ln)
    text = "\n".join(out)
    # images and links into the repository: the docs folder's own copy, or plain text
    up = "../" * depth
    text = re.sub(r"!\[([^\]]*)\]\(docs/([^)]+)\)", rf"![\1]({up}\2)", text)
    return text


def on_pre_build(config):
    """Run ``granmix paper`` once per build, into a temporary folder."""
    from granmix.cli import main

    out = Path(tempfile.mkdtemp(prefix="granmix-docs-paper-"))
    _PAPER["dir"] = out
    if _fast():
        return
    args = ["paper", "--out", str(out), "--no-svg", "--quiet", "--no-checks"]
    buf = io.StringIO()
    with contextlib.redirect_stderr(buf):
        rc = main(args)
    if rc != 0:
        raise RuntimeError(f"granmix paper failed during the docs build: {buf.getvalue()}")


def on_post_build(config):
    """Remove the temporary folder of ``granmix paper`` (its files are in the site now)."""
    import shutil

    if _PAPER.get("dir") is not None:
        shutil.rmtree(_PAPER["dir"], ignore_errors=True)


def on_files(files, config):
    """Add the paper's figures to the site as generated files."""
    from mkdocs.structure.files import File

    for png in sorted(_PAPER["dir"].glob("*.png")):
        files.append(File.generated(config, f"paper/{png.name}", abs_src_path=str(png)))
    return files


def _paper_figures() -> str:
    from granmix.paper.McCoy_Madras_2005 import settings

    parts = []
    for key, spec in settings.FIGURES.items():
        png = _PAPER["dir"] / f"{key}.png"
        if not png.exists():
            continue
        what = "Extension" if spec.extension else "Figure"
        parts.append(f"### {what} {spec.number}\n\n![{what} {spec.number}](paper/{key}.png)\n")
    if _fast():
        return "*(A fast build (`GRANMIX_DOCS_FAST=1`) skips the figures; `make docs` draws them.)*"
    return "\n".join(parts)


def _typos() -> str:
    from granmix.paper.McCoy_Madras_2005 import settings

    def cell(text):
        return str(text).replace("|", "\\|")

    rows = ["| where | printed | corrected | why |", "|---|---|---|---|"]
    rows += ["| " + " | ".join(cell(v) for v in t) + " |" for t in settings.TYPOS]
    return "\n".join(rows)


def on_page_markdown(markdown, page, config, files):
    def repl(m):
        kind, arg = m.group(1), m.group(2).strip()
        if kind == "help":
            return _help(arg)
        if kind == "readme":
            return _readme_section(arg, page.file.src_uri.count("/"))
        if kind == "include":
            return (ROOT / arg).read_text()
        if kind == "paper" and arg == "figures":
            return _paper_figures()
        if kind == "paper" and arg == "typos":
            return _typos()
        if kind == "paper" and arg == "table1":
            if _fast():
                return "*(skipped in a fast build)*"
            text = (_PAPER["dir"] / "table1.md").read_text()
            return text.split("\n", 1)[1]  # its own title is this section's heading
        raise RuntimeError(f"{page.file.src_path}: unknown marker {m.group(0)}")

    return re.sub(r"<!--\s*(help|readme|include|paper):\s*(.*?)\s*-->", repl, markdown)


if str(ROOT / "src") not in sys.path:
    sys.path.insert(0, str(ROOT / "src"))
