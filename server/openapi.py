"""What the OpenAPI document says about failures: every error body is `{"detail": "..."}` (FastAPI's
request validation puts a list of problems in `detail`; some errors add fields, like a static check's
`violations` or a spent budget's `budget`), and each route declares the statuses it can return."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field

WHY = {
    400: "a request body that cannot be parsed (not UTF-8 JSON, a multipart body without its boundary)",
    401: "no API key, or one that is wrong or revoked",
    403: "this needs an admin key",
    404: "no such thing, or not one of the caller's cells",
    409: "conflicts with the cell's state (frozen, already sealed, a session under way)",
    413: "the request body is over the limit",
    422: "invalid input: `detail` says what is wrong (a list of problems where the request does not match "
         "this document)",
    429: "a development budget or the cell's queue is spent: `detail` says which",
}


ERROR_REF = "#/components/schemas/ErrorOut"


class ErrorOut(BaseModel):
    """The body of every error."""

    model_config = ConfigDict(extra="allow")

    detail: str | list[dict[str, Any]] = Field(description="what is wrong")


def errors(*codes: int) -> dict[int | str, dict[str, Any]]:
    """The `responses` of a route that can fail with these statuses (401 is implied: every route but
    /health needs a key)."""
    return {code: {"model": ErrorOut, "description": WHY[code]} for code in sorted({401, *codes})}


def install(app) -> None:
    """Serve a document in which every error is declared with ErrorOut, FastAPI's own 422 (request
    validation, `{"detail": [...]}`) included: a route's 422 may come from a service too (`{"detail": "..."}`)."""
    from fastapi.openapi.utils import get_openapi

    def openapi() -> dict:
        if app.openapi_schema is None:
            document = get_openapi(title=app.title, version=app.version, description=app.description,
                                   routes=app.routes)
            for operations in document.get("paths", {}).values():
                for operation in operations.values():
                    for code, response in operation.get("responses", {}).items():
                        if code.startswith("4"):  # errors are JSON, whatever the route's own media type
                            response["content"] = {"application/json": {"schema": {"$ref": ERROR_REF}}}
                            response["description"] = WHY.get(int(code), response.get("description", ""))
            schemas = document.setdefault("components", {}).setdefault("schemas", {})
            schemas.setdefault("ErrorOut", ErrorOut.model_json_schema())
            for unused in ("HTTPValidationError", "ValidationError"):
                schemas.pop(unused, None)
            app.openapi_schema = document
        return app.openapi_schema

    app.openapi = openapi
