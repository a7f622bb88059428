"""Number equations as the paper does: label ``eq-17`` shows as (17), ``eq-17-corrected`` as (17′).

Sphinx numbers labelled equations in order of appearance, so the paper's Eq. (20) would
show as whatever count the book has reached. This extension takes the number from the
label for the paper's equations; any other labelled equation (our own, e.g.
``eq-table3-field``) is numbered within its chapter as "<chapter>.<n>" (e.g. "06.1"), so it
can never be mistaken for one of the paper's. Needs ``math_numfig: false``.
"""

import re

from sphinx.domains.math import MathDomain

PAPER_LABEL = re.compile(r"^eq-(\d+)(-corrected)?$")
CHAPTER = re.compile(r"(?:^|/)([0-9]+[a-z]?|[A-Z][0-9]*)_")


def _number(domain, docname, labelid):
    match = PAPER_LABEL.match(labelid)
    if match:
        return match.group(1) + ("\u2032" if match.group(2) else "")
    own = [label for label, (doc, _) in domain.equations.items()
           if doc == docname and not PAPER_LABEL.match(label)]
    chapter = CHAPTER.search(docname)
    prefix = f"{chapter.group(1)}." if chapter else ""
    return f"{prefix}{own.index(labelid) + 1}"


def setup(app):
    original = MathDomain.note_equation

    def note_equation(self, docname, labelid, location=None):
        original(self, docname, labelid, location)
        self.equations[labelid] = (docname, _number(self, docname, labelid))

    MathDomain.note_equation = note_equation
    return {"parallel_read_safe": False, "parallel_write_safe": True}
