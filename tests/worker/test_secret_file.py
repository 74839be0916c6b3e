"""Secrets from files (Docker secrets): the password into REDIS_URL, keys added from a file."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError

from worker.secret_file import read, with_password
from worker.settings import Settings


def test_the_password_goes_beside_the_user_percent_encoded() -> None:
    assert with_password("redis://api@redis:6379/0", "p@ss/w:d") == "redis://api:p%40ss%2Fw%3Ad@redis:6379/0"
    assert with_password("redis://redis:6379/0", "x") == "redis://:x@redis:6379/0"
    # The same password again (motionsynth serve --api-workers hands its URL on) is fine.
    assert with_password("redis://api:x@redis:6379/0", "x") == "redis://api:x@redis:6379/0"
    with pytest.raises(ValueError, match="use one"):
        with_password("redis://api:other@redis:6379/0", "x")


def test_a_secret_file_loses_only_its_trailing_line_break(tmp_path: Path) -> None:
    path = tmp_path / "secret"
    path.write_bytes(b" pw \r\n")
    assert read(path) == " pw "
    with pytest.raises(ValueError, match="cannot read the secret file") as caught:
        read(tmp_path / "missing")
    assert "pw" not in str(caught.value)


def test_settings_read_both_files(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "pw").write_text("s3cret\n")
    (tmp_path / "keys").write_text("k1\nk2, k3\n\n")
    monkeypatch.setenv("REDIS_URL", "redis://worker@redis:6379/0")
    monkeypatch.setenv("REDIS_PASSWORD_FILE", str(tmp_path / "pw"))
    monkeypatch.setenv("MOTIONSYNTH_API_KEYS", "k0")
    monkeypatch.setenv("MOTIONSYNTH_API_KEYS_FILE", str(tmp_path / "keys"))
    settings = Settings()
    assert settings.redis_url == "redis://worker:s3cret@redis:6379/0"
    assert [k.get_secret_value() for k in settings.api_keys] == ["k0", "k1", "k2", "k3"]
    monkeypatch.setenv("REDIS_PASSWORD_FILE", str(tmp_path / "missing"))
    with pytest.raises(ValidationError, match="cannot read the secret file"):
        Settings()
