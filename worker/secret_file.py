"""Secrets read from files (Docker secrets), so that they are in no environment variable.

Compose mounts each secret at ``/run/secrets/<name>``; a setting ending in ``_FILE`` names
that file. ``docker inspect`` shows a container's environment and command line, never the
contents of its secrets.
"""

from __future__ import annotations

from pathlib import Path
from urllib.parse import quote, unquote, urlsplit, urlunsplit


def read(path: Path | str) -> str:
    """The secret in ``path``, without the line break editors and ``echo`` leave at its end.

    Raises
    ------
    ValueError
        When the file cannot be read (pydantic reports it as the setting's error), naming
        the file, never its contents.
    """
    try:
        return Path(path).read_text(encoding="utf-8").rstrip("\r\n")
    except OSError as exc:
        raise ValueError(f"cannot read the secret file {path}: {exc.strerror}") from None


def with_password(url: str, password: str) -> str:
    """``url`` with ``password`` put in (percent-encoded), beside the user it names, if any.

    Raises
    ------
    ValueError
        When ``url`` already carries another password: two sources for one secret are
        refused rather than one silently winning. (The same one is fine: ``motionsynth
        serve --api-workers N`` hands its completed URL to its uvicorn workers.)
    """
    parts = urlsplit(url)
    if parts.password is not None and unquote(parts.password) == password:
        return url
    if parts.password is not None:
        raise ValueError("REDIS_URL carries a password and REDIS_PASSWORD_FILE is set: use one")
    user = quote(parts.username, safe="") if parts.username else ""
    host = parts.netloc.rpartition("@")[2]
    netloc = f"{user}:{quote(password, safe='')}@{host}"
    return urlunsplit(parts._replace(netloc=netloc))
