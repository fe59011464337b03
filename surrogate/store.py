"""The data store: routes, scans, field records and the model registry, in one SQL database.

One SQLAlchemy 2 schema serves both deployments:

- **SQLite** (default, one user): a file created on first use at :func:`default_db_path`
  (``$XDG_DATA_HOME/railtwin/railtwin.db``, else ``~/.local/share/railtwin/railtwin.db``).
  Opened in WAL mode with a 60 s busy timeout and ``synchronous=FULL``, every transaction
  ``BEGIN IMMEDIATE`` (writers queue instead of failing), foreign keys enforced.
- **PostgreSQL** (several users): ``postgresql+psycopg://user@host:port/dbname`` (psycopg 3;
  ``postgresql://`` is read as that too).

The URL comes from, in order: the ``url`` argument (the CLI's ``--db``), the environment
variable ``RAILTWIN_DB``, the default SQLite file. :func:`open_store` creates or upgrades the
schema with the Alembic migrations shipped in ``surrogate/migrations/`` (a database made by an
older railtwin is upgraded in one transaction; one made by a newer railtwin is refused).

Units: SI inside (metres, kilograms, m/s); files and the CLI convert at the edges. Dates are
calendar days (``datetime.date``), timestamps naive UTC.

Tables (revision 0001 unless noted): ``routes`` and ``route_versions`` (a route file's versions
by content hash), ``ingests`` (each ingested file), ``traffic``, ``grinding``, ``inspections``,
``operation_logs`` + ``operation_log_samples``, ``scans`` + ``segment_results``, ``models``
(the registry); 0002: ``retrain_runs``, ``gate_decisions``, ``damage_calibrations`` and
``scans.calibration_id``; 0003: ``models.sidecar_hash``, ``retrain_runs.work_key``,
``damage_calibrations.retired_utc``. A new table or column is a new revision under
``surrogate/migrations/versions/`` (and the same change to the tables below; a test compares
the two).

Entry points: :func:`open_store`; :func:`save_scan` / :func:`load_scan` (what the route scan
writes); :func:`damage_state` (what it starts from); :func:`add_records` and
:func:`add_operation_log` (used by :mod:`surrogate.ingest`); the model registry (the ``models``
table is the registry: :func:`served_model_entry` registers the shipped model as served on first
use, :func:`load_served_model` loads what it serves, verified by hash, and
:func:`add_model_version` installs and records a version, the atomic promotion); what the
retraining job records (:func:`start_retrain_run`, :func:`add_gate_decision`,
:func:`add_calibration`, :func:`served_calibration`).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import hashlib
import logging
import math
import os
import re
from pathlib import Path

import numpy as np
import pandas as pd
import sqlalchemy as sa
from sqlalchemy import event
from sqlalchemy.dialects import postgresql
from sqlalchemy.engine import Connection, Engine, make_url
from sqlalchemy.exc import ArgumentError, DBAPIError, OperationalError

from physics.damage import SEVERITY_LEVELS, accumulate_rcf
from physics.errors import InputError

log = logging.getLogger(__name__)

#: Environment variable naming the database URL (overridden by ``--db``).
DB_ENV = "RAILTWIN_DB"
#: Folder of the Alembic migrations shipped with the package.
MIGRATIONS_DIR = Path(__file__).resolve().parent / "migrations"
#: SQLite: how long a writer waits for another's transaction before giving up [s].
SQLITE_BUSY_TIMEOUT_S = 60.0
#: Rail names (direction of travel), as in the scan's segment rows.
RAILS = ("left", "right")
#: Model and calibration status values.
MODEL_STATUSES = ("candidate", "served", "retired")
#: Named segment-result columns stored as table columns (the rest go to ``extra``).
SEGMENT_REQUIRED = ("start_m", "end_m", "rail", "damage_per_pass", "damage_per_mgt")
SEGMENT_OPTIONAL = ("tgamma_n", "rcf_damage", "rcf_per_100mgt", "severity", "mgt_to_light",
                    "mgt_to_medium", "mgt_to_heavy")
#: Traffic rows given as MGT without a train name: the ``train`` value that stands for them.
ANY_TRAIN = ""

# --------------------------------------------------------------------------------------------
# Schema (head revision; the migrations under surrogate/migrations/ build exactly this, a test
# compares them)
# --------------------------------------------------------------------------------------------
metadata = sa.MetaData(naming_convention={
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
})
JSONType = sa.JSON().with_variant(postgresql.JSONB(), "postgresql")


def _id():
    return sa.Column("id", sa.Integer, primary_key=True, autoincrement=True)


def _created():
    return sa.Column("created_utc", sa.DateTime, nullable=False)


routes = sa.Table(
    "routes", metadata, _id(),
    sa.Column("name", sa.String(200), nullable=False, unique=True),
    _created())

route_versions = sa.Table(
    "route_versions", metadata, _id(),
    sa.Column("route_id", sa.Integer, sa.ForeignKey("routes.id"), nullable=False),
    sa.Column("content_hash", sa.String(64), nullable=False),
    sa.Column("content", sa.Text, nullable=False),
    sa.Column("file_name", sa.Text, nullable=False),
    sa.Column("start_m", sa.Float, nullable=False),
    sa.Column("end_m", sa.Float, nullable=False),
    sa.Column("n_rows", sa.Integer, nullable=False),
    _created(),
    sa.UniqueConstraint("route_id", "content_hash"))

ingests = sa.Table(
    "ingests", metadata, _id(),
    sa.Column("kind", sa.String(20), nullable=False),
    sa.Column("file_name", sa.Text, nullable=False),
    sa.Column("file_hash", sa.String(64), nullable=False),
    sa.Column("n_records", sa.Integer, nullable=False),
    sa.Column("n_new", sa.Integer, nullable=False),
    sa.Column("ingested_utc", sa.DateTime, nullable=False))

traffic = sa.Table(
    "traffic", metadata, _id(),
    sa.Column("route_id", sa.Integer, sa.ForeignKey("routes.id"), nullable=False),
    sa.Column("start_date", sa.Date, nullable=False),
    sa.Column("end_date", sa.Date, nullable=False),
    sa.Column("train", sa.String(200), nullable=False),
    sa.Column("passes", sa.Integer, nullable=True),
    sa.Column("traffic_mass_kg", sa.Float, nullable=True),
    sa.Column("ingest_id", sa.Integer, sa.ForeignKey("ingests.id"), nullable=False),
    sa.UniqueConstraint("route_id", "start_date", "end_date", "train"),
    sa.CheckConstraint("(passes IS NULL) <> (traffic_mass_kg IS NULL)", name="one_amount"),
    sa.CheckConstraint("end_date >= start_date", name="period"))

grinding = sa.Table(
    "grinding", metadata, _id(),
    sa.Column("route_id", sa.Integer, sa.ForeignKey("routes.id"), nullable=False),
    sa.Column("date", sa.Date, nullable=False),
    sa.Column("rail", sa.String(5), nullable=False),
    sa.Column("start_m", sa.Float, nullable=False),
    sa.Column("end_m", sa.Float, nullable=False),
    sa.Column("metal_removed_m", sa.Float, nullable=False),
    sa.Column("ingest_id", sa.Integer, sa.ForeignKey("ingests.id"), nullable=False),
    sa.UniqueConstraint("route_id", "date", "rail", "start_m", "end_m"),
    sa.CheckConstraint("rail IN ('left', 'right')", name="rail"),
    sa.CheckConstraint("end_m > start_m", name="extent"))

inspections = sa.Table(
    "inspections", metadata, _id(),
    sa.Column("route_id", sa.Integer, sa.ForeignKey("routes.id"), nullable=False),
    sa.Column("date", sa.Date, nullable=False),
    sa.Column("chainage_m", sa.Float, nullable=False),
    sa.Column("rail", sa.String(5), nullable=False),
    sa.Column("method", sa.String(64), nullable=False),
    sa.Column("severity", sa.String(10), nullable=False),
    sa.Column("crack_depth_m", sa.Float, nullable=True),
    sa.Column("ingest_id", sa.Integer, sa.ForeignKey("ingests.id"), nullable=False),
    sa.UniqueConstraint("route_id", "date", "chainage_m", "rail", "method"),
    sa.CheckConstraint("rail IN ('left', 'right')", name="rail"),
    sa.CheckConstraint("severity IN ('none', 'light', 'medium', 'heavy', 'severe')",
                       name="severity"))

operation_logs = sa.Table(
    "operation_logs", metadata, _id(),
    sa.Column("route_id", sa.Integer, sa.ForeignKey("routes.id"), nullable=False),
    sa.Column("date", sa.Date, nullable=False),
    sa.Column("train", sa.String(200), nullable=False),
    sa.Column("run_key", sa.String(64), nullable=False),
    sa.Column("n_samples", sa.Integer, nullable=False),
    sa.Column("start_chainage_m", sa.Float, nullable=False),
    sa.Column("end_chainage_m", sa.Float, nullable=False),
    sa.Column("duration_s", sa.Float, nullable=False),
    sa.Column("meta", JSONType, nullable=False),
    sa.Column("ingest_id", sa.Integer, sa.ForeignKey("ingests.id"), nullable=False),
    sa.UniqueConstraint("route_id", "date", "train", "run_key"))

operation_log_samples = sa.Table(
    "operation_log_samples", metadata,
    sa.Column("log_id", sa.Integer, sa.ForeignKey("operation_logs.id", ondelete="CASCADE"),
              primary_key=True),
    sa.Column("time_s", sa.Float, primary_key=True),
    sa.Column("chainage_m", sa.Float, nullable=False),
    sa.Column("speed_m_s", sa.Float, nullable=False),
    sa.Column("notch", sa.Integer, nullable=False))

scans = sa.Table(
    "scans", metadata, _id(),
    sa.Column("route_version_id", sa.Integer, sa.ForeignKey("route_versions.id"),
              nullable=False),
    sa.Column("train", sa.String(200), nullable=False),
    sa.Column("train_hash", sa.String(64), nullable=True),
    sa.Column("train_mass_kg", sa.Float, nullable=True),
    sa.Column("model_version", sa.String(200), nullable=True),
    sa.Column("model_hash", sa.String(64), nullable=True),
    sa.Column("physics_version", sa.String(200), nullable=False),
    sa.Column("settings", JSONType, nullable=False),
    sa.Column("wall_time_s", sa.Float, nullable=True),
    sa.Column("n_segments", sa.Integer, nullable=False),
    sa.Column("segment_columns", JSONType, nullable=True),
    _created(),
    sa.Column("calibration_id", sa.Integer, sa.ForeignKey("damage_calibrations.id"),
              nullable=True))

segment_results = sa.Table(
    "segment_results", metadata,
    sa.Column("scan_id", sa.Integer, sa.ForeignKey("scans.id", ondelete="CASCADE"),
              primary_key=True),
    sa.Column("rail", sa.String(5), primary_key=True),
    sa.Column("start_m", sa.Float, primary_key=True),
    sa.Column("end_m", sa.Float, nullable=False),
    sa.Column("damage_per_pass", sa.Float, nullable=False),
    sa.Column("damage_per_mgt", sa.Float, nullable=False),
    sa.Column("tgamma_n", sa.Float, nullable=True),
    sa.Column("rcf_damage", sa.Float, nullable=True),
    sa.Column("rcf_per_100mgt", sa.Float, nullable=True),
    sa.Column("severity", sa.String(10), nullable=True),
    sa.Column("mgt_to_light", sa.Float, nullable=True),
    sa.Column("mgt_to_medium", sa.Float, nullable=True),
    sa.Column("mgt_to_heavy", sa.Float, nullable=True),
    sa.Column("extra", JSONType, nullable=True))

models = sa.Table(
    "models", metadata, _id(),
    sa.Column("version", sa.String(200), nullable=False, unique=True),
    sa.Column("path", sa.Text, nullable=False),
    sa.Column("file_hash", sa.String(64), nullable=False),
    sa.Column("training_set_hash", sa.String(64), nullable=True),
    sa.Column("physics_version", sa.String(200), nullable=False),
    sa.Column("metrics", JSONType, nullable=False),
    sa.Column("status", sa.String(10), nullable=False),
    _created(),
    sa.Column("promoted_utc", sa.DateTime, nullable=True),
    sa.Column("promoted_reason", sa.Text, nullable=True),
    sa.Column("retired_utc", sa.DateTime, nullable=True),
    sa.Column("sidecar_hash", sa.String(64), nullable=True),   # revision 0003
    sa.CheckConstraint("status IN ('candidate', 'served', 'retired')", name="status"),
    sa.Index("ix_models_one_served", "status", unique=True,
             sqlite_where=sa.text("status = 'served'"),
             postgresql_where=sa.text("status = 'served'")))

# ---- revision 0002: what the retraining job records
retrain_runs = sa.Table(
    "retrain_runs", metadata, _id(),
    sa.Column("started_utc", sa.DateTime, nullable=False),
    sa.Column("finished_utc", sa.DateTime, nullable=True),
    sa.Column("status", sa.String(10), nullable=False),
    sa.Column("served_model_id", sa.Integer, sa.ForeignKey("models.id"), nullable=True),
    sa.Column("candidate_model_id", sa.Integer, sa.ForeignKey("models.id"), nullable=True),
    sa.Column("training_set_hash", sa.String(64), nullable=True),
    sa.Column("settings", JSONType, nullable=False),
    sa.Column("message", sa.Text, nullable=True),
    sa.Column("work_key", sa.String(64), nullable=True),       # revision 0003
    sa.CheckConstraint("status IN ('running', 'done', 'failed')", name="status"),
    sa.Index("ix_retrain_runs_work_key", "work_key"))

gate_decisions = sa.Table(
    "gate_decisions", metadata, _id(),
    sa.Column("retrain_run_id", sa.Integer, sa.ForeignKey("retrain_runs.id"), nullable=False),
    sa.Column("gate", sa.String(20), nullable=False),
    sa.Column("decision", sa.String(10), nullable=False),
    sa.Column("candidate_metrics", JSONType, nullable=False),
    sa.Column("served_metrics", JSONType, nullable=False),
    sa.Column("reason", sa.Text, nullable=False),
    sa.Column("decided_utc", sa.DateTime, nullable=False),
    sa.CheckConstraint("gate IN ('surrogate', 'calibration')", name="gate"),
    sa.CheckConstraint("decision IN ('promote', 'keep')", name="decision"))

damage_calibrations = sa.Table(
    "damage_calibrations", metadata, _id(),
    sa.Column("version", sa.String(200), nullable=False, unique=True),
    sa.Column("rail_grade", sa.String(40), nullable=False),
    sa.Column("method", sa.String(64), nullable=False),
    sa.Column("parameters", JSONType, nullable=False),
    sa.Column("uncertainty", JSONType, nullable=False),
    sa.Column("cv_metrics", JSONType, nullable=False),
    sa.Column("inspections_hash", sa.String(64), nullable=False),
    sa.Column("status", sa.String(10), nullable=False),
    _created(),
    sa.Column("promoted_utc", sa.DateTime, nullable=True),
    sa.Column("reason", sa.Text, nullable=True),
    sa.Column("retrain_run_id", sa.Integer, sa.ForeignKey("retrain_runs.id"), nullable=True),
    sa.Column("retired_utc", sa.DateTime, nullable=True),      # revision 0003
    sa.CheckConstraint("status IN ('candidate', 'served', 'retired')", name="status"),
    sa.Index("ix_damage_calibrations_one_served", "rail_grade", unique=True,
             sqlite_where=sa.text("status = 'served'"),
             postgresql_where=sa.text("status = 'served'")))


# --------------------------------------------------------------------------------------------
# Opening a store
# --------------------------------------------------------------------------------------------
def default_db_path() -> Path:
    """The default SQLite file: ``$XDG_DATA_HOME/railtwin/railtwin.db``.

    ``XDG_DATA_HOME`` defaults to ``~/.local/share`` (the XDG base-directory convention).
    """
    base = os.environ.get("XDG_DATA_HOME") or str(Path.home() / ".local" / "share")
    return Path(base) / "railtwin" / "railtwin.db"


def resolve_db_url(url=None) -> str:
    """The database URL to use: ``url``, else ``$RAILTWIN_DB``, else the default SQLite file.

    A bare file path is read as a SQLite file; ``postgresql://`` and ``postgres://`` select
    psycopg 3 (``postgresql+psycopg://``).
    """
    text = url if url else os.environ.get(DB_ENV) or ""
    text = str(text).strip()
    if not text:
        return f"sqlite:///{default_db_path()}"
    if "://" not in text:
        return f"sqlite:///{Path(text).expanduser().resolve()}"
    for prefix in ("postgresql://", "postgres://"):
        if text.startswith(prefix):
            return "postgresql+psycopg://" + text[len(prefix):]
    return text


def display_url(url) -> str:
    """The URL with any password hidden (for messages)."""
    try:
        return make_url(str(url)).render_as_string(hide_password=True)
    except (ArgumentError, ValueError):
        return "<invalid URL>"


@dataclasses.dataclass
class Store:
    """An open store: the engine and its URL. Close with :meth:`close` (or use ``with``)."""

    url: str
    engine: Engine

    @property
    def dialect(self) -> str:
        """``"sqlite"`` or ``"postgresql"``."""
        return self.engine.dialect.name

    def begin(self):
        """A transaction (context manager yielding a :class:`~sqlalchemy.engine.Connection`)."""
        return self.engine.begin()

    def close(self) -> None:
        """Release the connections."""
        self.engine.dispose()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _sqlite_engine(url) -> Engine:
    database = url.database
    if database and database != ":memory:" and not database.startswith("file:"):
        Path(database).expanduser().parent.mkdir(parents=True, exist_ok=True)
    engine = sa.create_engine(url, connect_args={"timeout": SQLITE_BUSY_TIMEOUT_S})

    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_conn, _record):
        # The driver's own transaction handling is off; SQLAlchemy's begin event below
        # starts every transaction (the recipe of SQLAlchemy's pysqlite documentation).
        dbapi_conn.isolation_level = None
        cur = dbapi_conn.cursor()
        cur.execute(f"PRAGMA busy_timeout = {int(SQLITE_BUSY_TIMEOUT_S * 1000)}")
        cur.execute("PRAGMA journal_mode = WAL")
        cur.execute("PRAGMA synchronous = FULL")
        cur.execute("PRAGMA foreign_keys = ON")
        cur.close()

    @event.listens_for(engine, "begin")
    def _on_begin(conn):
        # IMMEDIATE: take the write lock at BEGIN, so a writer waits (busy timeout) instead
        # of failing with SQLITE_BUSY when it upgrades a read lock in WAL mode.
        conn.exec_driver_sql("BEGIN IMMEDIATE")

    return engine


def connect(url=None) -> Store:
    """A :class:`Store` on ``url`` (see :func:`resolve_db_url`) without touching the schema.

    Use :func:`open_store`; this is for tools that manage the schema themselves.

    Raises
    ------
    InputError
        A URL that is not one, or another database kind (``field='--db'``).
    """
    text = resolve_db_url(url)
    try:
        parsed = make_url(text)
    except (ArgumentError, ValueError):
        raise InputError(f"not a database URL: {display_url(text)!r} (expected sqlite:///FILE"
                         " or postgresql+psycopg://user@host:port/dbname)",
                         field="--db") from None
    backend = parsed.get_backend_name()
    if backend not in ("sqlite", "postgresql"):
        raise InputError(f"unsupported database {backend!r}: use sqlite:///FILE or "
                         "postgresql+psycopg://...", field="--db")
    if backend == "postgresql" and parsed.get_driver_name() != "psycopg":
        parsed = parsed.set(drivername="postgresql+psycopg")
    try:
        engine = (_sqlite_engine(parsed) if backend == "sqlite"
                  else sa.create_engine(parsed, pool_pre_ping=True))
    except (ArgumentError, ImportError) as exc:
        raise InputError(f"cannot use {display_url(text)}: {exc}", field="--db") from None
    return Store(url=parsed.render_as_string(hide_password=False), engine=engine)


def open_store(url=None, *, upgrade: bool = True) -> Store:
    """Open (and create or upgrade) the store at ``url`` (see :func:`resolve_db_url`).

    Parameters
    ----------
    url : str, optional
        SQLAlchemy URL or SQLite file path; default ``$RAILTWIN_DB`` or the default file.
    upgrade : bool
        Create the schema or upgrade it to this railtwin's revision (default). With False
        the schema must already be at the head revision.

    Raises
    ------
    InputError
        A URL that is not one, another database kind, a server that cannot be reached, or a
        database made by a newer railtwin (``field='--db'``).
    """
    store = connect(url)
    try:
        current = schema_revision(store)
        head = head_revision()
        if current != head:
            if not upgrade:
                raise InputError(f"database schema is at revision {current}, this railtwin "
                                 f"needs {head}", file=display_url(store.url), field="--db")
            upgrade_schema(store)
    except OperationalError as exc:
        store.close()
        raise InputError(f"cannot open the database: {db_message(exc)}",
                         file=display_url(store.url), field="--db") from None
    except InputError:
        store.close()
        raise
    return store


def db_message(exc: DBAPIError) -> str:
    """A database error as one short line (no traceback, no SQL)."""
    text = str(getattr(exc, "orig", exc)) or type(exc).__name__
    return " ".join(text.split())[:300]


# --------------------------------------------------------------------------------------------
# Migrations (Alembic, shipped in surrogate/migrations/)
# --------------------------------------------------------------------------------------------
def _alembic_config(connection=None):
    from alembic.config import Config

    cfg = Config()
    cfg.set_main_option("script_location", str(MIGRATIONS_DIR))
    cfg.attributes["connection"] = connection
    return cfg


def head_revision() -> str:
    """The newest schema revision this railtwin knows."""
    from alembic.script import ScriptDirectory

    return ScriptDirectory.from_config(_alembic_config()).get_current_head()


def schema_revision(store: Store) -> str | None:
    """The database's schema revision (None for an empty database).

    Raises
    ------
    InputError
        The revision is unknown to this railtwin (a database made by a newer version).
    """
    from alembic.runtime.migration import MigrationContext
    from alembic.script import ScriptDirectory

    with store.engine.connect() as conn:
        current = MigrationContext.configure(conn).get_current_revision()
    if current is not None:
        known = {s.revision for s in ScriptDirectory.from_config(
            _alembic_config()).walk_revisions()}
        if current not in known:
            raise InputError(f"database schema revision {current!r} is not known to this "
                             "railtwin (made by a newer version?); upgrade railtwin",
                             file=display_url(store.url), field="--db")
    return current


#: Key of the PostgreSQL advisory lock held while the schema is migrated.
_MIGRATION_LOCK = 0x7261696C  # "rail"


def upgrade_schema(store: Store, revision: str = "head") -> None:
    """Upgrade (or create) the schema to ``revision`` in one transaction.

    Concurrent callers are serialised (SQLite: ``BEGIN IMMEDIATE``; PostgreSQL: an advisory
    lock), and each re-reads the revision once it holds the lock, so two processes opening a
    new database at once both succeed. On SQLite, foreign keys are switched off while tables
    are rebuilt (a rebuilt parent table would otherwise cascade-delete its children) and
    checked before the commit.
    """
    from alembic import command

    with store.engine.connect() as conn:
        sqlite = conn.dialect.name == "sqlite"
        if sqlite:
            conn.connection.dbapi_connection.execute("PRAGMA foreign_keys = OFF")
        try:
            with conn.begin():
                if conn.dialect.name == "postgresql":
                    conn.exec_driver_sql(f"SELECT pg_advisory_xact_lock({_MIGRATION_LOCK})")
                command.upgrade(_alembic_config(conn), revision)
                if sqlite:
                    bad = conn.exec_driver_sql("PRAGMA foreign_key_check").fetchall()
                    if bad:
                        raise RuntimeError(f"schema upgrade broke foreign keys: {bad[:5]}")
        finally:
            if sqlite:
                conn.connection.dbapi_connection.execute("PRAGMA foreign_keys = ON")
    log.info("store %s: schema at %s", display_url(store.url), revision)


# --------------------------------------------------------------------------------------------
# Small helpers
# --------------------------------------------------------------------------------------------
def utcnow() -> dt.datetime:
    """Now, naive UTC (what the store's timestamp columns hold)."""
    return dt.datetime.now(dt.UTC).replace(tzinfo=None, microsecond=0)


def sha256_bytes(data: bytes) -> str:
    """SHA-256 (hex) of ``data``."""
    return hashlib.sha256(data).hexdigest()


def file_sha256(path) -> str:
    """SHA-256 (hex) of a file's bytes."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def jsonable(obj):
    """``obj`` with numpy scalars/arrays made Python and non-finite floats made strings.

    JSON (and PostgreSQL's JSONB) has no NaN or infinity: they are stored as ``"nan"``,
    ``"inf"``, ``"-inf"`` and read back by :func:`from_jsonable`.
    """
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple, np.ndarray)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        x = float(obj)
        if math.isfinite(x):
            return x
        return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if obj is pd.NaT:
        return None
    if isinstance(obj, (dt.date, dt.datetime, pd.Timestamp)):
        return obj.isoformat()
    if obj is None or isinstance(obj, str):
        return obj
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot store {type(obj).__name__} as JSON")


_NON_FINITE = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}


def from_jsonable(obj):
    """Inverse of :func:`jsonable` for non-finite floats (``"inf"`` -> ``inf``)."""
    if isinstance(obj, dict):
        return {k: from_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_jsonable(v) for v in obj]
    if isinstance(obj, str) and obj in _NON_FINITE:
        return _NON_FINITE[obj]
    return obj


def _float_or_none(x):
    """A float for the database: NaN becomes NULL (SQLite would store NULL anyway)."""
    if x is None:
        return None
    x = float(x)
    return None if math.isnan(x) else x


def _insert_ignore(conn: Connection, table: sa.Table, values: dict, key) -> None:
    """INSERT that does nothing when a row with the same unique ``key`` columns exists."""
    if conn.dialect.name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    else:
        from sqlalchemy.dialects.sqlite import insert
    conn.execute(insert(table).values(**values).on_conflict_do_nothing(index_elements=key))


def _lock_routes(conn: Connection, route_ids) -> None:
    """Serialise writers of the same routes (PostgreSQL advisory locks; SQLite already
    serialises every write transaction)."""
    if conn.dialect.name != "postgresql":
        return
    for rid in sorted(set(int(r) for r in route_ids)):
        conn.execute(sa.text("SELECT pg_advisory_xact_lock(CAST(:a AS integer), "
                             "CAST(:b AS integer))"),
                     {"a": _MIGRATION_LOCK, "b": rid})


# --------------------------------------------------------------------------------------------
# Routes
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class RouteVersion:
    """One stored version of a route file."""

    route_id: int
    version_id: int
    name: str
    content_hash: str
    start_m: float
    end_m: float
    new: bool = False


def route_name_for(path) -> str:
    """The name a route file is stored under: its file name without ``.csv``."""
    return Path(path).stem


def register_route(conn: Connection, path, *, name: str | None = None) -> RouteVersion:
    """Store a route file's version (by the SHA-256 of its bytes) inside transaction ``conn``.

    The file is validated with :func:`physics.track.load_route` first. Storing the same
    content again returns the existing version.

    Parameters
    ----------
    conn : sqlalchemy.engine.Connection
        An open transaction (``with store.begin() as conn``).
    path : str or pathlib.Path
        The route CSV.
    name : str, optional
        Route name (default: the file's stem, e.g. ``demo_heavy_haul_120km``).
    """
    from physics.track import load_route

    path = Path(path)
    route = load_route(path)
    content = path.read_bytes()
    digest = sha256_bytes(content)
    name = name or route_name_for(path)
    now = utcnow()
    # INSERT .. ON CONFLICT DO NOTHING, then SELECT: two writers storing the same route at
    # once both succeed (PostgreSQL waits for the other's commit; SQLite is serialised).
    _insert_ignore(conn, routes, {"name": name, "created_utc": now}, ["name"])
    route_id = conn.execute(sa.select(routes.c.id).where(routes.c.name == name)).scalar_one()
    _lock_routes(conn, [route_id])
    ver = conn.execute(sa.select(route_versions.c.id).where(
        route_versions.c.route_id == route_id,
        route_versions.c.content_hash == digest)).first()
    new = ver is None
    if new:
        version_id = conn.execute(route_versions.insert().values(
            route_id=route_id, content_hash=digest,
            content=content.decode("utf-8-sig"), file_name=str(path),
            start_m=route.start_m, end_m=route.end_m, n_rows=len(route.chainage_m),
            created_utc=now).returning(route_versions.c.id)).scalar_one()
        log.info("route %s: new version %s (%s)", name, version_id, digest[:12])
    else:
        version_id = ver.id
    return RouteVersion(route_id=route_id, version_id=version_id, name=name,
                        content_hash=digest, start_m=route.start_m, end_m=route.end_m, new=new)


def latest_route_versions(conn: Connection, names=None) -> dict:
    """``{name: RouteVersion}`` of the newest stored version of each route (or of ``names``)."""
    rv, r = route_versions, routes
    newest = (sa.select(rv.c.route_id, sa.func.max(rv.c.id).label("vid"))
              .group_by(rv.c.route_id).subquery())
    q = (sa.select(r.c.id, r.c.name, rv.c.id.label("vid"), rv.c.content_hash, rv.c.start_m,
                   rv.c.end_m)
         .join(newest, newest.c.route_id == r.c.id).join(rv, rv.c.id == newest.c.vid))
    if names is not None:
        q = q.where(r.c.name.in_(list(names)))
    return {row.name: RouteVersion(route_id=row.id, version_id=row.vid, name=row.name,
                                   content_hash=row.content_hash, start_m=row.start_m,
                                   end_m=row.end_m)
            for row in conn.execute(q)}


def list_routes(store: Store) -> pd.DataFrame:
    """One row per stored route version: ``name, version_id, content_hash, start_m, end_m,
    n_rows, file_name, created_utc``."""
    rv, r = route_versions, routes
    q = (sa.select(r.c.name, rv.c.id.label("version_id"), rv.c.content_hash, rv.c.start_m,
                   rv.c.end_m, rv.c.n_rows, rv.c.file_name, rv.c.created_utc)
         .join(rv, rv.c.route_id == r.c.id).order_by(r.c.name, rv.c.id))
    with store.engine.connect() as conn:
        return pd.DataFrame(conn.execute(q).mappings().all(),
                            columns=["name", "version_id", "content_hash", "start_m", "end_m",
                                     "n_rows", "file_name", "created_utc"])


def route_content(store: Store, version_id: int) -> str:
    """The text of a stored route version (write it to a file to load it with physics.track)."""
    with store.engine.connect() as conn:
        text = conn.execute(sa.select(route_versions.c.content).where(
            route_versions.c.id == int(version_id))).scalar()
    if text is None:
        raise InputError(f"no route version {version_id} in the store", field="route")
    return text


# --------------------------------------------------------------------------------------------
# Field records (written by surrogate.ingest)
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class _RecordKind:
    table: sa.Table
    key: tuple      # natural key columns besides route_id
    values: tuple   # stored value columns compared on a re-ingest


RECORD_KINDS = {
    "grinding": _RecordKind(grinding, ("date", "rail", "start_m", "end_m"),
                            ("metal_removed_m",)),
    "inspections": _RecordKind(inspections, ("date", "chainage_m", "rail", "method"),
                               ("severity", "crack_depth_m")),
    "traffic": _RecordKind(traffic, ("start_date", "end_date", "train"),
                           ("passes", "traffic_mass_kg")),
}


def _same(a, b) -> bool:
    if a is None or (isinstance(a, float) and math.isnan(a)):
        return b is None or (isinstance(b, float) and math.isnan(b))
    if b is None or (isinstance(b, float) and math.isnan(b)):
        return False
    if isinstance(a, (float, np.floating)) or isinstance(b, (float, np.floating)):
        return float(a) == float(b)
    return a == b


def _record_ingest(conn, kind, file, file_hash, n_records, n_new) -> int:
    return conn.execute(ingests.insert().values(
        kind=kind, file_name=str(file), file_hash=file_hash, n_records=int(n_records),
        n_new=int(n_new), ingested_utc=utcnow()).returning(ingests.c.id)).scalar_one()


def add_records(conn: Connection, kind: str, records: pd.DataFrame, *, file, file_hash: str,
                route_ids: dict) -> tuple[int, int]:
    """Store validated field records of ``kind`` inside transaction ``conn``.

    Parameters
    ----------
    conn : sqlalchemy.engine.Connection
        An open transaction; on an error the caller's transaction is rolled back whole.
    kind : {"grinding", "inspections", "traffic"}
        Record kind (the columns of its table, SI, plus ``route``, the route name).
    records : pandas.DataFrame
        Validated records, index = the file's line numbers (for messages).
    file : str or pathlib.Path
        The file, for messages and the ingest log.
    file_hash : str
        SHA-256 of the file (the ingest log).
    route_ids : dict
        ``{route name: route id}`` of the routes the records name.

    Returns
    -------
    n_new, n_existing : int
        Records stored now, records already stored with the same values (natural keys).

    Raises
    ------
    InputError
        A record whose natural key is stored with other values (naming the file, line and
        field), or, for traffic, a period overlapping a stored period of the same route and
        train.
    """
    spec = RECORD_KINDS[kind]
    table = spec.table
    _lock_routes(conn, route_ids.values())
    key = ("route_id", *spec.key)
    frame = records.copy()
    frame["route_id"] = frame["route"].map(route_ids).astype(int)
    frame["_line"] = frame.index
    lines = frame.index.to_numpy()
    route_list = sorted(set(frame["route_id"]))
    existing = _frame(conn.execute(
        sa.select(*[table.c[c] for c in key + spec.values], table.c.ingest_id)
        .where(table.c.route_id.in_(route_list))), [*key, *spec.values, "ingest_id"])
    stored = {tuple(r[c] for c in key): r for r in existing.to_dict("records")}
    new_rows, n_existing = [], 0
    for line, rec in zip(lines, frame.to_dict("records"), strict=True):
        k = tuple(rec[c] for c in key)
        old = stored.get(k)
        if old is None:
            new_rows.append(rec)
            stored[k] = rec
            continue
        for col in spec.values:
            if not _same(old[col], rec[col]):
                raise InputError(f"differs from the stored record with the same "
                                 f"{', '.join(spec.key)} ({col} = {old[col]!r} stored, "
                                 f"{rec[col]!r} here); a record cannot be changed by "
                                 "re-ingesting", file=file, row=int(line), field=_field(col))
        n_existing += 1
    if kind == "traffic":
        _check_traffic_overlap(existing, new_rows, file=file)
    ingest_id = _record_ingest(conn, kind, file, file_hash, len(frame), len(new_rows))
    if new_rows:
        cols = [c.name for c in table.columns if c.name not in ("id", "ingest_id")]
        conn.execute(table.insert(), [
            {**{c: _db_value(r[c]) for c in cols}, "ingest_id": ingest_id} for r in new_rows])
    return len(new_rows), n_existing


def _db_value(x):
    if isinstance(x, (np.floating, float)):
        return _float_or_none(x)
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, pd.Timestamp):
        return x.date()
    return x


#: Stored column -> the file's column, for messages.
_FILE_FIELD = {"metal_removed_m": "metal_removed_mm", "crack_depth_m": "crack_depth_mm",
               "traffic_mass_kg": "mgt", "start_date": "date"}


def _field(col: str) -> str:
    return _FILE_FIELD.get(col, col)


def _check_traffic_overlap(existing: pd.DataFrame, new_rows: list, *, file) -> None:
    """Refuse a traffic period overlapping another of the same route and train (it would be
    counted twice)."""
    if not new_rows:
        return
    periods = {}
    for r in existing.to_dict("records"):
        periods.setdefault((r["route_id"], r["train"]), []).append(
            (r["start_date"], r["end_date"], None))
    for r in new_rows:
        periods.setdefault((r["route_id"], r["train"]), []).append(
            (r["start_date"], r["end_date"], r))
    for (_, train), spans in periods.items():
        spans.sort(key=lambda s: (s[0], s[1]))
        for (s0, e0, r0), (s1, e1, r1) in zip(spans, spans[1:], strict=False):
            if s1 <= e0 and (r0 is not None or r1 is not None):
                rec = r1 if r1 is not None else r0
                who = f"train {train!r}" if train else "MGT without a train"
                raise InputError(f"traffic period {s1}..{e1} overlaps {s0}..{e0} of the same "
                                 f"route and {who} (it would be counted twice)", file=file,
                                 row=int(rec["_line"]), field="date")


def add_operation_log(conn: Connection, meta: dict, samples: pd.DataFrame, *, file,
                      file_hash: str, route_id: int) -> tuple[int, int]:
    """Store one operation log (a locomotive event recorder's run) inside ``conn``.

    Parameters
    ----------
    meta : dict
        ``date`` (datetime.date), ``train``, ``run_key`` (natural key with route, date and
        train) and any other header values (stored as JSON).
    samples : pandas.DataFrame
        ``time_s, chainage_m, speed_m_s, notch`` (SI), validated.

    Returns
    -------
    n_new, n_existing : int
        Samples stored now, and samples of the same run already stored (0 or all).
    """
    _lock_routes(conn, [route_id])
    ol = operation_logs
    old = conn.execute(sa.select(ol.c.id, ol.c.n_samples).where(
        ol.c.route_id == route_id, ol.c.date == meta["date"], ol.c.train == meta["train"],
        ol.c.run_key == meta["run_key"])).first()
    n = len(samples)
    if old is not None:
        _record_ingest(conn, "runs", file, file_hash, n, 0)
        return 0, int(old.n_samples)
    ingest_id = _record_ingest(conn, "runs", file, file_hash, n, n)
    extra = {k: v for k, v in meta.items() if k not in ("date", "train", "run_key")}
    t = samples["time_s"].to_numpy(float)
    s = samples["chainage_m"].to_numpy(float)
    log_id = conn.execute(ol.insert().values(
        route_id=route_id, date=meta["date"], train=meta["train"], run_key=meta["run_key"],
        n_samples=n, start_chainage_m=float(s[0]), end_chainage_m=float(s[-1]),
        duration_s=float(t[-1] - t[0]), meta=jsonable(extra), ingest_id=ingest_id)
        .returning(ol.c.id)).scalar_one()
    conn.execute(operation_log_samples.insert(), [
        {"log_id": log_id, "time_s": float(a), "chainage_m": float(b), "speed_m_s": float(c),
         "notch": int(d)}
        for a, b, c, d in zip(t, s, samples["speed_m_s"].to_numpy(float),
                              samples["notch"].to_numpy(int), strict=True)])
    return n, 0


def _route_id(conn, route: str) -> int:
    rid = conn.execute(sa.select(routes.c.id).where(routes.c.name == route)).scalar()
    if rid is None:
        known = conn.execute(sa.select(routes.c.name).order_by(routes.c.name)).scalars().all()
        raise InputError(f"route {route!r} is not in the store (known: {known})",
                         field="route")
    return int(rid)


def _frame(result, columns) -> pd.DataFrame:
    """A query result as a DataFrame (rows as plain tuples: pandas probes SQLAlchemy rows for
    attributes, which is slow)."""
    return pd.DataFrame.from_records([tuple(r) for r in result], columns=columns)


def _read(store: Store, query, columns) -> pd.DataFrame:
    with store.engine.connect() as conn:
        return _frame(conn.execute(query), columns)


def records(store: Store, kind: str, route: str) -> pd.DataFrame:
    """The stored records of ``kind`` (grinding, inspections, traffic) for ``route`` (SI).

    Columns: the kind's natural key and values (see :data:`RECORD_KINDS`), sorted by them.
    """
    spec = RECORD_KINDS[kind]
    cols = [*spec.key, *spec.values]
    with store.engine.connect() as conn:
        rid = _route_id(conn, route)
        q = (sa.select(*[spec.table.c[c] for c in cols]).where(spec.table.c.route_id == rid)
             .order_by(*[spec.table.c[c] for c in spec.key]))
        return _frame(conn.execute(q), cols)


def operation_logs_table(store: Store, route: str | None = None) -> pd.DataFrame:
    """One row per stored operation log: ``log_id, route, date, train, run_key, n_samples,
    start_chainage_m, end_chainage_m, duration_s, meta``."""
    ol, r = operation_logs, routes
    q = (sa.select(ol.c.id.label("log_id"), r.c.name.label("route"), ol.c.date, ol.c.train,
                   ol.c.run_key, ol.c.n_samples, ol.c.start_chainage_m, ol.c.end_chainage_m,
                   ol.c.duration_s, ol.c.meta)
         .join(r, r.c.id == ol.c.route_id).order_by(ol.c.date, ol.c.id))
    if route is not None:
        q = q.where(r.c.name == route)
    return _read(store, q, ["log_id", "route", "date", "train", "run_key", "n_samples",
                            "start_chainage_m", "end_chainage_m", "duration_s", "meta"])


def operation_log_samples_table(store: Store, log_id: int) -> pd.DataFrame:
    """The samples of one operation log: ``time_s, chainage_m, speed_m_s, notch`` (SI)."""
    s = operation_log_samples
    q = (sa.select(s.c.time_s, s.c.chainage_m, s.c.speed_m_s, s.c.notch)
         .where(s.c.log_id == int(log_id)).order_by(s.c.time_s))
    return _read(store, q, ["time_s", "chainage_m", "speed_m_s", "notch"])


def list_ingests(store: Store) -> pd.DataFrame:
    """The ingest log: ``id, kind, file_name, file_hash, n_records, n_new, ingested_utc``."""
    cols = ["id", "kind", "file_name", "file_hash", "n_records", "n_new", "ingested_utc"]
    return _read(store, sa.select(*[ingests.c[c] for c in cols]).order_by(ingests.c.id), cols)


# --------------------------------------------------------------------------------------------
# Scans
# --------------------------------------------------------------------------------------------
def _check_segments(segments: pd.DataFrame) -> pd.DataFrame:
    """Validate a scan's segment table (see :func:`save_scan`); return a clean copy."""
    if not isinstance(segments, pd.DataFrame):
        raise InputError("segments must be a pandas DataFrame", field="segments")
    missing = [c for c in SEGMENT_REQUIRED if c not in segments.columns]
    if missing:
        raise InputError(f"segments lack column(s) {missing}; required are "
                         f"{list(SEGMENT_REQUIRED)}", field=missing[0])
    if len(segments) == 0:
        raise InputError("a scan needs at least one segment", field="segments")
    seg = segments.reset_index(drop=True).copy()
    rail = seg["rail"].astype(str)
    bad = ~rail.isin(RAILS)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"rail must be one of {list(RAILS)}, got {seg['rail'][i]!r}",
                         file="segments", row=i + 1, field="rail")
    seg["rail"] = rail
    for col in ("start_m", "end_m", "damage_per_pass", "damage_per_mgt"):
        try:
            v = seg[col].to_numpy(dtype=float)
        except (TypeError, ValueError):
            raise InputError("must be numbers", file="segments", field=col) from None
        if not np.all(np.isfinite(v)):
            i = int(np.flatnonzero(~np.isfinite(v))[0])
            raise InputError(f"must be finite, got {v[i]!r}", file="segments", row=i + 1,
                             field=col)
        seg[col] = v
    short = seg["end_m"].to_numpy() <= seg["start_m"].to_numpy()
    if short.any():
        i = int(np.flatnonzero(short)[0])
        raise InputError("end_m must be > start_m", file="segments", row=i + 1, field="end_m")
    dup = seg.duplicated(["rail", "start_m"])
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        raise InputError("two segments with the same rail and start_m", file="segments",
                         row=i + 1, field="start_m")
    for r in RAILS:
        part = seg.loc[seg["rail"] == r].sort_values("start_m")
        overlap = part["start_m"].to_numpy()[1:] < part["end_m"].to_numpy()[:-1] - 1e-9
        if overlap.any():
            i = int(part.index[1:][overlap][0])
            raise InputError(f"segments of the {r} rail overlap", file="segments", row=i + 1,
                             field="start_m")
    if "severity" in seg.columns:
        sev = seg["severity"]
        bad = ~(sev.isna() | sev.astype(str).isin(SEVERITY_LEVELS))
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise InputError(f"severity must be one of {list(SEVERITY_LEVELS)}, got "
                             f"{sev[i]!r}", file="segments", row=i + 1, field="severity")
    return seg


def _column_kind(col: pd.Series) -> str:
    """How an extra segment column is restored by :func:`load_scan`."""
    if pd.api.types.is_bool_dtype(col):
        return "bool"
    if pd.api.types.is_datetime64_any_dtype(col):
        return "datetime"
    if pd.api.types.is_numeric_dtype(col):
        return "float"
    return "str"


def _restore_kind(col: pd.Series, kind: str) -> pd.Series:
    if kind == "datetime":
        return pd.to_datetime(col)
    if kind == "float":
        return pd.to_numeric(col).astype(float)
    if kind == "bool":
        return col.astype(bool)
    return col


def save_scan(store: Store, *, route, train: str, segments: pd.DataFrame,
              physics_version: str, model_version: str | None = None,
              model_hash: str | None = None, train_hash: str | None = None,
              train_mass_kg: float | None = None, settings: dict | None = None,
              wall_time_s: float | None = None, calibration_id: int | None = None,
              created_utc: dt.datetime | None = None) -> int:
    """Save a route scan (its metadata and every segment row) in one transaction.

    Parameters
    ----------
    store : Store
        The open store.
    route : str or pathlib.Path
        The route file the scan ran on (its version is stored by content hash, or found).
    train : str
        The train's name (what traffic records call it, e.g. ``ahmad2023_4l160w``).
    segments : pandas.DataFrame
        One row per segment and rail: ``start_m, end_m`` [m], ``rail`` ("left"/"right"),
        ``damage_per_pass`` (Miner damage of one train pass on that rail segment [-]),
        ``damage_per_mgt`` (the same per MGT of that train's traffic [1/MGT]); optional
        named columns :data:`SEGMENT_OPTIONAL`; any other column is kept in ``extra`` (JSON;
        NaN/inf kept).
    physics_version : str
        :func:`surrogate.generate.physics_version` of the run.
    model_version, model_hash : str, optional
        The surrogate used (registry version, SHA-256 of its weights).
    train_hash, train_mass_kg : optional
        SHA-256 of the train file; the train's gross mass [kg].
    settings : dict, optional
        The scan's settings (JSON-able: numbers, strings, lists, dicts).
    wall_time_s : float, optional
        Run time [s].
    calibration_id : int, optional
        The damage calibration applied (``damage_calibrations.id``).
    created_utc : datetime, optional
        When the scan ran (naive UTC; default now).

    Returns
    -------
    int
        The scan's id.

    Raises
    ------
    InputError
        A bad segment table (missing column, unknown rail, non-finite value, end <= start,
        duplicate or overlapping segments), a bad route file or settings that are not JSON.
    """
    seg = _check_segments(segments)
    if not isinstance(train, str) or not train.strip():
        raise InputError("train must be a non-empty name", field="train")
    try:
        settings_json = jsonable(settings or {})
    except TypeError as exc:
        raise InputError(str(exc), field="settings") from None
    extra_cols = [c for c in seg.columns if c not in SEGMENT_REQUIRED + SEGMENT_OPTIONAL]
    kinds = {c: _column_kind(seg[c]) for c in extra_cols}
    named = [c for c in SEGMENT_OPTIONAL if c in seg.columns]
    rows = []
    extra_values = seg[extra_cols].to_dict("records") if extra_cols else None
    base = seg[list(SEGMENT_REQUIRED) + named].to_dict("records")
    for i, rec in enumerate(base):
        row = {"start_m": rec["start_m"], "end_m": rec["end_m"], "rail": rec["rail"],
               "damage_per_pass": rec["damage_per_pass"],
               "damage_per_mgt": rec["damage_per_mgt"]}
        for c in named:
            v = rec[c]
            if c == "severity":
                row[c] = None if v is None or (isinstance(v, float) and math.isnan(v)) \
                    else str(v)
            else:
                row[c] = _float_or_none(v)
        try:
            row["extra"] = jsonable(extra_values[i]) if extra_values else None
        except TypeError as exc:
            raise InputError(str(exc), file="segments", row=i + 1, field="extra") from None
        rows.append(row)
    with store.begin() as conn:
        rv = register_route(conn, route)
        scan_id = conn.execute(scans.insert().values(
            route_version_id=rv.version_id, train=train.strip(), train_hash=train_hash,
            train_mass_kg=_float_or_none(train_mass_kg), model_version=model_version,
            model_hash=model_hash, physics_version=str(physics_version),
            settings=settings_json, wall_time_s=_float_or_none(wall_time_s),
            n_segments=len(rows), segment_columns=kinds, calibration_id=calibration_id,
            created_utc=created_utc or utcnow()).returning(scans.c.id)).scalar_one()
        for row in rows:
            row["scan_id"] = scan_id
        conn.execute(segment_results.insert(), rows)
    log.info("scan %s saved: route %s, train %s, %d segments", scan_id, rv.name, train,
             len(rows))
    return int(scan_id)


_SCAN_COLUMNS = ["scan_id", "route", "route_version_id", "content_hash", "train", "train_hash",
                 "train_mass_kg", "model_version", "model_hash", "physics_version",
                 "settings", "wall_time_s", "n_segments", "segment_columns", "calibration_id",
                 "created_utc"]


def _scan_query():
    s, rv, r = scans, route_versions, routes
    return (sa.select(s.c.id.label("scan_id"), r.c.name.label("route"), s.c.route_version_id,
                      rv.c.content_hash, s.c.train, s.c.train_hash, s.c.train_mass_kg,
                      s.c.model_version, s.c.model_hash, s.c.physics_version, s.c.settings,
                      s.c.wall_time_s, s.c.n_segments, s.c.segment_columns, s.c.calibration_id,
                      s.c.created_utc)
            .join(rv, rv.c.id == s.c.route_version_id).join(r, r.c.id == rv.c.route_id))


def list_scans(store: Store, route: str | None = None, train: str | None = None) -> pd.DataFrame:
    """The stored scans (newest last), optionally of one route (name) and train."""
    q = _scan_query().order_by(scans.c.id)
    if route is not None:
        q = q.where(routes.c.name == route)
    if train is not None:
        q = q.where(scans.c.train == train)
    return _read(store, q, _SCAN_COLUMNS)


def load_scan(store: Store, scan_id: int) -> tuple[dict, pd.DataFrame]:
    """A stored scan: ``(metadata dict, segments DataFrame)``.

    The segments come back with the named columns, then the ``extra`` columns, sorted by rail
    and ``start_m``; NULL numbers are NaN.
    """
    with store.engine.connect() as conn:
        meta = conn.execute(_scan_query().where(scans.c.id == int(scan_id))).mappings().first()
        if meta is None:
            raise InputError(f"no scan {scan_id} in the store", field="scan")
        cols = [c.name for c in segment_results.columns if c.name != "scan_id"]
        frame = _frame(conn.execute(sa.select(*[segment_results.c[c] for c in cols]).where(
            segment_results.c.scan_id == int(scan_id)).order_by(
            segment_results.c.rail, segment_results.c.start_m)), cols)
    extra = frame.pop("extra")
    if extra.notna().any():
        decoded = pd.DataFrame([from_jsonable(e) if e else {} for e in extra],
                               index=frame.index)
        for col, kind in (meta["segment_columns"] or {}).items():
            if col in decoded.columns:
                decoded[col] = _restore_kind(decoded[col], kind)
        frame = pd.concat([frame, decoded], axis=1)
    for c in cols:
        if c not in ("rail", "severity", "extra"):
            frame[c] = pd.to_numeric(frame[c]).astype(float)
    drop = [c for c in SEGMENT_OPTIONAL if not frame[c].notna().any()]
    return dict(meta), frame.drop(columns=drop)


def scan_rates(store: Store, scan_id: int) -> pd.DataFrame:
    """A stored scan's ``start_m, end_m, rail, damage_per_pass, damage_per_mgt`` (what the
    damage state needs; faster than :func:`load_scan`)."""
    cols = ["start_m", "end_m", "rail", "damage_per_pass", "damage_per_mgt"]
    with store.engine.connect() as conn:
        frame = _frame(conn.execute(sa.select(*[segment_results.c[c] for c in cols]).where(
            segment_results.c.scan_id == int(scan_id)).order_by(
            segment_results.c.rail, segment_results.c.start_m)), cols)
    if frame.empty:
        raise InputError(f"no scan {scan_id} in the store (or it has no segments)",
                         field="scan")
    return frame


# --------------------------------------------------------------------------------------------
# Damage state (the paper's section 7: Miner sum since the last grinding)
# --------------------------------------------------------------------------------------------
def remap_segments(source: pd.DataFrame, target: pd.DataFrame, columns) -> pd.DataFrame:
    """Length-weighted means of per-segment values on another segment grid, per rail.

    Parameters
    ----------
    source : pandas.DataFrame
        ``start_m, end_m, rail`` and ``columns``; segments of one rail must not overlap.
    target : pandas.DataFrame
        ``start_m, end_m, rail``: the grid to map to.
    columns : sequence of str
        Value columns (per-length means, e.g. damage per pass of a segment).

    Returns
    -------
    pandas.DataFrame
        ``target``'s rows with ``columns`` added.

    Raises
    ------
    InputError
        A target segment not wholly covered by the source (``field='start_m'``).

    Notes
    -----
    v_t = ∫ v ds / (e_t − s_t) over the target segment, v piecewise constant on the source
    segments (exact by cumulative integrals). Identical grids give the values unchanged.
    """
    out = target[["start_m", "end_m", "rail"]].reset_index(drop=True).copy()
    for col in columns:
        out[col] = np.nan
    for rail in RAILS:
        t_mask = (out["rail"] == rail).to_numpy()
        if not t_mask.any():
            continue
        src = source.loc[source["rail"] == rail].sort_values("start_m")
        ts = out.loc[t_mask, "start_m"].to_numpy(float)
        te = out.loc[t_mask, "end_m"].to_numpy(float)
        s0 = src["start_m"].to_numpy(float)
        s1 = src["end_m"].to_numpy(float)
        if len(s0) == len(ts) and np.array_equal(np.sort(ts), s0) and \
                np.array_equal(te[np.argsort(ts)], s1):
            order = np.argsort(ts)
            for col in columns:
                vals = np.empty(len(ts))
                vals[order] = src[col].to_numpy(float)
                out.loc[t_mask, col] = vals
            continue
        edges = np.unique(np.concatenate([s0, s1, ts, te]))
        mid = 0.5 * (edges[:-1] + edges[1:])
        k = np.searchsorted(s0, mid, side="right") - 1
        inside = (k >= 0) & (mid < s1[np.clip(k, 0, None)]) if len(s0) else \
            np.zeros(len(mid), bool)
        width = np.diff(edges)
        cover = np.concatenate([[0.0], np.cumsum(np.where(inside, width, 0.0))])
        c_t = np.interp(te, edges, cover) - np.interp(ts, edges, cover)
        short = c_t < (te - ts) * (1.0 - 1e-9)
        if short.any():
            i = int(np.flatnonzero(short)[0])
            raise InputError(f"segment {ts[i]:.1f}-{te[i]:.1f} m of the {rail} rail is not "
                             f"covered by the scan (it covers "
                             f"{s0.min() if len(s0) else 0:.1f}-"
                             f"{s1.max() if len(s1) else 0:.1f} m)", field="start_m")
        for col in columns:
            v = src[col].to_numpy(float)
            val = np.where(inside, v[np.clip(k, 0, None)] if len(v) else 0.0, 0.0)
            integral = np.concatenate([[0.0], np.cumsum(val * width)])
            out.loc[t_mask, col] = (np.interp(te, edges, integral)
                                    - np.interp(ts, edges, integral)) / (te - ts)
    return out


def _ordinal(d) -> int:
    if isinstance(d, pd.Timestamp):
        d = d.date()
    if isinstance(d, dt.datetime):
        d = d.date()
    return d.toordinal()


#: Largest number of (time step x rail part) values held at once by :func:`accumulated_damage`.
_BLOCK_VALUES = 8_000_000


def accumulated_damage(segments: pd.DataFrame, rates: dict, traffic_rows: pd.DataFrame,
                       grinding_rows: pd.DataFrame, as_of) -> pd.DataFrame:
    """Miner damage per segment and rail at the end of day ``as_of``, reset by grinding.

    A pure function (the store's :func:`damage_state` feeds it).

    Parameters
    ----------
    segments : pandas.DataFrame
        The grid: ``start_m, end_m, rail``.
    rates : dict
        ``{train: (damage_per_pass, damage_per_mgt)}``, arrays on the grid's rows [-], [1/MGT].
        Traffic without a train (:data:`ANY_TRAIN`, ``""``) uses the entry ``""``.
    traffic_rows : pandas.DataFrame
        ``start_date, end_date, train, passes, traffic_mass_kg`` (one of the last two per row;
        the amount is spread evenly over the days ``start_date..end_date``, inclusive).
    grinding_rows : pandas.DataFrame
        ``date, rail, start_m, end_m``.
    as_of : datetime.date
        The state at the end of this day (its traffic included).

    Returns
    -------
    pandas.DataFrame
        ``start_m, end_m, rail, damage`` [-] (1 = a visible 2 mm crack), ``last_ground``
        (datetime64; NaT if any part of the segment has no grinding on record).

    Notes
    -----
    Per time step i (the days between consecutive traffic and grinding dates), per rail part
    j: D_ij = max(0, R_ij · D_(i−1)j + Σ_trains n_i · d_j) with R = 0 where the part is ground
    at the start of the step (:func:`physics.damage.accumulate_rcf`; the paper, section 7:
    after grinding the RCF is set to zero). Conventions:

    - A grinding on day D happens before that day's traffic; the state "as of" D includes
      D's traffic. History starts from zero damage at the first record.
    - Damage per pass is taken uniform along a segment. A segment is split into parts at the
      ends of the ground extents; a partly ground segment reports the largest damage of its
      parts (its unground part keeps its cracks: the conservative choice for grinding
      advice) and the oldest ``last_ground`` of its parts.
    - Within one step, the increments of all trains are summed before the clip at zero
      (wear of one train removing another's cracks on the same day); steps are days or
      longer, so the order of trains within a day is not resolved.
    - The rates of today's scan are applied to the whole history (the train, model and
      track are taken as they are now).

    Where every train's increment on a part has one sign the clip is trivial and the sum is
    closed-form, D_j = max(0, Σ_k d_kj · N_kj) with N_kj the traffic of channel k since the
    part's last grinding; only parts with both signs are summed step by step.
    """
    seg = segments[["start_m", "end_m", "rail"]].reset_index(drop=True)
    as_of_o = _ordinal(as_of)
    trf = traffic_rows.copy()
    if len(trf):
        trf["s"] = [_ordinal(d) for d in trf["start_date"]]
        trf["e"] = [_ordinal(d) for d in trf["end_date"]]
        trf = trf.loc[trf["s"] <= as_of_o]
    grd = grinding_rows.copy()
    if len(grd):
        grd["d"] = [_ordinal(d) for d in grd["date"]]
        grd = grd.loc[grd["d"] <= as_of_o]

    # Time steps: [b_i, b_(i+1)) between the dates where the traffic or the rail changes.
    marks = [as_of_o + 1]
    if len(trf):
        marks += list(trf["s"]) + [min(e, as_of_o) + 1 for e in trf["e"]]
    if len(grd):
        marks += list(grd["d"])
    bounds = np.unique(np.asarray(marks, dtype=np.int64))
    n_steps = max(len(bounds) - 1, 0)
    step_days = np.diff(bounds).astype(float)

    # Channels: (amount per step [passes or MGT], rate per segment) for each train and kind.
    channels = []
    if len(trf) and n_steps:
        for train, rows in trf.groupby("train", sort=True):
            if train not in rates:
                raise InputError(f"no damage rates for train {train!r}", field="train")
            dpp, dpm = (np.asarray(a, dtype=float) for a in rates[train])
            for amount_col, rate in (("passes", dpp), ("traffic_mass_kg", dpm)):
                amt = pd.to_numeric(rows[amount_col], errors="coerce").to_numpy(dtype=float)
                use = np.isfinite(amt)
                if not use.any():
                    continue
                if amount_col == "traffic_mass_kg":
                    amt = amt / 1e9  # kg -> MGT (rates are per MGT)
                days_total = (rows["e"] - rows["s"] + 1).to_numpy(float)
                per_day = np.where(use, np.nan_to_num(amt) / days_total, 0.0)
                i0 = np.searchsorted(bounds, rows["s"].to_numpy())
                i1 = np.searchsorted(bounds, np.minimum(rows["e"].to_numpy(), as_of_o) + 1)
                density = np.zeros(n_steps + 1)
                np.add.at(density, i0, per_day)
                np.add.at(density, i1, -per_day)
                amount = np.cumsum(density)[:n_steps] * step_days
                channels.append((amount, rate))

    # Rail parts: each segment split at the ground extents' ends on its rail; the date of the
    # last grinding over each part (parts of one rail are contiguous and sorted).
    part_seg, part_s, part_e, part_last = [], [], [], []
    never_o = np.iinfo(np.int64).min
    for rail in RAILS:
        idx = np.flatnonzero((seg["rail"] == rail).to_numpy())
        if not len(idx):
            continue
        idx = idx[np.argsort(seg["start_m"].to_numpy()[idx], kind="stable")]
        mine = grd.loc[grd["rail"] == rail] if len(grd) else grd
        cuts = (np.unique(np.concatenate([mine["start_m"].to_numpy(float),
                                          mine["end_m"].to_numpy(float)]))
                if len(mine) else np.empty(0))
        a = seg["start_m"].to_numpy(float)[idx]
        b = seg["end_m"].to_numpy(float)[idx]
        pts = np.unique(np.concatenate([a, b, cuts]))
        mid = 0.5 * (pts[:-1] + pts[1:])
        k = np.searchsorted(a, mid, side="right") - 1
        valid = (k >= 0) & (mid < b[np.clip(k, 0, None)])
        rs, re_, rseg = pts[:-1][valid], pts[1:][valid], idx[k[valid]]
        last = np.full(len(rs), never_o, dtype=np.int64)
        for g in mine.itertuples():
            j0 = np.searchsorted(rs, g.start_m - 1e-9, "left")
            j1 = np.searchsorted(re_, g.end_m + 1e-9, "right")
            hit = slice(j0, j1)
            cover = (rs[hit] >= g.start_m - 1e-9) & (re_[hit] <= g.end_m + 1e-9)
            last[hit] = np.where(cover, np.maximum(last[hit], g.d), last[hit])
        part_seg.append(rseg)
        part_s.append(rs)
        part_e.append(re_)
        part_last.append(last)
    if part_seg:
        part_seg = np.concatenate(part_seg)
        part_last = np.concatenate(part_last)
    else:
        part_seg = np.zeros(0, dtype=np.int64)
        part_last = np.zeros(0, dtype=np.int64)
    n_parts = len(part_seg)

    # A part counts from the step of its last grinding (damage reset to zero there).
    k0 = np.where(part_last == never_o, 0, np.searchsorted(bounds, np.maximum(part_last, 0)))
    damage_part = np.zeros(n_parts)
    if channels and n_parts:
        amounts = np.stack([c[0] for c in channels])            # (channels, steps)
        rate_seg = np.stack([c[1] for c in channels])           # (channels, segments)
        cum = np.concatenate([np.zeros((len(channels), 1)), np.cumsum(amounts, axis=1)], axis=1)
        since = cum[:, [n_steps]] - cum[:, k0]                   # (channels, parts)
        rp = rate_seg[:, part_seg]
        active = since > 0
        mixed = (np.any(active & (rp > 0), axis=0) & np.any(active & (rp < 0), axis=0))
        # One sign of increment: the clip at zero is trivial (all >= 0: a plain sum; all <= 0:
        # zero), so the closed form holds.
        damage_part = np.maximum(0.0, np.sum(rp * since, axis=0))
        cols = np.flatnonzero(mixed)
        if cols.size:
            # Wear and crack growth on the same rail part: sum step by step with the clip
            # (physics.damage.accumulate_rcf), from each part's last grinding on.
            block = max(1, _BLOCK_VALUES // max(n_steps, 1))
            steps = np.arange(n_steps)[:, None]
            for j0 in range(0, cols.size, block):
                c = cols[j0:j0 + block]
                inc = amounts.T @ rp[:, c]                      # (steps, block)
                inc[steps < k0[c][None, :]] = 0.0
                damage_part[c] = accumulate_rcf(inc, 1.0)[-1]
    order = np.argsort(part_seg, kind="stable")
    starts = np.flatnonzero(np.r_[True, np.diff(part_seg[order]) != 0])
    damage = np.maximum.reduceat(damage_part[order], starts) if n_parts else np.zeros(0)
    last_seg = (np.minimum.reduceat(part_last[order], starts) if n_parts
                else np.zeros(0, np.int64))
    out = seg.copy()
    out["damage"] = damage
    never = last_seg == never_o
    out["last_ground"] = pd.to_datetime(
        [None if nv else dt.date.fromordinal(int(o)) for nv, o in zip(never, last_seg,
                                                                     strict=True)])
    return out


def damage_state(store: Store, route: str, as_of=None, *, segments: pd.DataFrame | None = None,
                 rates: dict | None = None, scans_by_train: dict | None = None,
                 reference_scan: int | None = None) -> pd.DataFrame:
    """Accumulated Miner damage per segment and rail since its last grinding, as of a date.

    What ``railtwin scan --db`` passes to the scan as its initial damage.

    Parameters
    ----------
    store : Store
        The open store.
    route : str
        Route name (as stored; a route file's stem).
    as_of : datetime.date or str, optional
        The state at the end of this day (default: today, UTC).
    segments : pandas.DataFrame, optional
        The grid to report on (``start_m, end_m, rail``; e.g. today's scan's); default the
        grid of the reference (the only table in ``rates``, else the reference scan). Rates
        on another grid are length-weighted (:func:`remap_segments`).
    rates : dict, optional
        ``{train: table}`` of damage rates not (yet) stored, e.g. today's scan's: tables with
        ``start_m, end_m, rail, damage_per_pass, damage_per_mgt``. They take precedence over
        stored scans of the same train; the key ``""`` sets the rates of traffic given as MGT
        without a train.
    scans_by_train : dict, optional
        ``{train: scan_id}`` of stored scans to use; default, for each train in the traffic
        and not in ``rates``, its newest stored scan on this route.
    reference_scan : int, optional
        The stored scan whose ``damage_per_mgt`` applies to MGT without a train, when
        ``rates`` has no ``""``. Default: the only train in ``rates`` if there is one, else
        the newest scan on this route.

    Returns
    -------
    pandas.DataFrame
        ``start_m, end_m, rail, damage, last_ground`` (see :func:`accumulated_damage` for the
        conventions); ``attrs``: ``as_of``, ``sources`` (train -> scan id or ``"given"``).

    Raises
    ------
    InputError
        Unknown route; traffic of a train with neither rates nor a stored scan on the route;
        no grid; a grid the rates do not cover.
    """
    as_of = as_of or dt.datetime.now(dt.UTC).date()
    if isinstance(as_of, str):
        as_of = parse_iso_date(as_of, field="as_of")
    given = dict(rates or {})
    trf = records(store, "traffic", route)
    grd = records(store, "grinding", route)
    trf = trf.loc[[_ordinal(d) <= _ordinal(as_of) for d in trf["start_date"]]] \
        if len(trf) else trf
    scans_on_route = list_scans(store, route=route)
    trains = sorted(set(trf["train"])) if len(trf) else []
    sources = {t: "given" for t in given}
    sources.update({t: int(sid) for t, sid in (scans_by_train or {}).items() if t not in given})
    for train in trains:
        if train == ANY_TRAIN or train in sources:
            continue
        mine = scans_on_route.loc[scans_on_route["train"] == train]
        if mine.empty:
            first = trf.loc[trf["train"] == train].iloc[0]
            raise InputError(f"traffic of train {train!r} on route {route!r} (from "
                             f"{first['start_date']}) has no stored scan; run railtwin scan "
                             "--db with that train", field="train")
        sources[train] = int(mine["scan_id"].iloc[-1])
    if ANY_TRAIN not in given:
        if reference_scan is not None:
            sources[ANY_TRAIN] = int(reference_scan)
        elif len(given) == 1:
            given[ANY_TRAIN] = next(iter(given.values()))
            sources[ANY_TRAIN] = "given"
        elif not scans_on_route.empty:
            sources[ANY_TRAIN] = int(scans_on_route["scan_id"].iloc[-1])
    if ANY_TRAIN in trains and ANY_TRAIN not in sources:
        raise InputError(f"traffic given as MGT on route {route!r} needs damage rates: no "
                         "scan of the route in the store (run railtwin scan --db first)",
                         field="route")
    tables = {}

    def table(train):
        src = sources[train]
        if src == "given":
            return given[train]
        if src not in tables:
            tables[src] = scan_rates(store, src)
        return tables[src]

    if segments is not None:
        grid = segments[["start_m", "end_m", "rail"]].reset_index(drop=True)
    elif ANY_TRAIN in sources:
        grid = table(ANY_TRAIN)[["start_m", "end_m", "rail"]].reset_index(drop=True)
    else:
        raise InputError(f"no scan of route {route!r} in the store and no segments given: "
                         "nothing to report the damage on (run railtwin scan --db first)",
                         field="route")
    on_grid, mapped = {}, {}
    for train in trains:
        key = (train, id(table(train)))
        if key not in mapped:
            m = remap_segments(table(train), grid, ["damage_per_pass", "damage_per_mgt"])
            mapped[key] = (m["damage_per_pass"].to_numpy(), m["damage_per_mgt"].to_numpy())
        on_grid[train] = mapped[key]
    out = accumulated_damage(grid, on_grid, trf, grd, as_of)
    out.attrs.update({"as_of": as_of, "sources": {t: sources[t] for t in trains}})
    return out


_ISO_DATE = re.compile(r"^\d{4}-\d{2}-\d{2}$")


def parse_iso_date(text: str, *, field: str = "date", file=None, row=None) -> dt.date:
    """A ``YYYY-MM-DD`` date (nothing else: ``20240105`` or ``05/01/2024`` are refused), or
    a one-line error naming ``file``, ``row`` and ``field``."""
    if not isinstance(text, str) or not _ISO_DATE.match(text):
        raise InputError(f"date must be YYYY-MM-DD, got {text!r}", file=file, row=row,
                         field=field)
    try:
        return dt.date.fromisoformat(text)
    except ValueError:
        raise InputError(f"not a calendar date: {text!r}", file=file, row=row,
                         field=field) from None


# --------------------------------------------------------------------------------------------
# Model registry
# --------------------------------------------------------------------------------------------
#: Environment variable naming the folder of the registry's model files (else
#: :func:`default_models_dir`).
MODELS_ENV = "RAILTWIN_MODELS_DIR"

_MODEL_COLUMNS = ["id", "version", "path", "file_hash", "sidecar_hash", "training_set_hash",
                  "physics_version", "metrics", "status", "created_utc", "promoted_utc",
                  "promoted_reason", "retired_utc"]
#: PostgreSQL advisory-lock key pair of registry changes (SQLite serialises every write).
_REGISTRY_LOCK = (_MIGRATION_LOCK, -1)


def default_models_dir() -> Path:
    """Where registered model versions are installed: ``$RAILTWIN_MODELS_DIR``, else
    ``$XDG_DATA_HOME/railtwin/models`` (beside the default database)."""
    text = os.environ.get(MODELS_ENV, "").strip()
    if text:
        return Path(text).expanduser()
    return default_db_path().parent / "models"


def _lock_registry(conn: Connection) -> None:
    if conn.dialect.name == "postgresql":
        conn.execute(sa.text("SELECT pg_advisory_xact_lock(CAST(:a AS integer), "
                             "CAST(:b AS integer))"),
                     {"a": _REGISTRY_LOCK[0], "b": _REGISTRY_LOCK[1]})


def _model_row(conn: Connection, where) -> dict | None:
    row = conn.execute(sa.select(*[models.c[c] for c in _MODEL_COLUMNS]).where(where)
                       ).mappings().first()
    return dict(row) if row else None


def register_model(store: Store, *, version: str, path, file_hash: str, physics_version: str,
                   metrics: dict, training_set_hash: str | None = None,
                   sidecar_hash: str | None = None, conn: Connection | None = None) -> int:
    """Add a model to the registry as a ``candidate``; return its id.

    A row only: :func:`add_model_version` also installs the files (what railtwin does).

    Raises
    ------
    InputError
        The version is already registered.
    """
    values = dict(version=str(version), path=str(path), file_hash=str(file_hash),
                  sidecar_hash=sidecar_hash, training_set_hash=training_set_hash,
                  physics_version=str(physics_version), metrics=jsonable(metrics),
                  status="candidate", created_utc=utcnow())

    def _do(c):
        if c.execute(sa.select(models.c.id).where(models.c.version == values["version"])
                     ).first() is not None:
            raise InputError(f"model version {version!r} is already registered",
                             field="version")
        return int(c.execute(models.insert().values(**values).returning(models.c.id))
                   .scalar_one())

    if conn is not None:
        return _do(conn)
    with store.begin() as c:
        return _do(c)


def promote_model(store: Store, version: str, *, reason: str,
                  conn: Connection | None = None) -> None:
    """Make ``version`` the served model (the previous one retired) in one transaction."""
    def _do(c):
        row = c.execute(sa.select(models.c.id, models.c.status)
                        .where(models.c.version == version)).first()
        if row is None:
            raise InputError(f"no model version {version!r} in the registry", field="version")
        now = utcnow()
        c.execute(models.update().where(models.c.status == "served")
                  .values(status="retired", retired_utc=now))
        c.execute(models.update().where(models.c.id == row.id).values(
            status="served", promoted_utc=now, promoted_reason=str(reason), retired_utc=None))

    if conn is not None:
        _do(conn)
        return
    with store.begin() as c:
        _do(c)


def add_model_version(conn: Connection, src, *, models_dir=None, version: str | None = None,
                      serve: bool = False, reason: str | None = None,
                      metrics: dict | None = None, training_set_hash: str | None = None,
                      expect_served_id: int | None = -1) -> dict:
    """Install a model's files as a registry version and record it, inside transaction ``conn``.

    The atomic promotion: the files are written to their version path, verified and renamed
    (:func:`surrogate.registry.install_model`) while the transaction is open, then the row is
    inserted (``candidate``) and, with ``serve``, made the served model (the previous one
    retired); the caller's commit makes all of it visible at once. A crash before the commit
    leaves the registry as it was (files at an unreferenced version path, which a rerun
    reuses); the served model's own files are never touched.

    Parameters
    ----------
    conn : sqlalchemy.engine.Connection
        An open transaction (``with store.begin() as conn``).
    src : path
        The model (``NAME`` of ``NAME.pt`` + ``NAME.json``).
    models_dir : path, optional
        Folder of the registry's files (default :func:`default_models_dir`).
    version : str, optional
        Registry version (default ``{src name}-{first 12 hex digits of the weights' hash}``).
    serve : bool
        Make it the served model.
    reason : str, optional
        Why it is served (``promoted_reason``).
    metrics : dict, optional
        What to record (default :func:`surrogate.registry.registry_metrics` of its sidecar).
    training_set_hash : str, optional
        Default the sidecar's ``dataset_hash``.
    expect_served_id : int or None
        With ``serve``: the id of the served model the decision was made against (None: there
        was none); if another model is served now, nothing is changed and an error is raised.
        -1 (default): not checked.

    Returns
    -------
    dict
        The registry row.

    Raises
    ------
    InputError
        A model that does not load; a version registered with other files; the served model
        changed meanwhile (``expect_served_id``).
    """
    from surrogate.model import model_base
    from surrogate.registry import install_model, read_sidecar, registry_metrics

    _lock_registry(conn)
    src = model_base(src)
    side = read_sidecar(src)
    digest = side.get("weights_sha256") or ""
    version = version or f"{src.name}-{str(digest)[:12]}"
    if serve and expect_served_id != -1:
        now = conn.execute(sa.select(models.c.id).where(models.c.status == "served")).scalar()
        if now != expect_served_id:
            raise InputError(f"the served model changed while this decision was made (it was "
                             f"id {expect_served_id}, it is id {now}); nothing was promoted",
                             field="version")
    old = _model_row(conn, models.c.version == version)
    dest = Path(old["path"]) if old else Path(models_dir or default_models_dir()) / version
    hashes = install_model(src, dest.absolute())
    if old is not None and old["file_hash"] != hashes["file_hash"]:
        raise InputError(f"model version {version!r} is registered with other weights "
                         f"({old['file_hash'][:12]}...)", field="version")
    if old is None:
        register_model(None, version=version, path=dest.absolute(),
                       file_hash=hashes["file_hash"], sidecar_hash=hashes["sidecar_hash"],
                       physics_version=str(side.get("physics_version")),
                       metrics=registry_metrics(side) if metrics is None else metrics,
                       training_set_hash=training_set_hash or side.get("dataset_hash"),
                       conn=conn)
    if serve:
        promote_model(None, version, reason=reason or "promoted", conn=conn)
    log.info("registry: %s %s (%s)", "served" if serve else "registered", version,
             hashes["file_hash"][:12])
    return _model_row(conn, models.c.version == version)


#: Why the shipped model is served when the registry is first used.
SHIPPED_REASON = ("the shipped model (models/tgamma_ensemble), registered as served on first "
                  "use of the registry, with the metrics its training recorded")


def served_model(store: Store) -> dict | None:
    """The registry row of the served model, or None."""
    with store.engine.connect() as conn:
        return _model_row(conn, models.c.status == "served")


def served_model_entry(store: Store, *, models_dir=None, shipped=None) -> dict:
    """The served model's registry row; on first use the shipped model becomes it.

    When the registry is empty, the shipped model (``shipped``, default
    ``models/tgamma_ensemble``) is installed into ``models_dir`` (:func:`add_model_version`)
    and registered as served with its recorded metrics, in one transaction.

    Raises
    ------
    InputError
        A registry with versions but none served; a shipped model that does not load.
    """
    row = served_model(store)
    if row is not None:
        return row
    from surrogate.model import DEFAULT_MODEL

    with store.begin() as conn:
        _lock_registry(conn)
        row = _model_row(conn, models.c.status == "served")
        if row is not None:
            return row
        if conn.execute(sa.select(sa.func.count()).select_from(models)).scalar():
            raise InputError("the registry has model versions but none is served: promote "
                             "one with `railtwin models register PATH --serve`",
                             file=display_url(store.url), field="models")
        return add_model_version(conn, DEFAULT_MODEL if shipped is None else shipped,
                                 models_dir=models_dir, serve=True, reason=SHIPPED_REASON)


def load_served_model(store: Store, *, models_dir=None):
    """The served model, loaded from the files the registry names, verified by hash.

    What the scan and the app use with a store (:func:`served_model_entry` registers the
    shipped model on first use). The weights are read with ``weights_only=True``.

    Returns
    -------
    (surrogate.model.TgammaEnsemble, dict)
        The model and its registry row.

    Raises
    ------
    InputError
        A file missing or not matching the registry's hashes (refused, naming the file).
    """
    from surrogate.registry import load_verified_model

    row = served_model_entry(store, models_dir=models_dir)
    model = load_verified_model(row["path"], file_hash=row["file_hash"],
                                sidecar_hash=row["sidecar_hash"], version=row["version"])
    return model, row


def list_models(store: Store) -> pd.DataFrame:
    """The registry, oldest first."""
    return _read(store, sa.select(*[models.c[c] for c in _MODEL_COLUMNS]).order_by(models.c.id),
                 _MODEL_COLUMNS)


# --------------------------------------------------------------------------------------------
# Retraining runs, gate decisions, damage calibrations (written by surrogate.retrain)
# --------------------------------------------------------------------------------------------
_RUN_COLUMNS = ["id", "started_utc", "finished_utc", "status", "served_model_id",
                "candidate_model_id", "training_set_hash", "settings", "message", "work_key"]
_GATE_COLUMNS = ["id", "retrain_run_id", "gate", "decision", "candidate_metrics",
                 "served_metrics", "reason", "decided_utc"]
_CALIBRATION_COLUMNS = ["id", "version", "rail_grade", "method", "parameters", "uncertainty",
                        "cv_metrics", "inspections_hash", "status", "created_utc",
                        "promoted_utc", "reason", "retrain_run_id", "retired_utc"]


def start_retrain_run(store: Store, *, settings: dict, work_key: str | None = None,
                      served_model_id: int | None = None) -> int:
    """Record a retraining run as ``running``; runs left ``running`` by a process that was
    killed (the caller holds the retraining lock, so none is alive) become ``failed``."""
    with store.begin() as conn:
        now = utcnow()
        conn.execute(retrain_runs.update().where(retrain_runs.c.status == "running").values(
            status="failed", finished_utc=now,
            message="interrupted (the process ended without finishing; a later run resumed "
                    "its work)"))
        return int(conn.execute(retrain_runs.insert().values(
            started_utc=now, status="running", settings=jsonable(settings), work_key=work_key,
            served_model_id=served_model_id).returning(retrain_runs.c.id)).scalar_one())


def finish_retrain_run(store_or_conn, run_id: int, *, status: str, message: str,
                       **values) -> None:
    """Set a run's final status (``done`` / ``failed``), message and other columns."""
    stmt = retrain_runs.update().where(retrain_runs.c.id == int(run_id)).values(
        status=status, message=message, finished_utc=utcnow(),
        **{k: jsonable(v) if k == "settings" else v for k, v in values.items()})
    if isinstance(store_or_conn, Store):
        with store_or_conn.begin() as conn:
            conn.execute(stmt)
    else:
        store_or_conn.execute(stmt)


def update_retrain_run(conn: Connection, run_id: int, **values) -> None:
    """Set columns of a run (inside ``conn``)."""
    conn.execute(retrain_runs.update().where(retrain_runs.c.id == int(run_id)).values(
        **{k: jsonable(v) if k == "settings" else v for k, v in values.items()}))


def add_gate_decision(conn: Connection, run_id: int, *, gate: str, decision: str,
                      candidate_metrics: dict, served_metrics: dict, reason: str) -> int:
    """Record a gate's decision (``promote`` / ``keep``) with both sets of metrics."""
    return int(conn.execute(gate_decisions.insert().values(
        retrain_run_id=int(run_id), gate=gate, decision=decision,
        candidate_metrics=jsonable(candidate_metrics), served_metrics=jsonable(served_metrics),
        reason=str(reason), decided_utc=utcnow()).returning(gate_decisions.c.id)).scalar_one())


def add_calibration(conn: Connection, *, version: str, rail_grade: str, method: str,
                    parameters: dict, uncertainty: dict, cv_metrics: dict,
                    inspections_hash: str, retrain_run_id: int | None = None,
                    serve: bool = False, reason: str | None = None) -> int:
    """Store a damage calibration (``candidate``; with ``serve`` the served one of its rail
    grade, the previous one retired) inside ``conn``; return its id."""
    _lock_registry(conn)
    now = utcnow()
    cid = int(conn.execute(damage_calibrations.insert().values(
        version=version, rail_grade=rail_grade, method=method,
        parameters=jsonable(parameters), uncertainty=jsonable(uncertainty),
        cv_metrics=jsonable(cv_metrics), inspections_hash=inspections_hash,
        status="candidate", created_utc=now, reason=reason,
        retrain_run_id=retrain_run_id).returning(damage_calibrations.c.id)).scalar_one())
    if serve:
        dc = damage_calibrations
        conn.execute(dc.update().where(dc.c.status == "served", dc.c.rail_grade == rail_grade)
                     .values(status="retired", retired_utc=now))
        conn.execute(dc.update().where(dc.c.id == cid).values(status="served",
                                                               promoted_utc=now))
    return cid


def served_calibration(store: Store, rail_grade: str) -> dict | None:
    """The served damage calibration of a rail grade (its row, JSON decoded), or None."""
    with store.engine.connect() as conn:
        row = conn.execute(sa.select(*[damage_calibrations.c[c] for c in _CALIBRATION_COLUMNS])
                           .where(damage_calibrations.c.status == "served",
                                  damage_calibrations.c.rail_grade == rail_grade)
                           ).mappings().first()
    if row is None:
        return None
    out = dict(row)
    for k in ("parameters", "uncertainty", "cv_metrics"):
        out[k] = from_jsonable(out[k])
    return out


def list_retrain_runs(store: Store) -> pd.DataFrame:
    """The retraining runs, oldest first."""
    return _read(store, sa.select(*[retrain_runs.c[c] for c in _RUN_COLUMNS])
                 .order_by(retrain_runs.c.id), _RUN_COLUMNS)


def list_gate_decisions(store: Store) -> pd.DataFrame:
    """The gates' decisions, oldest first."""
    return _read(store, sa.select(*[gate_decisions.c[c] for c in _GATE_COLUMNS])
                 .order_by(gate_decisions.c.id), _GATE_COLUMNS)


def list_calibrations(store: Store) -> pd.DataFrame:
    """The damage calibrations, oldest first."""
    return _read(store, sa.select(*[damage_calibrations.c[c] for c in _CALIBRATION_COLUMNS])
                 .order_by(damage_calibrations.c.id), _CALIBRATION_COLUMNS)


__all__ = [
    "DB_ENV", "RAILS", "Store", "RouteVersion", "default_db_path", "resolve_db_url", "db_message",
    "display_url", "connect", "open_store", "head_revision", "schema_revision", "upgrade_schema",
    "register_route", "latest_route_versions", "list_routes", "route_content", "add_records",
    "add_operation_log", "records", "operation_logs_table", "operation_log_samples_table",
    "list_ingests", "save_scan", "list_scans", "load_scan", "scan_rates", "remap_segments",
    "accumulated_damage", "damage_state", "parse_iso_date", "register_model", "promote_model",
    "served_model", "list_models", "jsonable", "from_jsonable", "file_sha256", "sha256_bytes",
    "utcnow", "MODELS_ENV", "default_models_dir", "add_model_version", "served_model_entry",
    "load_served_model", "start_retrain_run", "finish_retrain_run", "update_retrain_run",
    "add_gate_decision", "add_calibration", "served_calibration", "list_retrain_runs",
    "list_gate_decisions", "list_calibrations",
]
