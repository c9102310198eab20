"""Whitespace-separated numbers of a text body, vectorised, stopping at the first bad token.

``np.fromstring(text, sep=" ")`` parses a whole body at C speed, but what it does at a token that is
not a number depends on numpy: up to 2.2 it warns and returns the numbers before it, from 2.3 on it
raises ValueError.  :func:`leading_floats` gives the readers one behaviour under both, so they can
name the bad line.
"""

from __future__ import annotations

import warnings

import numpy as np


def leading_floats(text: str) -> tuple[np.ndarray, bool]:
    """The numbers of ``text`` ((n,) float64) up to the first token that is not one, and whether
    every token was a number."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)
        try:
            return np.fromstring(text, dtype=np.float64, sep=" "), True
        except (DeprecationWarning, ValueError):
            pass
    values = []
    for token in text.split():          # only for a bad file: find where the numbers stop
        try:
            if "_" in token:            # float() reads "1_0" as 10; numpy and the file format do not
                raise ValueError(token)
            values.append(float(token))
        except ValueError:
            break
    return np.array(values, dtype=np.float64), False
