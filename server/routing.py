"""The API's route class: a sync endpoint that takes a database session runs its whole request in one
worker thread: the session, the caller's authentication, the endpoint, its response's validation and the
commit.

Left to FastAPI, each of those is a thread hop of its own (the caller dependency, the endpoint, the
response's validation, the session dependency's exit): four waits for the GIL behind every other request
in the process. Under 50 agents that queueing was most of a status read's time (issue 18: p99 225 ms in
four hops, 42 ms in one). The endpoints keep their signatures (`session: SessionDep`, `principal:
PrincipalDep` or `AdminDep`); this class gives FastAPI an async endpoint in their place that resolves the
endpoint's other parameters as before and does the rest in one hop (server.dependencies.in_one_thread).
"""

from __future__ import annotations

import inspect
import typing
from dataclasses import dataclass
from functools import cached_property
from typing import Annotated, Any, Callable

from fastapi import Request, Response, Security
from fastapi.routing import APIRoute
from fastapi.security import HTTPAuthorizationCredentials
from pydantic import TypeAdapter
from sqlalchemy.orm import Session

from server.dependencies import BEARER, AdminDep, PrincipalDep, SessionDep, caller, in_one_thread

REQUEST = "_one_thread_request"
CREDENTIALS = "_one_thread_credentials"  # the bearer scheme, declared so the API document's security stays


@dataclass(frozen=True)
class SyncEndpoint:
    """A sync endpoint's parameters that this class fills instead of FastAPI."""

    function: Callable
    session: str | None  # the parameter that gets the session
    principal: str | None  # the one that gets the caller
    admin: bool  # the caller must be an admin (AdminDep)
    request: str | None  # the endpoint's own Request parameter
    resolved: list[inspect.Parameter]  # what FastAPI still resolves, annotations evaluated
    returns: Any  # the return annotation (FastAPI's response model when none is given)

    @classmethod
    def of(cls, function: Callable) -> "SyncEndpoint | None":
        if inspect.iscoroutinefunction(function):
            return None
        hints = typing.get_type_hints(function, include_extras=True)
        session = principal = request = None
        admin, resolved = False, []
        for name, parameter in inspect.signature(function).parameters.items():
            annotation = hints.get(name, parameter.annotation)
            if annotation == SessionDep:
                session = name
            elif annotation in (PrincipalDep, AdminDep):
                principal, admin = name, annotation == AdminDep
            else:
                request = name if annotation is Request else request
                resolved.append(parameter.replace(annotation=annotation, kind=inspect.Parameter.KEYWORD_ONLY))
        if session is None and principal is None:
            return None
        return cls(function, session, principal, admin, request, resolved,
                   hints.get("return", inspect.Signature.empty))

    def signature(self) -> inspect.Signature:
        added = [] if self.request else [inspect.Parameter(REQUEST, inspect.Parameter.KEYWORD_ONLY, annotation=Request)]
        if self.principal:
            added.append(inspect.Parameter(CREDENTIALS, inspect.Parameter.KEYWORD_ONLY, default=None,
                                           annotation=Annotated[HTTPAuthorizationCredentials | None, Security(BEARER)]))
        return inspect.Signature([*self.resolved, *added], return_annotation=self.returns)

    def call(self, request: Request, session: Session, values: dict, materialize: Callable[[Any], Any]):
        """In the worker thread: the caller, the endpoint, its response read while the session is open."""
        if self.principal:
            values[self.principal] = caller(request, session, admin=self.admin)
        if self.session:
            values[self.session] = session
        return materialize(self.function(**values))


class OneThreadRoute(APIRoute):
    def __init__(self, path: str, endpoint: Callable, **kwargs):
        self.sync_endpoint = SyncEndpoint.of(endpoint)
        reads = set(kwargs.get("methods") or {"GET"}) <= {"GET", "HEAD"}  # a read needs no transaction
        super().__init__(path, self._in_one_thread(reads) if self.sync_endpoint else endpoint, **kwargs)

    def _in_one_thread(self, reads: bool) -> Callable:
        inner = self.sync_endpoint

        async def endpoint(**values):
            request = values[inner.request] if inner.request else values.pop(REQUEST)
            values.pop(CREDENTIALS, None)
            return await in_one_thread(request, lambda session: inner.call(request, session, values,
                                                                           self._materialize), reads=reads)

        # Not functools.wraps: FastAPI follows __wrapped__ to decide whether an endpoint is async.
        for attribute in ("__name__", "__qualname__", "__doc__", "__module__"):
            setattr(endpoint, attribute, getattr(inner.function, attribute))
        endpoint.__signature__ = inner.signature()
        return endpoint

    @cached_property
    def _response_model(self) -> TypeAdapter | None:
        return TypeAdapter(self.response_model) if self.response_model is not None else None

    def _materialize(self, result):
        """The response as its model, read from the rows before their session closes (FastAPI validates it
        again on the event loop, where a lazy load could not run)."""
        if isinstance(result, Response) or self._response_model is None:
            return result
        return self._response_model.validate_python(result, from_attributes=True)
