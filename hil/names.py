"""Suggesting the valid name a user probably meant, for the one-line errors of every input file and option."""

from __future__ import annotations

import difflib
from collections.abc import Sequence


def did_you_mean(word: str, choices: Sequence[str], cutoff: float = 0.6) -> str:
    """`` (did you mean 'x'?)`` for the choice closest to ``word``, ``""`` when none is within ``cutoff``.

    Parameters
    ----------
    word : str
        What the user wrote.
    choices : sequence of str
        The valid names.
    cutoff : float
        Least similarity in [0, 1] (:func:`difflib.get_close_matches`); 0 always names the closest.
    """
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=cutoff)
    return f" (did you mean {close[0]!r}?)" if close else ""
