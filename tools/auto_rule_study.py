#!/usr/bin/env python3
"""Could another model-choice rule meet issue 10's 2 % target on short stretches?
``tools/auto_rule_study.py`` (about 3 minutes; not part of any build).

Chapter 07a2 judges ``fit_ellipsoid(method="auto")`` on 40 random stretches of 30-120
samples of each real recording (the chapter's seed and draws): held out on 5 contiguous
blocks, against the best of the three full fits (paper, Li-Griffiths, ml) on the same
blocks. This script puts three other rules beside ``auto`` and ``ml``, each judged the same
way (nested: a rule chooses inside each training set, never seeing the held-out block):

* ``best-full``: the full fit whose own held-out error on the training set is lowest, a
  reduced model (diagonal, sphere) only if better by ``AUTO_MARGIN``;
* ``best-full, no reduced``: the same without the reduced models;
* ``best-full, margin 0``: the reduced models without a margin.

It prints, per recording and rule, the share of stretches within 2 % of the best full fit
(where both answered), the median and worst ratio, and the stretches where the rule gave no
answer although a full fit did.
"""

import sys
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from projmag import ellipsoid, real_data  # noqa: E402
from projmag.errors import CalibrationError, CalibrationWarning  # noqa: E402

FULL = ("paper", "li-griffiths", "ml")
REDUCED = ("diagonal", "sphere")


def quiet_fit(samples, method):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CalibrationWarning)
        return ellipsoid.fit_ellipsoid(samples, method)


def best_full_rule(reduced=REDUCED, margin=ellipsoid.AUTO_MARGIN):
    """A rule as ``auto``, but choosing among all three full fits by held-out error."""
    def fit(samples):
        k = ellipsoid._n_folds(len(samples), ellipsoid.AUTO_FOLDS)
        if k < 2:
            raise CalibrationError("too few samples")
        score = {m: ellipsoid._held_out(samples, lambda s, m=m: quiet_fit(s, m), k)
                 for m in (*FULL, *reduced)}
        choice = min(FULL, key=score.get)
        small = min(reduced, key=score.get) if reduced else None
        if small is not None and score[small] < (1 - margin) * score[choice]:
            choice = small
        for method in [choice, *sorted(score, key=score.get)]:
            if np.isfinite(score[method]):
                try:
                    result = quiet_fit(samples, method)
                except CalibrationError:
                    continue
                if result.converged:
                    return result
        raise CalibrationError("no candidate fits")
    return fit


RULES = {"best-full": best_full_rule(), "best-full, no reduced": best_full_rule(()),
         "best-full, margin 0": best_full_rule(margin=0.0)}


def main():
    rng = np.random.default_rng(2021)  # chapter 07a2's seed and order of draws
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name in sorted(real_data.RECORDINGS):
            y_all = real_data.load(name)
            rows = []
            for _ in range(40):
                n = int(rng.integers(30, 121))
                start = int(rng.integers(0, len(y_all) - n))
                y = y_all[start:start + n]
                e = {m: ellipsoid.held_out_error(y, m) for m in (*FULL, "auto")}
                for rule, fit in RULES.items():
                    try:
                        e[rule] = ellipsoid._held_out(y, fit, ellipsoid.AUTO_FOLDS)
                    except CalibrationError:
                        e[rule] = np.inf
                rows.append(e)
            best = np.array([min(r[m] for m in FULL) for r in rows])
            print(name)
            for rule in ("auto", "ml", *RULES):
                v = np.array([r[rule] for r in rows])
                both = np.isfinite(best) & np.isfinite(v)
                silent = int((np.isfinite(best) & ~np.isfinite(v)).sum())
                if not both.any():
                    print(f"  {rule:22s} no stretch where both answered; no answer on {silent}")
                    continue
                ratio = v[both] / best[both]
                print(f"  {rule:22s} both answered {both.sum():2d}: within 2 % "
                      f"{np.mean(ratio <= 1.02):.2f}, median {np.median(ratio):.3f}, worst "
                      f"{ratio.max():.2f}; no answer where a full fit answered: {silent}")


if __name__ == "__main__":
    main()
