"""The CLI's user-facing error (imported by ``subcal --help``: nothing heavy here)."""

from __future__ import annotations


class DocumentError(Exception):
    """A user-facing error about one input document (one line, no traceback)."""

    def __init__(self, source: str, field: str, message: str):
        self.source, self.field, self.message = source, field, message
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {message}")
