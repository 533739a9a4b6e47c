"""A real PostgreSQL server for the tests, from the distribution's packages (Debian:
`apt-get install postgresql`): `initdb` in a temporary folder, listening on a Unix socket in
that folder only (no TCP at all), run as an unprivileged user (initdb and postgres refuse
root; as root the server runs as the `postgres` user the package creates).

`.ci/run` installs the package when it is missing and sets RIVETPLAN_REQUIRE_POSTGRES=1, so
there a missing server fails the tests instead of skipping them.
"""

from __future__ import annotations

import glob
import os
import pwd
import shutil
import signal
import subprocess
import tempfile
import time
import uuid
from pathlib import Path

import pytest

PORT = 5432  # the socket's name (.s.PGSQL.5432) in our own folder: no clash with anyone's
USER = "rivetplan"


def find_bindir() -> Path | None:
    """The folder of initdb/postgres: on PATH, or Debian's /usr/lib/postgresql/<v>/bin."""
    found = shutil.which("initdb")
    if found:
        return Path(found).parent
    versions = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"),
                      key=lambda p: int(Path(p).parts[-3]) if Path(p).parts[-3].isdigit() else 0)
    return Path(versions[-1]).parent if versions else None


def _as_owner(cmd: list[str], owner: str | None) -> list[str]:
    return cmd if owner is None else ["runuser", "-u", owner, "--", *cmd]


class PostgresServer:
    """initdb + postgres in `root`; `url(db)` is its SQLAlchemy URL over the Unix socket."""

    def __init__(self) -> None:
        bindir = find_bindir()
        if bindir is None:
            if os.environ.get("RIVETPLAN_REQUIRE_POSTGRES") == "1":
                pytest.fail("PostgreSQL is not installed (initdb not found)")
            pytest.skip("PostgreSQL is not installed (apt-get install postgresql)")
        self.bindir = bindir
        self.owner = None
        if os.geteuid() == 0:
            try:
                pwd.getpwnam("postgres")
            except KeyError:
                pytest.fail("running as root, and there is no `postgres` user to run the server")
            self.owner = "postgres"
        self.root = Path(tempfile.mkdtemp(prefix="rivetplan-pg-"))
        self.data = self.root / "data"
        self.socket_dir = self.root
        if self.owner:
            shutil.chown(self.root, user=self.owner)
        self.proc: subprocess.Popen | None = None

    def _run(self, *cmd: str) -> None:
        run = subprocess.run(_as_owner(list(cmd), self.owner), capture_output=True, text=True,
                             timeout=120)
        if run.returncode != 0:
            raise RuntimeError(f"{cmd[0]} failed: {run.stdout[-2000:]}{run.stderr[-2000:]}")

    def start(self) -> PostgresServer:
        self._run(str(self.bindir / "initdb"), "-D", str(self.data), "-U", USER, "-A", "trust",
                  "-E", "UTF8", "--no-sync", "--no-instructions")
        log = open(self.root / "server.log", "wb")  # noqa: SIM115 -- lives as long as the server
        self.proc = subprocess.Popen(_as_owner(
            [str(self.bindir / "postgres"), "-D", str(self.data), "-p", str(PORT),
             "-c", "listen_addresses=", "-c", f"unix_socket_directories={self.socket_dir}",
             "-c", "fsync=off", "-c", "max_connections=100"], self.owner),
            stdout=log, stderr=subprocess.STDOUT)
        end = time.monotonic() + 60
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                raise RuntimeError(f"postgres exited: {self.log()[-2000:]}")
            if (self.socket_dir / f".s.PGSQL.{PORT}").exists():
                try:
                    self.connect("postgres").close()
                    return self
                except Exception:  # still starting
                    pass
            time.sleep(0.1)
        raise RuntimeError(f"postgres did not start in 60 s: {self.log()[-2000:]}")

    def log(self) -> str:
        path = self.root / "server.log"
        return path.read_text(errors="replace") if path.exists() else ""

    def connect(self, db: str):
        import psycopg

        return psycopg.connect(host=str(self.socket_dir), port=PORT, user=USER, dbname=db,
                               autocommit=True)

    def new_database(self) -> str:
        """A fresh, empty database's SQLAlchemy URL."""
        name = f"t_{uuid.uuid4().hex[:12]}"
        with self.connect("postgres") as conn:
            conn.execute(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def url(self, db: str) -> str:
        return f"postgresql+psycopg://{USER}@/{db}?host={self.socket_dir}&port={PORT}"

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            pid_file = self.data / "postmaster.pid"  # the postmaster itself, not runuser
            pid = int(pid_file.read_text().split()[0]) if pid_file.exists() else self.proc.pid
            os.kill(pid, signal.SIGINT)  # fast shutdown: ends the sessions, then stops
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self.proc = None
        shutil.rmtree(self.root, ignore_errors=True)
