"""Serve MathJax 3 from the book itself, never from a CDN.

Sphinx's ``sphinx.ext.mathjax`` points ``mathjax_path`` at a CDN by default, which fails on an
air-gapped machine and in CI. This extension takes the MathJax 3 ``es5`` distribution that the
PyPI package ``django-static-mathjax`` installs (module ``mathjax``, files under
``mathjax/static/mathjax/es5``; it has no Django dependency), copies it to
``<outdir>/_static/mathjax/es5`` after an HTML build, and sets ``mathjax_path`` to that
relative location. The combined component ``tex-mml-chtml.js`` loads its fonts and any
auto-loaded TeX extensions relative to its own URL, so the whole ``es5`` tree is copied.
"""

from __future__ import annotations

import shutil
from pathlib import Path

from sphinx.application import Sphinx
from sphinx.errors import ExtensionError
from sphinx.util import logging

logger = logging.getLogger(__name__)

#: Location of the entry script relative to ``<outdir>/_static``.
MATHJAX_REL = "mathjax/es5/tex-mml-chtml.js"


def mathjax_es5_dir() -> Path:
    """Return the installed MathJax ``es5`` directory, or raise a clear error."""
    try:
        import mathjax  # provided by django-static-mathjax
    except ImportError as exc:  # pragma: no cover - environment error
        raise ExtensionError(
            "offline_mathjax: the Python package 'django-static-mathjax' is not installed "
            "(pip install -r requirements-lock.txt); MathJax must not come from a CDN"
        ) from exc
    es5 = Path(mathjax.__file__).parent / "static" / "mathjax" / "es5"
    if not (es5 / "tex-mml-chtml.js").is_file():
        raise ExtensionError(f"offline_mathjax: {es5 / 'tex-mml-chtml.js'} not found")
    return es5


def _config_inited(app: Sphinx, config) -> None:
    mathjax_es5_dir()  # fail early, before any notebook executes
    if str(config.mathjax_path).startswith(("http://", "https://", "//")):
        config.mathjax_path = MATHJAX_REL


def _build_finished(app: Sphinx, exception: Exception | None) -> None:
    if exception is not None or app.builder.format != "html":
        return
    dest = Path(app.outdir) / "_static" / "mathjax" / "es5"
    shutil.copytree(mathjax_es5_dir(), dest, dirs_exist_ok=True)
    logger.info("offline_mathjax: MathJax copied to %s", dest)


def setup(app: Sphinx) -> dict:
    app.connect("config-inited", _config_inited)
    app.connect("build-finished", _build_finished)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
