"""A real `rivetplan serve` (uvicorn) in a subprocess on a free loopback port, for the tests
that talk HTTP to it (test_server.py, test_generated_client.py, test_postgres.py)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Server:
    """`rivetplan serve` on 127.0.0.1 with its own data directory and map."""

    def __init__(self, data_dir: Path, map_file: Path, **settings: str) -> None:
        """settings: more RIVETPLAN_* variables, e.g. database_url="postgresql+psycopg://..."."""
        self.env = {k: v for k, v in os.environ.items() if not k.startswith("RIVETPLAN_")}
        self.env.update({"RIVETPLAN_DATA_DIR": str(data_dir), "RIVETPLAN_MAP_FILE": str(map_file),
                         "RIVETPLAN_LOG_LEVEL": "warning"})
        self.env.update({f"RIVETPLAN_{k.upper()}": v for k, v in settings.items()})
        self.proc: subprocess.Popen | None = None
        self.port = 0

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> None:
        self.port = free_port()
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "app.cli", "serve", "--host", "127.0.0.1", "--port",
             str(self.port)], env=self.env, stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE)
        end = time.monotonic() + 60
        while time.monotonic() < end:
            if self.proc.poll() is not None:
                pytest.fail(f"server exited: {self.proc.stderr.read().decode()[-2000:]}")
            try:
                if httpx.get(f"{self.url}/readyz", timeout=1).status_code == 200:
                    return
            except httpx.TransportError:
                pass
            time.sleep(0.1)
        self.stop()
        pytest.fail("server did not become ready in 60 s")

    def kill(self) -> None:
        """SIGKILL: no shutdown, no cleanup (a power cut, as far as the store can tell)."""
        if self.proc is not None and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(timeout=10)
        self.proc = None

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10)
        self.proc = None


