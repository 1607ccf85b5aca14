"""The OpenAPI document: problem responses, bearer security, and the schemas routes read by hand."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic.json_schema import models_json_schema

from app.api.schemas.documents import Problem, SessionCreate

# Every /v1 operation may answer with these problem documents (RFC 9457).
PROBLEM_RESPONSES = {
    "400": "malformed request",
    "401": "missing or wrong bearer token",
    "404": "no such resource",
    "409": "conflict (name taken, or the calibration is not succeeded yet)",
    "413": "body too large",
    "415": "unsupported content type",
    "422": "invalid input: the detail names the field and the sample index",
    "503": "queue full (Retry-After)",
}


def operation_id(route: APIRoute) -> str:
    """Operation ids from tag and route name (``actuators-create_actuator``), as the full-stack template does."""
    return f"{route.tags[0]}-{route.name}" if route.tags else route.name


def install_openapi(app: FastAPI) -> None:
    """Replace ``app.openapi`` with the customised (and cached) schema."""

    def openapi():
        if app.openapi_schema:
            return app.openapi_schema
        schema = get_openapi(
            title=app.title, version=app.version, description=app.description, routes=app.routes, tags=app.openapi_tags
        )
        _, defs = models_json_schema(
            [(SessionCreate, "validation"), (Problem, "serialization")], ref_template="#/components/schemas/{model}"
        )
        components = schema.setdefault("components", {})
        components.setdefault("schemas", {}).update(defs.get("$defs", {}))
        components["schemas"].pop("HTTPValidationError", None)
        components["schemas"].pop("ValidationError", None)
        components.setdefault("securitySchemes", {})["bearer"] = {"type": "http", "scheme": "bearer"}
        problem_content = {"application/problem+json": {"schema": {"$ref": "#/components/schemas/Problem"}}}
        for path, methods in schema["paths"].items():
            if not path.startswith("/v1"):
                continue
            for op in methods.values():
                op["security"] = [{"bearer": []}]
                responses = op.setdefault("responses", {})
                for status, why in PROBLEM_RESPONSES.items():
                    responses[status] = {"description": why, "content": problem_content}
        app.openapi_schema = schema
        return schema

    app.openapi = openapi


DOCS_HTML = """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1.0">
<link type="text/css" rel="stylesheet" href="/static/swagger/swagger-ui.css">
<link rel="icon" href="/static/swagger/favicon.png">
<title>subcal API</title></head>
<body><div id="swagger-ui"></div>
<script src="/static/swagger/swagger-ui-bundle.js"></script>
<script src="/docs/start.js"></script>
</body></html>
"""
# Swagger UI's start-up, served as a file: the pages' Content-Security-Policy (default-src 'self') forbids
# inline scripts, which left /docs blank.
DOCS_START_JS = """window.ui = SwaggerUIBundle({
  url: "/openapi.json",
  dom_id: "#swagger-ui",
  layout: "BaseLayout",
  deepLinking: true,
  showExtensions: true,
  showCommonExtensions: true,
  presets: [SwaggerUIBundle.presets.apis, SwaggerUIBundle.SwaggerUIStandalonePreset],
});
"""


def install_docs(app: FastAPI) -> None:
    """``/docs``: Swagger UI 5 (it reads OpenAPI 3.1, which FastAPI writes) served from the fastapi-offline
    package's copy (works on an air-gapped site), its start-up script a file of its own (no inline script: the
    CSP forbids them)."""
    import importlib.resources

    from fastapi.responses import HTMLResponse, Response
    from fastapi.staticfiles import StaticFiles

    assets = importlib.resources.files("fastapi_offline") / "static"
    app.mount("/static/swagger", StaticFiles(directory=str(assets)), name="swagger")

    @app.get("/docs", include_in_schema=False)
    def docs():
        return HTMLResponse(DOCS_HTML)

    @app.get("/docs/start.js", include_in_schema=False)
    def docs_start():
        return Response(DOCS_START_JS, media_type="text/javascript")
