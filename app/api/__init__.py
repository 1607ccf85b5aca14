"""The ``/v1`` REST API: one router per resource (``routes``), their schemas (``schemas``), the
``Annotated`` dependencies (``deps``), problem documents and the OpenAPI customisation."""
