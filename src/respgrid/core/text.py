"""Names from files and bags, made safe to print.

A topic, frame or file name comes from data a user did not write: an ANSI escape in it could
clear the screen or fake an ``error:`` line. Every message that prints such a name passes it
through :func:`printable` first.
"""

from __future__ import annotations

import unicodedata

__all__ = ["printable"]


def printable(name: object) -> str:
    """``name`` as text with control characters escaped (``\\x1b``, ``\\n``, ``\\u202e``).

    Letters, digits, punctuation and spaces of any script are kept; every character of
    Unicode category ``C*`` (controls, format characters such as bidirectional overrides,
    unassigned) is written as its Python escape, so the text is one line that shows exactly
    what the name holds.

    Examples
    --------
    >>> printable("sonar")
    'sonar'
    >>> printable("/sonar\\x1b[2J\\nerror: fake")
    '/sonar\\\\x1b[2J\\\\nerror: fake'
    """
    text = str(name)
    if text.isprintable():
        return text
    out = []
    for ch in text:
        if ch == " " or unicodedata.category(ch)[0] not in ("C", "Z") or ch.isprintable():
            out.append(ch)
        else:
            out.append(ch.encode("unicode_escape").decode("ascii"))
    return "".join(out)
