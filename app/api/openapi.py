"""The OpenAPI document: problem responses, bearer security, and the schemas routes read by hand."""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic.json_schema import models_json_schema

from app.schemas import Problem, SessionCreate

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


def install_docs(app: FastAPI) -> None:
    """``/docs``: Swagger UI served from the swagger-ui-bundle package (works on an air-gapped site)."""
    from fastapi.openapi.docs import get_swagger_ui_html
    from fastapi.staticfiles import StaticFiles
    from swagger_ui_bundle import swagger_ui_path

    app.mount("/static/swagger", StaticFiles(directory=swagger_ui_path), name="swagger")

    @app.get("/docs", include_in_schema=False)
    def docs():
        return get_swagger_ui_html(
            openapi_url="/openapi.json",
            title="subcal API",
            swagger_js_url="/static/swagger/swagger-ui-bundle.js",
            swagger_css_url="/static/swagger/swagger-ui.css",
            swagger_favicon_url="/static/swagger/favicon-32x32.png",
        )
