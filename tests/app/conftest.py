"""Fixtures the app's tests share: a real PostgreSQL server (tests/app/pg.py) and the store
URLs the store's tests run against (SQLite and PostgreSQL)."""

from __future__ import annotations

import pytest

from tests.app.pg import PostgresServer


@pytest.fixture(scope="session")
def postgres():
    server = PostgresServer().start()
    yield server
    server.stop()


@pytest.fixture(params=["sqlite", "postgresql"])
def store_url(request, tmp_path):
    """A fresh, empty store's URL: a SQLite file, or a new database on the real server."""
    if request.param == "sqlite":
        return f"sqlite:///{tmp_path / 'sub' / 'plans.sqlite3'}"
    return request.getfixturevalue("postgres").new_database()
