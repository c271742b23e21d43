"""Fixtures of a throwaway PostgreSQL cluster (``app.labels.store_pg_cluster``), one per test session.

``pg_cluster`` starts it (``initdb`` + ``pg_ctl`` on a free port in a temp folder) and stops it after
the session; ``pg_url`` is a fresh schema in it per test, as a ``postgresql://`` URL whose
``search_path`` is that schema (dropped afterwards). Without Debian's ``postgresql`` package the tests
that need it are skipped with the install command (``make test`` installs it first).
"""

from __future__ import annotations

import gc
import urllib.parse
import uuid
from collections.abc import Iterator

import pytest

from app.labels.store_pg_cluster import Cluster, ClusterError, create, destroy


@pytest.fixture(scope="session")
def pg_cluster() -> Iterator[Cluster]:
    pytest.importorskip("psycopg", reason="PostgreSQL tests need psycopg 3 (make dev)")
    try:
        cluster = create()
    except ClusterError as e:
        pytest.skip(f"no PostgreSQL cluster: {e}")
    try:
        yield cluster
    finally:
        destroy(cluster)


def schema_url(cluster: Cluster, schema: str) -> str:
    return f"{cluster.url}?options={urllib.parse.quote('-csearch_path=' + schema)}"


@pytest.fixture()
def pg_url(pg_cluster: Cluster) -> Iterator[str]:
    import psycopg

    schema = f"t_{uuid.uuid4().hex[:12]}"
    with psycopg.connect(pg_cluster.url, autocommit=True) as c:
        c.execute(f"CREATE SCHEMA {schema}")
    yield schema_url(pg_cluster, schema)
    from app.labels.store_pg import close_connections, stop_listeners

    stop_listeners()
    close_connections()
    gc.collect()
    try:
        with psycopg.connect(pg_cluster.url, autocommit=True) as c:
            c.execute(f"DROP SCHEMA IF EXISTS {schema} CASCADE")
    except psycopg.Error:
        pass  # a test that stopped the server: the session's cluster goes away anyway
