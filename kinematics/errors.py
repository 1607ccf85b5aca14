"""The one error type for bad user input, shared by library, CLI and service.

It carries the JSON path of the offending field (``samples[3].pose``) so that the
CLI can print one line and the REST service can fill a problem document.
"""

from __future__ import annotations


class InputError(ValueError):
    """Bad input: names the field (JSON path), says what was expected and the unit.

    Attributes:
        field: JSON-path-like location, e.g. ``"samples[3].leg_lengths"``.
        message: what is wrong and what was expected.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)

    def __reduce__(self):
        # picklable across processes (worker pools re-raise it in the caller)
        return (type(self), (self.field, self.message))
