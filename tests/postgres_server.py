"""A throwaway PostgreSQL server on loopback for the tuners' tests: initdb into a temporary
directory, `pg_ctl start -o "-h 127.0.0.1 -p <free port>"` (as the `postgres` user when run as
root, since PostgreSQL refuses root), and the stops and restarts of the fault tests."""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import tempfile
from pathlib import Path

import pytest


def postgres_bin() -> Path | None:
    """The directory of initdb, pg_ctl and postgres, or None."""
    candidates = sorted(glob.glob("/usr/lib/postgresql/*/bin/pg_ctl"))
    found = shutil.which("pg_ctl")
    if found:
        candidates.append(found)
    for c in candidates:
        path = Path(c).resolve().parent
        if (path / "initdb").exists() and (path / "postgres").exists():
            return path
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class PostgresServer:
    """One server: `url`, and `stop()`, `start()`, `restart()` (pg_ctl, fast shutdown: the open
    connections are ended, as an administrator's restart ends them)."""

    def __init__(self) -> None:
        bindir = postgres_bin()
        if bindir is None:
            pytest.skip(
                "no PostgreSQL server binaries (initdb, pg_ctl, postgres) installed: apt-get install postgresql"
            )
        pytest.importorskip("psycopg2", reason="psycopg2 (the tune extra) is needed to talk to PostgreSQL")
        self.bindir = bindir
        self.root = Path(tempfile.mkdtemp(prefix="uav_pg_"))
        self.as_user: list[str] = []
        if os.geteuid() == 0:
            shutil.chown(self.root, "postgres")
            self.as_user = ["runuser", "-u", "postgres", "--"]
        self.port = free_port()
        self.data, self.log = self.root / "data", self.root / "server.log"
        self.url = f"postgresql://postgres@127.0.0.1:{self.port}/postgres"
        self._run(self.bindir / "initdb", "-D", self.data, "-A", "trust", "-U", "postgres", "--no-sync")
        self.start()

    def _run(self, *cmd) -> None:
        subprocess.run([*self.as_user, *map(str, cmd)], check=True, capture_output=True, timeout=120)

    def start(self) -> None:
        options = f"-h 127.0.0.1 -p {self.port} -k {self.root} -c fsync=off"
        self._run(self.bindir / "pg_ctl", "-D", self.data, "-o", options, "-l", self.log, "-w", "-t", "60", "start")

    def stop(self) -> None:
        self._run(self.bindir / "pg_ctl", "-D", self.data, "-m", "fast", "-w", "stop")

    def restart(self) -> None:
        options = f"-h 127.0.0.1 -p {self.port} -k {self.root} -c fsync=off"
        self._run(self.bindir / "pg_ctl", "-D", self.data, "-o", options, "-l", self.log, "-m", "fast", "-w",
                  "-t", "60", "restart")  # fmt: skip

    def close(self) -> None:
        """Stop the server if it runs, and remove its directory."""
        try:
            status = subprocess.run([*self.as_user, str(self.bindir / "pg_ctl"), "-D", str(self.data), "status"],
                                    capture_output=True, timeout=60)  # fmt: skip
            if status.returncode == 0:
                self.stop()
        finally:
            shutil.rmtree(self.root, ignore_errors=True)
