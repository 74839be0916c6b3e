"""Failure reasons fit for clients: what went wrong, never where the store is or what it holds.

A synthesis' ``error`` and a chunk's are shown to whoever owns the synthesis, and
``/readyz`` to anyone. Redis' own messages name its address (``Timeout reading from
10.0.0.5:6379``), the command that failed and the keys it touched (``Command # 5 (EXPIRE
motionsynth:syn:...:starts 604800)``): a map of the deployment and of its key layout. So a
Redis error is described by its class alone, and any other message is scrubbed of
addresses, URLs, commands and key names before it is stored or returned. The full
exception stays in the process' log, for the operator.
"""

from __future__ import annotations

import re

from redis import RedisError

STORE_FAILED = "the job store (Redis) failed"
"""What a Redis error becomes, followed by its class name in parentheses."""

_SCRUBS = (
    # redis://user:password@host:port/db and the like, first: it holds an address too.
    (re.compile(r"\b[a-z][a-z0-9+.-]*://\S+", re.IGNORECASE), "<url>"),
    # redis-py's pipeline errors quote the failing command with its keys and arguments.
    (re.compile(r"Command # \d+ \([^)]*\)?"), "a Redis command"),
    # The project's and rq's keys (a synthesis id is no secret of its owner, the layout is).
    (re.compile(r"\b(?:motionsynth|rq):[^\s'\"(),;]*"), "<key>"),
    # host:port, IPv4 or a name, and bracketed IPv6.
    (re.compile(r"\[[0-9A-Fa-f:.]+\](?::\d+)?"), "<address>"),
    (re.compile(r"\b(?:\d{1,3}\.){3}\d{1,3}(?::\d{1,5})?\b"), "<address>"),
    (re.compile(r"\b[A-Za-z][\w-]*(?:\.[\w-]+)*:\d{2,5}\b"), "<address>"),
)


def scrub(text: str) -> str:
    """Replace addresses, URLs, Redis commands and key names in ``text`` by placeholders.

    Parameters
    ----------
    text : str
        A message that may quote Redis, e.g. an exception's ``str``.

    Returns
    -------
    str
        The message with ``<address>``, ``<url>``, ``<key>`` and ``a Redis command`` in
        their places; everything else as it was.
    """
    for pattern, placeholder in _SCRUBS:
        text = pattern.sub(placeholder, text)
    return text


def describe(exc: BaseException) -> str:
    """A client-safe ``"<Class>: <message>"`` for a failure.

    A Redis error gives its class only (:data:`STORE_FAILED`), since its message is all
    address, command and keys; any other exception its scrubbed message (:func:`scrub`).
    """
    if isinstance(exc, RedisError):
        return f"{STORE_FAILED} ({type(exc).__name__})"
    return scrub(f"{type(exc).__name__}: {exc}")


def public(reason: str | None) -> str | None:
    """A stored reason as it may be returned: scrubbed again, for reasons stored before
    :func:`describe` existed or by code that did not use it."""
    return None if reason is None else scrub(reason)
