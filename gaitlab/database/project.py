"""The motion database: a project folder indexed by one SQLite file.

Layout of a project folder::

    gaitlab.db                       the index (WAL journal: gaitlab.db-wal, -shm)
    originals/ab/<sha256>.c3d        imported files, byte for byte, read-only, never changed
    trials/<name>-<token>/           every trial's arrays (capture_store format)
    analyses/<token>/                result files of cached analyses

Rules that keep it consistent whatever happens (crash, SIGKILL, full disk):

* every file is written atomically under a temporary name (``atomic``), while this
  process holds the database's write lock (``BEGIN IMMEDIATE``);
* the rows that reference new files are inserted in the same transaction, and the
  commit comes last: a trial is visible only once all its files are complete;
* on an error the transaction is rolled back and what it wrote is removed; after a
  SIGKILL the leftovers (temporary names, unreferenced originals or folders) are found
  and removed by :meth:`Project.open` / :meth:`Project.verify` ``(repair=True)``, under
  the same write lock, so a concurrent import is never mistaken for leftovers;
* removals happen after the commit that dereferences them;
* originals are never modified or deleted: capture trials cannot be deleted (v1).

One writer at a time: a second writer waits for the lock (busy timeout, 30 s).  Readers
never wait in WAL mode.  A :class:`Project` may be shared by threads (calls are
serialised by a lock); separate processes each open their own.
"""

from __future__ import annotations

import json
import logging
import math
import numbers
import os
import re
import sqlite3
import threading
import uuid
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path, PurePosixPath
from typing import Any

from gaitlab.capture.model import Capture
from gaitlab.database import capture_store
from gaitlab.database.atomic import (
    atomic_copy,
    atomic_dir,
    fsync_dir,
    is_temporary_name,
    remove_path,
)
from gaitlab.database.capture_store import to_json_value
from gaitlab.database.records import (
    AnalysisRecord,
    SubjectRecord,
    TrialRecord,
    VerifyReport,
    canonical_json,
    now_iso,
    settings_key,
)
from gaitlab.database.schema import (
    APPLICATION_ID,
    BUSY_TIMEOUT_S,
    DERIVED_KINDS,
    SCHEMA_VERSION,
    connect,
    migrate,
    schema_version,
)
from gaitlab.errors import (
    CaptureReadError,
    DuplicateImportError,
    ParameterError,
    ProjectError,
)
from gaitlab.io.hashing import sha256_file

__all__ = [
    "DB_NAME",
    "Project",
    "TrialRecord",
    "SubjectRecord",
    "AnalysisRecord",
    "VerifyReport",
    "settings_key",
]

log = logging.getLogger(__name__)

DB_NAME = "gaitlab.db"
ORIGINALS = "originals"
TRIALS = "trials"
ANALYSES = "analyses"

SHA_NAME = re.compile(r"^[0-9a-f]{64}(\.[a-z0-9]{1,10})?$")
_UNSET: Any = object()

TrialRef = int | str  # a trial id or name (or a TrialRecord, by its id)
SubjectRef = int | str


def _slug(name: str) -> str:
    s = re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("._")[:40]
    return s or "trial"


def _token() -> str:
    return uuid.uuid4().hex[:12]


class _Transaction:
    """Paths written inside a write transaction, and work to do after its commit."""

    def __init__(self) -> None:
        self.undo: list[tuple[Path, bool]] = []  # (path, created folder) in writing order
        self.after_commit: list[Callable[[], None]] = []

    def wrote(self, path: Path) -> None:
        self.undo.append((path, False))

    def created_dir(self, path: Path) -> None:
        self.undo.append((path, True))

    def rollback_files(self) -> None:
        for path, is_new_dir in reversed(self.undo):
            try:
                if is_new_dir:
                    os.rmdir(path)  # only if still empty: never removes others' files
                else:
                    remove_path(path)
            except OSError as e:
                log.warning("could not remove %s after a failed write: %s", path, e)


class Project:
    """A project folder and its index.  Use :meth:`create` or :meth:`open`."""

    #: Where timestamps and folder tokens come from.  A reproducible build (the sample
    #: project, :mod:`gaitlab.synthesis.sample_project`) overrides them in a subclass.
    clock: Callable[[], str] = staticmethod(now_iso)
    new_token: Callable[[], str] = staticmethod(_token)

    def __init__(self, root: Path, conn: sqlite3.Connection):
        self.root = root
        self.db_path = root / DB_NAME
        self._conn: sqlite3.Connection | None = conn
        self._lock = threading.RLock()
        #: project-relative leftovers that :meth:`open` removed.
        self.repaired: tuple[str, ...] = ()

    # ------------------------------------------------------------------ lifecycle

    @classmethod
    def create(cls, path: str | Path, name: str | None = None) -> Project:
        """Make a new project in ``path`` (a new or empty folder) and open it."""
        root = Path(path).absolute()
        if root.exists():
            if not root.is_dir():
                raise ProjectError(f"{root}: exists and is not a folder")
            if any(root.iterdir()):
                raise ProjectError(f"{root}: folder is not empty; a new project needs an "
                                   "empty or new folder")
        try:
            root.mkdir(parents=True, exist_ok=True)
            for sub in (ORIGINALS, TRIALS, ANALYSES):
                (root / sub).mkdir(exist_ok=True)
            conn = connect(root / DB_NAME)
        except (OSError, sqlite3.Error) as e:
            raise ProjectError(f"{root}: cannot create the project: {e}") from e
        try:
            migrate(conn)
            conn.execute("BEGIN IMMEDIATE")
            conn.executemany(
                "INSERT INTO project_info(key, value) VALUES (?, ?)",
                [("name", name or root.name), ("created_at", cls.clock())],
            )
            conn.execute("COMMIT")
        except BaseException:
            conn.close()
            raise
        return cls(root, conn)

    @classmethod
    def open(cls, path: str | Path, *, repair: bool = True) -> Project:
        """Open an existing project; an older schema is migrated to the current one.

        With ``repair`` (default) the leftovers of an interrupted write are removed when
        no other process is writing; they are listed in :attr:`repaired`.
        Raises :class:`ProjectError` when ``path`` is not a gaitlab project or was made
        by a newer gaitlab.
        """
        root = Path(path).absolute()
        db = root / DB_NAME
        if not root.is_dir():
            raise ProjectError(f"{root}: no such project folder")
        if not db.is_file():
            raise ProjectError(f"{root}: not a gaitlab project (no {DB_NAME} in it)")
        version = cls._check_database(db)
        try:
            conn = connect(db)
        except sqlite3.Error as e:
            raise ProjectError(f"{db}: cannot open the project database: {e}") from e
        try:
            if version < SCHEMA_VERSION:
                migrate(conn)
                log.info("%s: schema migrated from v%d to v%d", db, version, SCHEMA_VERSION)
        except BaseException:
            conn.close()
            raise
        project = cls(root, conn)
        if repair:
            report = VerifyReport()
            from gaitlab.database.verify import remove_leftovers

            if remove_leftovers(project, report, wait=False):
                project.repaired = tuple(report.removed)
                for p in report.removed:
                    log.warning("%s: removed leftover of an interrupted write: %s", root, p)
        return project

    @staticmethod
    def _check_database(db: Path) -> int:
        """Schema version of ``db``, checked before anything in it is changed."""
        try:
            # a plain connection only reads the header here: a foreign file is not changed
            conn = sqlite3.connect(str(db))
            try:
                app = conn.execute("PRAGMA application_id").fetchone()[0]
                version = conn.execute("PRAGMA user_version").fetchone()[0]
            finally:
                conn.close()
        except sqlite3.DatabaseError as e:
            raise ProjectError(f"{db}: not a gaitlab project database ({e})") from e
        if app != APPLICATION_ID or version == 0:
            raise ProjectError(f"{db}: not a gaitlab project database")
        if version > SCHEMA_VERSION:
            raise ProjectError(
                f"{db}: made by a newer gaitlab (schema v{version}; this version knows up "
                f"to v{SCHEMA_VERSION}); update gaitlab to open it"
            )
        return version

    def close(self) -> None:
        """Close the database (idempotent)."""
        with self._lock:
            if self._conn is not None:
                self._conn.close()
                self._conn = None

    def __enter__(self) -> Project:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Project({str(self.root)!r})"

    @property
    def conn(self) -> sqlite3.Connection:
        if self._conn is None:
            raise ProjectError(f"{self.root}: the project is closed")
        return self._conn

    @property
    def name(self) -> str:
        return self._info("name") or self.root.name

    @property
    def schema_version(self) -> int:
        with self._lock:
            return schema_version(self.conn)

    def _info(self, key: str) -> str | None:
        with self._lock:
            row = self.conn.execute(
                "SELECT value FROM project_info WHERE key = ?", (key,)
            ).fetchone()
        return None if row is None else row[0]

    def path_of(self, relative: str) -> Path:
        """Absolute path of a project-relative (POSIX) path stored in the index."""
        return self.root.joinpath(*PurePosixPath(relative).parts)

    @contextmanager
    def _write(self, *, wait: bool = True) -> Iterator[_Transaction]:
        """A write transaction: the write lock, the files it writes, commit last."""
        with self._lock:
            conn = self.conn
            if not wait:
                conn.execute("PRAGMA busy_timeout = 0")
            try:
                conn.execute("BEGIN IMMEDIATE")
            except sqlite3.OperationalError as e:
                raise ProjectError(
                    f"{self.root}: the project is busy (another program is writing to it): {e}"
                ) from e
            finally:
                if not wait:
                    conn.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
            tx = _Transaction()
            try:
                yield tx
                conn.execute("COMMIT")
            except BaseException:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                tx.rollback_files()
                raise
            for action in tx.after_commit:
                try:
                    action()
                except OSError as e:  # the leftover is found and removed by verify()
                    log.warning("%s: cleanup after commit failed: %s", self.root, e)

    def _query(self, sql: str, args: tuple = ()) -> list[sqlite3.Row]:
        with self._lock:
            cur = self.conn.execute(sql, args)
            cur.row_factory = sqlite3.Row
            return cur.fetchall()

    # ------------------------------------------------------------------ subjects

    @staticmethod
    def _check_subject_fields(gender: Any, mass_kg: Any, height_m: Any) -> None:
        if mass_kg is not None and mass_kg is not _UNSET:
            if not (isinstance(mass_kg, numbers.Real) and math.isfinite(mass_kg)
                    and 0 < mass_kg < 500):
                raise ParameterError("mass_kg", mass_kg, "a body mass in kg, > 0 and < 500")
        if height_m is not None and height_m is not _UNSET:
            if not (isinstance(height_m, numbers.Real) and math.isfinite(height_m)
                    and 0 < height_m < 3):
                raise ParameterError("height_m", height_m, "a height in metres, > 0 and < 3")
        if gender is not None and gender is not _UNSET:
            if not isinstance(gender, str) or not gender.strip():
                raise ParameterError("gender", gender, "a non-empty text or None")

    @staticmethod
    def _check_name(what: str, name: Any) -> str:
        if not isinstance(name, str) or not name.strip():
            raise ParameterError(what, name, "a non-empty name")
        return name.strip()

    def add_subject(
        self,
        name: str,
        *,
        gender: str | None = None,
        mass_kg: float | None = None,
        height_m: float | None = None,
    ) -> SubjectRecord:
        """Add a subject (mass in kg, height in m); its name must be new."""
        name = self._check_name("subject name", name)
        self._check_subject_fields(gender, mass_kg, height_m)
        with self._write():
            if self._subject_row(name) is not None:
                raise ParameterError("subject name", name, "a name no other subject has")
            cur = self.conn.execute(
                "INSERT INTO subjects(name, gender, mass_kg, height_m) VALUES (?, ?, ?, ?)",
                (name, gender, _float_or_none(mass_kg), _float_or_none(height_m)),
            )
            sid = cur.lastrowid
        return self.subject(sid)

    def _subject_row(self, ref: SubjectRef | SubjectRecord) -> sqlite3.Row | None:
        if isinstance(ref, SubjectRecord):
            ref = ref.id
        col = "id" if isinstance(ref, int) and not isinstance(ref, bool) else "name"
        rows = self._query(
            f"SELECT id, name, gender, mass_kg, height_m FROM subjects WHERE {col} = ?", (ref,)
        )
        return rows[0] if rows else None

    def subject(self, ref: SubjectRef | SubjectRecord) -> SubjectRecord:
        """The subject with this id or name (:class:`ProjectError` when there is none)."""
        row = self._subject_row(ref)
        if row is None:
            raise ProjectError(f"{self.root}: no subject {ref!r}")
        return SubjectRecord(**dict(row))

    def subjects(self) -> list[SubjectRecord]:
        """Every subject, by name."""
        return [
            SubjectRecord(**dict(r))
            for r in self._query(
                "SELECT id, name, gender, mass_kg, height_m FROM subjects ORDER BY name"
            )
        ]

    def update_subject(
        self,
        ref: SubjectRef | SubjectRecord,
        *,
        name: str = _UNSET,
        gender: str | None = _UNSET,
        mass_kg: float | None = _UNSET,
        height_m: float | None = _UNSET,
    ) -> SubjectRecord:
        """Change a subject's fields; pass None to clear one, omit it to keep it."""
        self._check_subject_fields(gender, mass_kg, height_m)
        changes: dict[str, Any] = {}
        if name is not _UNSET:
            changes["name"] = self._check_name("subject name", name)
        if gender is not _UNSET:
            changes["gender"] = gender
        if mass_kg is not _UNSET:
            changes["mass_kg"] = _float_or_none(mass_kg)
        if height_m is not _UNSET:
            changes["height_m"] = _float_or_none(height_m)
        with self._write():
            sid = self.subject(ref).id
            if "name" in changes:
                other = self._subject_row(changes["name"])
                if other is not None and other["id"] != sid:
                    raise ParameterError("subject name", name, "a name no other subject has")
            if changes:
                sets = ", ".join(f"{k} = ?" for k in changes)
                self.conn.execute(
                    f"UPDATE subjects SET {sets} WHERE id = ?", (*changes.values(), sid)
                )
        return self.subject(sid)

    def delete_subject(self, ref: SubjectRef | SubjectRecord) -> None:
        """Delete a subject that no trial refers to."""
        with self._write():
            sid = self.subject(ref).id
            used = self._query("SELECT name FROM trials WHERE subject_id = ? ORDER BY id", (sid,))
            if used:
                names = ", ".join(r["name"] for r in used[:5])
                raise ProjectError(
                    f"subject {ref!r} is the subject of {len(used)} trial(s) ({names}); "
                    "give them another subject first"
                )
            self.conn.execute("DELETE FROM subjects WHERE id = ?", (sid,))

    def set_trial_subject(
        self, trial: TrialRef | TrialRecord, subject: SubjectRef | SubjectRecord | None
    ) -> TrialRecord:
        """Say whose trial this is (None: nobody's)."""
        with self._write():
            tid = self._trial_id(trial)
            sid = None if subject is None else self.subject(subject).id
            self.conn.execute("UPDATE trials SET subject_id = ? WHERE id = ?", (sid, tid))
        return self.trial(tid)

    def _get_or_create_subject(
        self, ref: SubjectRef | SubjectRecord, capture: Capture | None = None
    ) -> int:
        """Id of the subject ``ref``; a new name is created (with the file's mass and
        height when they come from ``capture``).  Inside a write transaction."""
        row = self._subject_row(ref)
        if row is not None:
            return int(row["id"])
        if isinstance(ref, int | SubjectRecord):
            raise ProjectError(f"{self.root}: no subject {ref!r}")
        name = self._check_name("subject", ref)
        mass = height = None
        if capture is not None and capture.metadata.subject == ref:
            mass, height = capture.metadata.mass_kg, capture.metadata.height_m
            try:
                self._check_subject_fields(None, mass, height)
            except ParameterError:  # implausible values in the file: leave them unknown
                mass = height = None
        cur = self.conn.execute(
            "INSERT INTO subjects(name, mass_kg, height_m) VALUES (?, ?, ?)",
            (name, _float_or_none(mass), _float_or_none(height)),
        )
        return int(cur.lastrowid)

    # ------------------------------------------------------------------ trials

    _TRIAL_SQL = """
        SELECT t.id, t.name, t.kind, t.subject_id, s.name AS subject, t.created_at,
               t.frames, t.rate_hz, t.n_markers, t.n_plates, t.duration_s,
               t.vertical_axis, t.progression_axis, t.treadmill, t.metadata_json,
               t.parameters_json, t.arrays_path, f.original_name, f.sha256,
               f.original_path, f.stored_path
        FROM trials t
        LEFT JOIN subjects s ON s.id = t.subject_id
        LEFT JOIN files f ON f.id = t.file_id
    """

    def _records(self, where: str = "", args: tuple = ()) -> list[TrialRecord]:
        with self._lock:
            rows = self._query(f"{self._TRIAL_SQL} {where} ORDER BY t.id", args)
            parents: dict[int, list[int]] = {}
            for tid, pid in self.conn.execute(
                "SELECT trial_id, parent_id FROM trial_parents ORDER BY trial_id, ordinal"
            ):
                parents.setdefault(tid, []).append(pid)
            tags: dict[int, list[str]] = {}
            for tid, tag in self.conn.execute("SELECT trial_id, tag FROM tags ORDER BY tag"):
                tags.setdefault(tid, []).append(tag)
        return [
            TrialRecord(
                id=r["id"],
                name=r["name"],
                kind=r["kind"],
                parents=tuple(parents.get(r["id"], ())),
                frames=r["frames"],
                rate_hz=r["rate_hz"],
                n_markers=r["n_markers"],
                n_plates=r["n_plates"],
                duration_s=r["duration_s"],
                subject=r["subject"],
                subject_id=r["subject_id"],
                created_at=r["created_at"],
                source_name=r["original_name"],
                source_sha256=r["sha256"],
                source_path=r["original_path"],
                stored_path=r["stored_path"],
                parameters=json.loads(r["parameters_json"]),
                metadata=json.loads(r["metadata_json"]),
                tags=tuple(tags.get(r["id"], ())),
                vertical_axis=r["vertical_axis"],
                progression_axis=r["progression_axis"],
                treadmill=None if r["treadmill"] is None else bool(r["treadmill"]),
                arrays_path=r["arrays_path"],
            )
            for r in rows
        ]

    def trials(
        self,
        *,
        kind: str | None = None,
        tag: str | None = None,
        subject: SubjectRef | SubjectRecord | None = None,
    ) -> list[TrialRecord]:
        """Every trial (by id), optionally only those of a kind, tag or subject."""
        clauses, args = [], []
        if kind is not None:
            clauses.append("t.kind = ?")
            args.append(kind)
        if tag is not None:
            clauses.append("t.id IN (SELECT trial_id FROM tags WHERE tag = ?)")
            args.append(tag)
        if subject is not None:
            clauses.append("t.subject_id = ?")
            args.append(self.subject(subject).id)
        where = ("WHERE " + " AND ".join(clauses)) if clauses else ""
        return self._records(where, tuple(args))

    def _trial_id(self, ref: TrialRef | TrialRecord) -> int:
        if isinstance(ref, TrialRecord):
            ref = ref.id
        if isinstance(ref, int) and not isinstance(ref, bool):
            rows = self._query("SELECT id FROM trials WHERE id = ?", (ref,))
        elif isinstance(ref, str):
            rows = self._query("SELECT id FROM trials WHERE name = ?", (ref,))
        else:
            raise ParameterError("trial", ref, "a trial id or name")
        if not rows:
            raise ProjectError(f"{self.root}: no trial {ref!r}")
        return int(rows[0]["id"])

    def trial(self, ref: TrialRef | TrialRecord) -> TrialRecord:
        """The trial with this id or name (:class:`ProjectError` when there is none)."""
        tid = self._trial_id(ref)
        return self._records("WHERE t.id = ?", (tid,))[0]

    def unique_trial_name(self, base: str) -> str:
        """``base`` if no trial has that name yet, else ``base-2``, ``base-3``..."""
        base = self._check_name("trial name", base)
        taken = {
            r["name"]
            for r in self._query(
                "SELECT name FROM trials WHERE name = ? OR name LIKE ? ESCAPE '\\'",
                (base, base.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")
                 + "-%"),
            )
        }
        if base not in taken:
            return base
        n = 2
        while f"{base}-{n}" in taken:
            n += 1
        return f"{base}-{n}"

    def load_capture(self, trial: TrialRef | TrialRecord) -> Capture:
        """The trial's capture, exactly as it was stored."""
        rec = self.trial(trial)
        folder = self.path_of(rec.arrays_path)
        try:
            return capture_store.load_capture(folder)
        except (OSError, ValueError) as e:
            raise ProjectError(
                f"{self.root}: the arrays of trial {rec.id} ({rec.name}) cannot be read: {e}"
            ) from e

    def _trial_row_values(self, capture: Capture) -> dict[str, Any]:
        lf = capture.lab_frame
        return {
            "frames": int(capture.n_frames),
            "rate_hz": capture.rate_hz,
            "n_markers": 0 if capture.markers is None else int(capture.markers.n_markers),
            "n_plates": len(capture.force_plates),
            "duration_s": float(capture.duration_s),
            "vertical_axis": None if lf is None else lf.vertical_axis,
            "progression_axis": None if lf is None else lf.progression_axis,
            "treadmill": None if lf is None else int(bool(lf.treadmill)),
        }

    @staticmethod
    def _import_metadata(capture: Capture) -> dict[str, Any]:
        m = capture.metadata
        lf = capture.lab_frame
        return to_json_value({
            "file_format": m.file_format,
            "manufacturer": m.manufacturer,
            "file_subject": m.subject,
            "file_mass_kg": m.mass_kg,
            "file_height_m": m.height_m,
            "synthetic": m.synthetic,
            "n_events": len(capture.events),
            "belt_speed_m_s": None if lf is None else lf.belt_speed_m_s,
            "lab_frame_method": None if lf is None else lf.method,
            "warnings": list(capture.warnings),
        })

    def _insert_trial(
        self,
        tx: _Transaction,
        *,
        name: str,
        kind: str,
        capture: Capture,
        subject_id: int | None,
        file_id: int | None,
        metadata: dict[str, Any],
        parameters: dict[str, Any],
    ) -> int:
        """Store the capture's arrays and insert its row (inside a write transaction)."""
        arrays_rel = f"{TRIALS}/{_slug(name)}-{self.new_token()}"
        folder = self.path_of(arrays_rel)
        tx.wrote(folder)
        capture_store.save_capture(capture, folder)
        values = self._trial_row_values(capture)
        cur = self.conn.execute(
            """INSERT INTO trials(name, kind, subject_id, file_id, created_at, frames, rate_hz,
                   n_markers, n_plates, duration_s, vertical_axis, progression_axis,
                   treadmill, metadata_json, parameters_json, arrays_path)
               VALUES (:name, :kind, :subject_id, :file_id, :created_at, :frames, :rate_hz,
                   :n_markers, :n_plates, :duration_s, :vertical_axis, :progression_axis,
                   :treadmill, :metadata_json, :parameters_json, :arrays_path)""",
            {
                **values,
                "name": name,
                "kind": kind,
                "subject_id": subject_id,
                "file_id": file_id,
                "created_at": self.clock(),
                "metadata_json": json.dumps(metadata, sort_keys=True),
                "parameters_json": canonical_json(parameters),
                "arrays_path": arrays_rel,
            },
        )
        return int(cur.lastrowid)

    def _trial_for_sha(self, sha: str) -> int | None:
        rows = self._query(
            "SELECT t.id FROM files f JOIN trials t ON t.file_id = f.id WHERE f.sha256 = ?",
            (sha,),
        )
        return None if not rows else int(rows[0]["id"])

    def import_capture_file(
        self,
        path: str | Path,
        *,
        read: Callable[[Path], Capture] | None = None,
        subject: SubjectRef | SubjectRecord | None = None,
        name: str | None = None,
        companions: Mapping[str, str | Path] | None = None,
    ) -> TrialRecord:
        """Import one capture file as a new ``capture`` trial.

        The file is hashed (SHA-256), parsed by ``read`` (default
        :func:`gaitlab.io.read_capture`), copied byte for byte (read-only) into
        ``originals/``, its arrays stored, and its rows inserted in one transaction.
        ``subject``: whose capture it is (a name is created if new); default the
        subject the file names, if any.  ``name``: the trial's name, default the file
        name without suffix (made unique with ``-2``, ``-3``...).  ``companions``: files
        that come with the capture, by role (``{"grf": walk_grf.mot, "xml": ...}``),
        stored as originals beside it (``read`` is expected to have used them).

        Raises :class:`DuplicateImportError` when identical content is already imported,
        :class:`CaptureReadError` when the file cannot be read.  On any failure the
        project is left as it was.
        """
        path = Path(path)
        if read is None:
            from gaitlab.io import read_capture as read  # lazy: io is optional at import
        if not path.is_file():
            raise CaptureReadError(path, "no such file" if not path.exists() else "not a file")
        try:
            sha = sha256_file(path)
            size = path.stat().st_size
        except OSError as e:
            raise CaptureReadError(path, f"cannot read the file: {e.strerror or e}") from e
        existing = self._trial_for_sha(sha)
        if existing is not None:
            raise DuplicateImportError(path, existing)
        # Parsing is the slow part and writes nothing: done before taking the write lock.
        capture = read(path)
        if capture.metadata.sha256 and capture.metadata.sha256 != sha:
            raise CaptureReadError(path, "the file changed while it was being imported")
        companion_files = self._hash_companions(companions or {})
        with self._write() as tx:
            existing = self._trial_for_sha(sha)  # another process may have won the race
            if existing is not None:
                raise DuplicateImportError(path, existing)
            file_id = self._store_original(tx, path, sha, size)
            companion_ids = {
                role: self._store_original(tx, cpath, csha, csize, reuse=True)
                for role, (cpath, csha, csize) in companion_files.items()
            }
            if subject is not None:
                subject_id = self._get_or_create_subject(subject, capture)
            elif capture.metadata.subject:
                subject_id = self._get_or_create_subject(capture.metadata.subject, capture)
            else:
                subject_id = None
            trial_name = self.unique_trial_name(name or path.stem)
            trial_id = self._insert_trial(
                tx,
                name=trial_name,
                kind="capture",
                capture=capture,
                subject_id=subject_id,
                file_id=file_id,
                metadata=self._import_metadata(capture),
                parameters={},
            )
            for role, cid in companion_ids.items():
                self.conn.execute(
                    "INSERT INTO trial_files(trial_id, file_id, role) VALUES (?, ?, ?)",
                    (trial_id, cid, role),
                )
        return self.trial(trial_id)

    def companion_files(self, trial: TrialRef | TrialRecord) -> dict[str, Path]:
        """The stored originals that came with a capture trial, by role (``grf``, ``xml``)."""
        rows = self._query(
            "SELECT tf.role, f.stored_path FROM trial_files tf JOIN files f "
            "ON f.id = tf.file_id WHERE tf.trial_id = ? ORDER BY tf.role",
            (self._trial_id(trial),),
        )
        return {r["role"]: self.path_of(r["stored_path"]) for r in rows}

    @staticmethod
    def _hash_companions(
        companions: Mapping[str, str | Path],
    ) -> dict[str, tuple[Path, str, int]]:
        out = {}
        for role, cpath in companions.items():
            cpath = Path(cpath)
            if not cpath.is_file():
                raise CaptureReadError(cpath, f"{role} file: no such file")
            try:
                out[role] = (cpath, sha256_file(cpath), cpath.stat().st_size)
            except OSError as e:
                raise CaptureReadError(cpath, f"cannot read the file: {e.strerror or e}") from e
        return out

    def _store_original(
        self, tx: _Transaction, path: Path, sha: str, size: int, *, reuse: bool = False
    ) -> int:
        """Copy ``path`` byte for byte (read-only) into ``originals/`` and index it.

        With ``reuse``, a file whose content is already stored is not copied again and
        its existing row is returned.  Must run inside :meth:`_write`.
        """
        if reuse:
            row = self.conn.execute("SELECT id FROM files WHERE sha256 = ?", (sha,)).fetchone()
            if row is not None:
                return int(row[0])
        suffix = path.suffix.lower() if re.fullmatch(r"\.[a-z0-9]{1,10}", path.suffix.lower()) \
            else ""
        stored_rel = f"{ORIGINALS}/{sha[:2]}/{sha}{suffix}"
        dst = self.path_of(stored_rel)
        if not dst.parent.is_dir():
            dst.parent.mkdir(parents=True)
            tx.created_dir(dst.parent)
            fsync_dir(dst.parent.parent)  # the new folder's name must survive a crash
        elif dst.exists():
            # not referenced (checked under the lock): left by a killed import
            remove_path(dst)
        tx.wrote(dst)
        try:
            atomic_copy(path, dst, expected_sha256=sha)
        except OSError as e:
            raise CaptureReadError(path, f"cannot store a copy: {e}") from e
        cur = self.conn.execute(
            """INSERT INTO files(sha256, original_name, original_path, stored_path,
                   size_bytes, imported_at) VALUES (?, ?, ?, ?, ?, ?)""",
            (sha, path.name, self.recorded_path(path), stored_rel, size, self.clock()),
        )
        return int(cur.lastrowid)

    def recorded_path(self, path: Path) -> str:
        """How an imported file's original location is recorded: its absolute path."""
        return str(path.absolute())

    def add_derived_trial(
        self,
        name: str,
        kind: str,
        parents: list[TrialRef | TrialRecord] | tuple[TrialRef | TrialRecord, ...],
        parameters: Mapping[str, Any],
        capture: Capture,
        subject: SubjectRef | SubjectRecord | None = None,
    ) -> TrialRecord:
        """Store a trial made from other trials (retargeted, interpolated, resynthesized).

        parents: the trials it was made from, in order (at least one).
        parameters: how it was made (JSON-able), kept with it.
        subject: whose motion it is; default the first parent's subject.
        The name must be new (see :meth:`unique_trial_name`).
        """
        name = self._check_name("trial name", name)
        if kind not in DERIVED_KINDS:
            raise ParameterError("kind", kind, "one of " + ", ".join(DERIVED_KINDS))
        if not parents:
            raise ParameterError("parents", parents, "at least one parent trial")
        params = json.loads(canonical_json(dict(parameters)))
        with self._write() as tx:
            if self._query("SELECT 1 FROM trials WHERE name = ?", (name,)):
                raise ParameterError("trial name", name, "a name no other trial has")
            parent_ids = [self._trial_id(p) for p in parents]
            if subject is not None:
                subject_id = self._get_or_create_subject(subject)
            else:
                subject_id = self.trial(parent_ids[0]).subject_id
            trial_id = self._insert_trial(
                tx,
                name=name,
                kind=kind,
                capture=capture,
                subject_id=subject_id,
                file_id=None,
                metadata={"warnings": list(capture.warnings),
                          "synthetic": bool(capture.metadata.synthetic)},
                parameters=params,
            )
            self.conn.executemany(
                "INSERT INTO trial_parents(trial_id, parent_id, ordinal) VALUES (?, ?, ?)",
                [(trial_id, pid, i) for i, pid in enumerate(parent_ids)],
            )
        return self.trial(trial_id)

    def delete_trial(self, trial: TrialRef | TrialRecord) -> None:
        """Delete a derived trial (its arrays, tags and analyses; never any original).

        Capture trials cannot be deleted in this version: their originals are the
        project's raw data.  A trial that other trials were derived from cannot be
        deleted before them.
        """
        with self._write() as tx:
            rec = self.trial(trial)
            if not rec.is_derived:
                raise ProjectError(
                    f"trial {rec.id} ({rec.name}) is an imported capture: capture trials "
                    "cannot be deleted in this version of gaitlab (originals are kept)"
                )
            children = self._query(
                "SELECT DISTINCT t.id, t.name FROM trial_parents p JOIN trials t "
                "ON t.id = p.trial_id WHERE p.parent_id = ? ORDER BY t.id", (rec.id,)
            )
            if children:
                names = ", ".join(f"{r['id']} ({r['name']})" for r in children)
                raise ProjectError(
                    f"trial {rec.id} ({rec.name}) cannot be deleted: trials {names} were "
                    "derived from it; delete them first"
                )
            dirs = [self.path_of(rec.arrays_path)] + [
                self.path_of(r["result_path"])
                for r in self._query(
                    "SELECT result_path FROM analyses WHERE trial_id = ? AND "
                    "result_path IS NOT NULL", (rec.id,)
                )
            ]
            self.conn.execute("DELETE FROM trials WHERE id = ?", (rec.id,))
            for d in dirs:  # removed once the rows are gone for good
                tx.after_commit.append(lambda d=d: remove_path(d))

    # ------------------------------------------------------------------ tags

    def add_tag(self, trial: TrialRef | TrialRecord, tag: str) -> None:
        """Tag a trial (adding a tag it has already is fine)."""
        tag = self._check_name("tag", tag)
        with self._write():
            tid = self._trial_id(trial)
            self.conn.execute("INSERT OR IGNORE INTO tags(trial_id, tag) VALUES (?, ?)",
                              (tid, tag))

    def remove_tag(self, trial: TrialRef | TrialRecord, tag: str) -> bool:
        """Remove a tag from a trial; False when it did not have it."""
        with self._write():
            tid = self._trial_id(trial)
            cur = self.conn.execute("DELETE FROM tags WHERE trial_id = ? AND tag = ?",
                                    (tid, tag.strip()))
            return cur.rowcount > 0

    def tags(self, trial: TrialRef | TrialRecord | None = None) -> list[str]:
        """A trial's tags, or every tag used in the project, sorted."""
        if trial is None:
            rows = self._query("SELECT DISTINCT tag FROM tags ORDER BY tag")
        else:
            rows = self._query("SELECT tag FROM tags WHERE trial_id = ? ORDER BY tag",
                               (self._trial_id(trial),))
        return [r["tag"] for r in rows]

    # ------------------------------------------------------------------ analyses

    def _analysis(self, row: sqlite3.Row) -> AnalysisRecord:
        rp = row["result_path"]
        return AnalysisRecord(
            id=row["id"],
            trial_id=row["trial_id"],
            settings_key=row["settings_key"],
            settings=json.loads(row["settings_json"]),
            created_at=row["created_at"],
            status=row["status"],
            result_path=rp,
            result_dir=None if rp is None else self.path_of(rp),
            summary=json.loads(row["summary_json"]),
        )

    def store_analysis(
        self,
        trial: TrialRef | TrialRecord,
        settings: Mapping[str, Any],
        result_files: Mapping[str, bytes] | str | Path | None,
        summary: Mapping[str, Any],
        *,
        status: str = "complete",
    ) -> AnalysisRecord:
        """Cache the result of analysing ``trial`` with ``settings``.

        result_files: ``{file name: bytes}``, or a folder whose files are copied, or
            None.  The result folder appears atomically; an analysis already stored with
            the same settings is replaced (its old folder removed after the commit).
        summary: small JSON-able numbers for listings (e.g. peak moments).
        """
        settings = dict(settings)
        key = settings_key(settings)
        settings_text = canonical_json(settings)
        summary_text = canonical_json(dict(summary))
        if not isinstance(status, str) or not status:
            raise ParameterError("status", status, "a non-empty text")
        if isinstance(result_files, Mapping):
            for fname, data in result_files.items():
                if (not isinstance(fname, str) or not fname or "/" in fname or "\\" in fname
                        or fname in (".", "..") or is_temporary_name(fname)):
                    raise ParameterError("result file name", fname, "a plain file name")
                if not isinstance(data, bytes | bytearray | memoryview):
                    raise ParameterError(f"result file {fname}", type(data).__name__, "bytes")
        elif result_files is not None and not Path(result_files).is_dir():
            raise ParameterError("result_files", result_files, "a mapping or a folder")
        with self._write() as tx:
            tid = self._trial_id(trial)
            result_rel = None
            if result_files is not None:
                result_rel = f"{ANALYSES}/t{tid}-{key[:12]}-{self.new_token()}"
                folder = self.path_of(result_rel)
                tx.wrote(folder)
                with atomic_dir(folder) as tmp:
                    if isinstance(result_files, Mapping):
                        for fname, data in result_files.items():
                            (tmp / fname).write_bytes(bytes(data))
                    else:
                        _copy_tree(Path(result_files), tmp)
            old = self._query(
                "SELECT id, result_path FROM analyses WHERE trial_id = ? AND settings_key = ?",
                (tid, key),
            )
            values = (settings_text, self.clock(), status, result_rel, summary_text)
            if old:
                self.conn.execute(
                    "UPDATE analyses SET settings_json = ?, created_at = ?, status = ?, "
                    "result_path = ?, summary_json = ? WHERE id = ?", (*values, old[0]["id"])
                )
                aid = int(old[0]["id"])
                if old[0]["result_path"]:
                    old_dir = self.path_of(old[0]["result_path"])
                    tx.after_commit.append(lambda: remove_path(old_dir))
            else:
                cur = self.conn.execute(
                    "INSERT INTO analyses(trial_id, settings_key, settings_json, created_at, "
                    "status, result_path, summary_json) VALUES (?, ?, ?, ?, ?, ?, ?)",
                    (tid, key, *values),
                )
                aid = int(cur.lastrowid)
        return self._analysis(self._query("SELECT * FROM analyses WHERE id = ?", (aid,))[0])

    def find_analysis(
        self, trial: TrialRef | TrialRecord, settings: Mapping[str, Any]
    ) -> AnalysisRecord | None:
        """The analysis of ``trial`` stored with exactly these settings, or None."""
        rows = self._query(
            "SELECT * FROM analyses WHERE trial_id = ? AND settings_key = ?",
            (self._trial_id(trial), settings_key(settings)),
        )
        return self._analysis(rows[0]) if rows else None

    def analyses(self, trial: TrialRef | TrialRecord | None = None) -> list[AnalysisRecord]:
        """Every stored analysis (of one trial), oldest first."""
        if trial is None:
            rows = self._query("SELECT * FROM analyses ORDER BY id")
        else:
            rows = self._query("SELECT * FROM analyses WHERE trial_id = ? ORDER BY id",
                               (self._trial_id(trial),))
        return [self._analysis(r) for r in rows]

    # ------------------------------------------------------------------ verification

    def verify(self, *, repair: bool = False, deep: bool = False) -> VerifyReport:
        """Check the project; with ``repair`` remove leftovers of interrupted writes.

        See :func:`gaitlab.database.verify.verify_project`.
        """
        from gaitlab.database.verify import verify_project

        return verify_project(self, repair=repair, deep=deep)


def _float_or_none(x: float | None) -> float | None:
    return None if x is None else float(x)


def _copy_tree(src: Path, dst: Path) -> None:
    """Copy the files under ``src`` into the existing folder ``dst``, keeping subfolders."""
    for p in sorted(src.rglob("*")):
        target = dst / p.relative_to(src)
        if p.is_dir():
            target.mkdir(parents=True, exist_ok=True)
        elif p.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(p.read_bytes())
