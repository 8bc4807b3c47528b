"""The OpenAPI document as the dashboard really answers: errors only as problem documents.

FastAPI documents every error response under ``application/json`` as well, and adds its own
422 (``HTTPValidationError``) to each route that takes parameters; the dashboard answers neither
way, so :func:`honest_openapi` rewrites the generated schema once: each error response lists
``application/problem+json`` and the ``Problem`` schema only.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from cormorant.dashboard.problems import MEDIA_TYPE, PROBLEMS, Problem

_PROBLEM_REF = {"$ref": "#/components/schemas/Problem"}


def _fix_responses(responses: dict[str, Any]) -> None:
    for code, answer in responses.items():
        if not code.isdigit() or int(code) < 400:
            continue
        if code == "422":
            kind = PROBLEMS["invalid-request"]
            answer["description"] = f"{kind.title} ({kind.uri})"
        elif MEDIA_TYPE not in answer.get("content", {}):
            continue  # not a problem document (416 is Starlette's own plain text)
        answer["content"] = {MEDIA_TYPE: {"schema": _PROBLEM_REF}}


def honest_openapi(app: FastAPI) -> None:
    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = get_openapi(
            title=app.title,
            version=app.version,
            description=app.description,
            routes=app.routes,
        )
        for path in schema.get("paths", {}).values():
            for operation in path.values():
                _fix_responses(operation.get("responses", {}))
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        for name in ("HTTPValidationError", "ValidationError"):
            components.pop(name, None)
        if "Problem" not in components:
            components["Problem"] = Problem.model_json_schema(ref_template=REF_TEMPLATE)
        app.openapi_schema = schema
        return schema

    # the ignore below: FastAPI's documented way to replace the schema generator is assigning
    # app.openapi
    app.openapi = openapi  # type: ignore[method-assign]


REF_TEMPLATE = "#/components/schemas/{model}"
