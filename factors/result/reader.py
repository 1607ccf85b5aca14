"""Reading a typed block of a stored document through its schema: one ``from_dict`` for every block."""

from __future__ import annotations

from typing import Any, ClassVar

from factors.result.schema import Open, read_block


class ReadsBlock:
    """Mixin of a document's typed blocks (the Result's ``noise``, ``accuracy``, ...; the collimation model):
    :meth:`from_dict` validates the JSON block with the class's ``schema`` (:func:`factors.result.schema.read_block`:
    the field's path in every error) and builds the block from it with the class's own ``from_block``."""

    schema: ClassVar[type[Open]]
    where: ClassVar[str]  # the block's key in its document: the prefix of its fields' paths

    @classmethod
    def from_dict(cls, doc: Any, where: str | None = None):
        """The block of the JSON value ``doc`` (its fields' paths under ``where``, default the block's key).

        Raises:
            InputError: naming the field when the block is malformed.
        """
        where = cls.where if where is None else where
        return cls.from_block(read_block(cls.schema, doc, where), where)

    @classmethod
    def from_block(cls, block: Any, where: str):  # pragma: no cover - every block defines its own
        """The block of a validated ``schema`` instance (``where``: its fields' path prefix)."""
        raise NotImplementedError
