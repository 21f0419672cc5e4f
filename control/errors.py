"""The root of foveate's exception hierarchy.

Every exception class foveate defines derives from :class:`FoveateError` and from the
builtin that fits it (``ValueError`` for a bad value, ``ConnectionError`` for a lost
device, ``KeyError`` for an unknown name, ...), so a caller may catch either. The
subclasses live next to the code that raises them; their names are unique across the
project. Plain builtins are raised only for a programming error in a call (a wrong array
shape, a negative horizon): those are bugs of the caller, not conditions to handle.
"""

from __future__ import annotations


class FoveateError(Exception):
    """Base class of every exception raised by foveate."""
