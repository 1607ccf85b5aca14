"""The Result document's schemas for the OpenAPI description: the document's one definition is
:mod:`factors.result.schema`, which the readers of its blocks use too."""

from factors.result.schema import (
    GeometryPublic,
    RegistrationPublic,
    ResultPublic,
    ValidationPublic,
    ValidationRunPublic,
)

__all__ = ["GeometryPublic", "RegistrationPublic", "ResultPublic", "ValidationPublic", "ValidationRunPublic"]
