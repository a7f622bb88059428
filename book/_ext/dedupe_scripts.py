"""Drop duplicate ``<script>`` tags from every HTML page.

With Sphinx 7.4, an inline script added by an extension after the builder is initialised
(sphinx-thebe and sphinx-togglebutton do so in ``env-before-read-docs``/``config-inited``
handlers) is written twice into each page (once with filename None, once with "").
For sphinx-thebe's ``const THEBE_JS_URL = ...`` the second copy is a JavaScript
``SyntaxError`` ("Identifier 'THEBE_JS_URL' has already been declared") in every page's
console, which the browser check (tools/check_book.py) reports. This keeps the first of
identical script entries.
"""

from __future__ import annotations

from sphinx.application import Sphinx


def _key(script) -> tuple:
    # The two copies differ only in filename None vs "" (an inline script has no file).
    filename = getattr(script, "filename", str(script)) or ""
    attributes = getattr(script, "attributes", {}) or {}
    return (filename, tuple(sorted((k, str(v)) for k, v in attributes.items())))


def _html_page_context(app: Sphinx, pagename, templatename, context, doctree) -> None:
    scripts = context.get("script_files")
    if not scripts:
        return
    seen: set[tuple] = set()
    unique = []
    for script in scripts:
        key = _key(script)
        if key in seen:
            continue
        seen.add(key)
        unique.append(script)
    context["script_files"] = unique


def setup(app: Sphinx) -> dict:
    app.connect("html-page-context", _html_page_context, priority=900)
    return {"version": "1.0", "parallel_read_safe": True, "parallel_write_safe": True}
