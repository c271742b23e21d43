"""A throwaway PostgreSQL cluster: ``initdb`` and ``pg_ctl`` on a free local port in a temp folder.

For the tests (``tests/conftest.py``'s ``pg_url`` fixture), ``bench-labels-db`` and ``make pg-up``. It
needs Debian's ``postgresql`` package (``make postgres`` installs it). ``initdb`` refuses to run as
root, so as root the cluster is made and run as the ``postgres`` user the package creates (through
``runuser``). The cluster listens on 127.0.0.1 only, with password (SCRAM) authentication for the one
user it makes, and trust on its unix socket in the temp folder (for ``psql`` by hand).

    python -m app.labels.store_pg_cluster start DIR   # prints the URL
    python -m app.labels.store_pg_cluster stop DIR
"""

from __future__ import annotations

import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

USER = "handover"
PASSWORD = "handover-test"
DATABASE = "labels"


class ClusterError(RuntimeError):
    """PostgreSQL's binaries are missing, or the cluster did not start."""


def bin_dir() -> Path:
    """The folder of ``initdb`` / ``pg_ctl`` (the newest Debian version, else the PATH's)."""
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"), key=lambda p: int(p.split("/")[4]))
    if found:
        return Path(found[-1]).parent
    which = shutil.which("initdb")
    if which:
        return Path(which).resolve().parent
    raise ClusterError("PostgreSQL is not installed: apt-get install -y postgresql (or: make postgres)")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _as_owner(cmd: list[str]) -> list[str]:
    if os.geteuid() != 0:
        return cmd
    if shutil.which("runuser") is None:
        raise ClusterError("running as root, and runuser is missing: initdb refuses root")
    return ["runuser", "-u", "postgres", "--", *cmd]


@dataclass
class Cluster:
    """A running cluster: ``url`` is ``postgresql://handover:...@127.0.0.1:PORT/labels``."""

    folder: Path
    port: int

    @property
    def data(self) -> Path:
        return self.folder / "data"

    @property
    def url(self) -> str:
        return f"postgresql://{USER}:{PASSWORD}@127.0.0.1:{self.port}/{DATABASE}"

    def pg_ctl(self, *args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
        cmd = _as_owner([str(bin_dir() / "pg_ctl"), "-D", str(self.data), *args])
        r = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        if check and r.returncode != 0:
            log = (
                (self.folder / "server.log").read_text(errors="replace")[-2000:] if self.log.exists() else ""
            )
            raise ClusterError(
                f"pg_ctl {' '.join(args)} failed: {r.stderr.strip() or r.stdout.strip()}\n{log}"
            )
        return r

    @property
    def log(self) -> Path:
        return self.folder / "server.log"

    def start(self) -> None:
        self.pg_ctl("-l", str(self.log), "-w", "-t", "60", "start")

    def stop(self, mode: str = "fast") -> None:
        self.pg_ctl("-m", mode, "-w", "-t", "60", "stop", check=False)

    def restart(self) -> None:
        """Stop (dropping every connection) and start again on the same port."""
        self.stop("fast")
        self.start()


def create(folder: str | Path | None = None, *, port: int | None = None) -> Cluster:
    """Make a new cluster in ``folder`` (default: a new temp folder), start it, create the database."""
    base = Path(folder) if folder is not None else Path(tempfile.mkdtemp(prefix="handover-pg-"))
    base.mkdir(parents=True, exist_ok=True)
    bins = bin_dir()
    pwfile = base / "pw"
    pwfile.write_text(PASSWORD + "\n")
    if os.geteuid() == 0:
        shutil.chown(base, "postgres")
        shutil.chown(pwfile, "postgres")
    base.chmod(0o700)
    cluster = Cluster(base, port or free_port())
    r = subprocess.run(
        _as_owner(
            [
                str(bins / "initdb"),
                "-D",
                str(cluster.data),
                "-U",
                USER,
                f"--pwfile={pwfile}",
                "--auth-host=scram-sha-256",
                "--auth-local=trust",
                "--encoding=UTF8",
                "--locale=C",
                "--no-sync",
            ]
        ),
        capture_output=True,
        text=True,
        timeout=180,
    )
    if r.returncode != 0:
        raise ClusterError(f"initdb failed: {r.stderr.strip() or r.stdout.strip()}")
    with open(cluster.data / "postgresql.conf", "a") as conf:
        conf.write(
            f"\nport = {cluster.port}\nlisten_addresses = '127.0.0.1'\n"
            f"unix_socket_directories = '{base}'\nmax_connections = 200\n"
            "fsync = on\nsynchronous_commit = on\nshared_buffers = 32MB\n"
        )
    cluster.start()
    r = subprocess.run(
        _as_owner([str(bins / "createdb"), "-h", str(base), "-p", str(cluster.port), "-U", USER, DATABASE]),
        capture_output=True,
        text=True,
        timeout=60,
    )
    if r.returncode != 0:
        cluster.stop()
        raise ClusterError(f"createdb failed: {r.stderr.strip()}")
    (base / "port").write_text(str(cluster.port))
    return cluster


def destroy(cluster: Cluster) -> None:
    cluster.stop("immediate")
    shutil.rmtree(cluster.folder, ignore_errors=True)


def main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] not in ("start", "stop"):
        print("usage: python -m app.labels.store_pg_cluster start|stop DIR", file=sys.stderr)
        return 2
    folder = Path(argv[1])
    if argv[0] == "start":
        c = create(folder)
        print(c.url)
        return 0
    if not (folder / "port").is_file():
        print(f"{folder}: no cluster there", file=sys.stderr)
        return 2
    destroy(Cluster(folder, int((folder / "port").read_text())))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
