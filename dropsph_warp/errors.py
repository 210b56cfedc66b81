"""Exception types for problems in what the user gave us (scene files, command-line options).

The CLI reports any :class:`InputError` as one line, ``dropsph: error: <message>``, with exit code 2 and
no traceback, so messages must be complete on their own: say where (file, key), what was found and what
is allowed.  Everything else that goes wrong is a bug and keeps its traceback.
"""

from __future__ import annotations


class InputError(ValueError):
    """Invalid user input. ``str(err)`` is a single line suitable for showing to the user as is."""

    def __init__(self, message: str) -> None:
        # Messages are shown on one line; fold any line breaks that slipped in (e.g. from file names).
        super().__init__(" ".join(str(message).splitlines()))

    @property
    def message(self) -> str:
        return self.args[0]
