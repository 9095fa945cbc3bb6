//! Embedded SQLite storage of signed tables and profiles.
//!
//! WAL mode with `synchronous=FULL`: once a write returns, it survives a `kill -9` or a power
//! cut. Tables are immutable: rows are only ever inserted. Every call blocks; the HTTP layer runs
//! them on the blocking pool.
//!
//! One write connection (writes are serialized anyway) and a few read connections, so that a
//! read never waits behind another read's blob (WAL lets readers run beside the writer).
//!
//! A storage fault must never turn into a silent loss: the file the service opened is
//! identified by (device, inode), and a write is committed only while the path still names that
//! file and it is writable. Corruption or a read-only file seen at run time is remembered, so
//! `/readyz` reports it until the service is restarted on a sound database.

use super::{
    cursor, AuditAction, AuditEvent, ProfileEntry, Store, StoreError, StoredTable, Summary, Svg, Written,
    MIGRATION_ZSTD_LEVEL, UNRECORDED,
};
use crate::timestamps::now_rfc3339;
use rusqlite::types::ValueRef;
use rusqlite::{
    params, Connection, ErrorCode, OpenFlags, OptionalExtension, Transaction, TransactionBehavior,
};
use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Condvar, Mutex, MutexGuard};
use std::time::Duration;

/// Which file a path names.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Identity {
    dev: u64,
    ino: u64,
}

impl Identity {
    fn of(path: &Path) -> Option<Self> {
        std::fs::metadata(path).ok().map(|m| Self { dev: m.dev(), ino: m.ino() })
    }
}

/// A fixed set of read-only connections; `get` waits for a free one (queries are short: the
/// largest thing read is one compressed report).
struct Readers {
    idle: Mutex<Vec<Connection>>,
    returned: Condvar,
}

struct Reader<'a> {
    pool: &'a Readers,
    conn: Option<Connection>,
}

impl Readers {
    fn get(&self) -> Reader<'_> {
        let mut idle = self.idle.lock().unwrap_or_else(|e| e.into_inner());
        loop {
            if let Some(conn) = idle.pop() {
                return Reader { pool: self, conn: Some(conn) };
            }
            idle = self.returned.wait(idle).unwrap_or_else(|e| e.into_inner());
        }
    }
}

impl std::ops::Deref for Reader<'_> {
    type Target = Connection;
    fn deref(&self) -> &Connection {
        self.conn.as_ref().expect("held until drop")
    }
}

impl Drop for Reader<'_> {
    fn drop(&mut self) {
        if let Some(conn) = self.conn.take() {
            self.pool.idle.lock().unwrap_or_else(|e| e.into_inner()).push(conn);
            self.pool.returned.notify_one();
        }
    }
}

/// Read connections: enough that `/readyz`, table GETs and report GETs do not queue behind
/// each other on a small machine.
const READERS: usize = 4;

pub struct SqliteStore {
    path: PathBuf,
    identity: Identity,
    /// The `-wal` file's identity at open: deleting it loses what it holds.
    wal_identity: Option<Identity>,
    /// SQLite fell back to read-only at open (the file was not writable).
    opened_read_only: bool,
    /// Corruption or read-only seen at run time; kept until restart.
    fault: Mutex<Option<String>>,
    /// Whether the rescue of a deleted file has been tried (once).
    rescued: AtomicBool,
    readers: Readers,
    /// A connection of its own for `/readyz`, so that readiness never queues behind reads.
    probe: Mutex<Connection>,
    /// A connection of its own for `report.svg`: anonymous report clients never take a read
    /// connection from table and profile reads (robots). The HTTP layer bounds how many report
    /// reads wait for it.
    report_reader: Mutex<Connection>,
    /// Declared last, so dropped last: the last connection to close checkpoints the WAL into
    /// the database file, and only this one may write.
    writer: Mutex<Connection>,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS gain_tables (
    id TEXT PRIMARY KEY,
    specification_hash TEXT NOT NULL,
    table_json TEXT NOT NULL,
    jws TEXT NOT NULL,
    key_id TEXT NOT NULL,
    created_at TEXT NOT NULL,
    -- schema 1: a zstd BLOB; schema 0 wrote the SVG as TEXT (both are read)
    report_svg TEXT
);
CREATE TABLE IF NOT EXISTS profiles (
    name TEXT PRIMARY KEY,
    table_id TEXT NOT NULL REFERENCES gain_tables(id),
    updated_at TEXT NOT NULL
);
-- Start-up reads the distinct kids to check every table's key is there: without an index that
-- scans every row (0.4-0.5 s for 5,800 tables), with it a covering-index scan (0.01 s).
CREATE INDEX IF NOT EXISTS gain_tables_key_id ON gain_tables(key_id);
-- Infeasibility answers, by specification hash and the service version that found them.
CREATE TABLE IF NOT EXISTS infeasible_answers (
    specification_hash TEXT NOT NULL,
    service_version TEXT NOT NULL,
    answer_json TEXT NOT NULL,
    PRIMARY KEY (specification_hash, service_version)
);
";

/// `PRAGMA user_version` of the current schema (1: reports stored zstd-compressed; 2: the audit
/// trail).
const SCHEMA_VERSION: i64 = 2;

/// Schema 2: the append-only audit trail. Made by the migration (not [`SCHEMA`]) so that the
/// backfill of what existed before runs exactly once, in the transaction that creates it.
const AUDIT_SCHEMA: &str = "
CREATE TABLE audit_events (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    at TEXT NOT NULL,
    actor TEXT NOT NULL,
    action TEXT NOT NULL CHECK (action IN ('table.created', 'profile.set')),
    table_id TEXT NOT NULL,
    profile TEXT,
    previous_table_id TEXT
);
-- A profile's history is read by (profile, seq).
CREATE INDEX audit_events_profile ON audit_events(profile, seq);
-- Append-only: who did what is never rewritten, whatever the caller.
CREATE TRIGGER audit_events_no_update BEFORE UPDATE ON audit_events
BEGIN SELECT RAISE(ABORT, 'the audit trail is append-only: UPDATE refused'); END;
CREATE TRIGGER audit_events_no_delete BEFORE DELETE ON audit_events
BEGIN SELECT RAISE(ABORT, 'the audit trail is append-only: DELETE refused'); END;
";

/// The columns of an [`AuditEvent`], in the order [`audit_event`] reads them.
const AUDIT_COLUMNS: &str = "seq, at, actor, action, table_id, profile, previous_table_id";

/// Rows compressed per transaction by the migration to schema 1, so that a big database is
/// migrated in steps that each commit (an interrupted start resumes where it stopped).
const MIGRATION_BATCH: i64 = 64;

/// Whether an error means the file's content is damaged.
fn is_corruption(e: &rusqlite::Error) -> bool {
    matches!(e.sqlite_error_code(), Some(ErrorCode::DatabaseCorrupt | ErrorCode::NotADatabase))
}

impl SqliteStore {
    /// Opens (creating if need be), checks and migrates the database. A corrupt file is refused;
    /// a read-only one is opened for reads (and `/readyz` says it is not ready).
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let corrupt = |e: rusqlite::Error| {
            if is_corruption(&e) {
                StoreError::Corrupt { path: path.to_path_buf(), detail: e.to_string() }
            } else {
                StoreError::Sqlite(e)
            }
        };
        let writer = Connection::open(path).map_err(corrupt)?;
        let opened_read_only = writer.is_readonly(rusqlite::MAIN_DB).map_err(corrupt)?;
        configure(&writer).map_err(corrupt)?;
        quick_check(&writer, path)?;
        if !opened_read_only {
            writer.execute_batch(SCHEMA).map_err(corrupt)?;
            migrate(&writer).map_err(corrupt)?;
        } else {
            tracing::error!(path = %path.display(), "the database is read-only: serving reads, refusing writes");
        }
        let identity = Identity::of(path).ok_or_else(|| StoreError::Replaced { path: path.to_path_buf() })?;
        let read_only = || -> Result<Connection, StoreError> {
            let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
            let conn = Connection::open_with_flags(path, flags).map_err(corrupt)?;
            conn.busy_timeout(Duration::from_secs(5))?;
            Ok(conn)
        };
        let readers = (0..READERS).map(|_| read_only()).collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            path: path.to_path_buf(),
            identity,
            wal_identity: Identity::of(&wal_path(path)),
            opened_read_only,
            fault: Mutex::new(None),
            rescued: AtomicBool::new(false),
            readers: Readers { idle: Mutex::new(readers), returned: Condvar::new() },
            probe: Mutex::new(read_only()?),
            report_reader: Mutex::new(read_only()?),
            writer: Mutex::new(writer),
        })
    }

    fn writer(&self) -> MutexGuard<'_, Connection> {
        // A panic while holding the lock cannot leave SQLite inconsistent (it has its own journal).
        self.writer.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// A read connection (waits for a free one).
    fn conn(&self) -> Reader<'_> {
        self.readers.get()
    }

    /// Maps an SQLite error to what it means for the service, remembering lasting faults.
    fn classify(&self, e: rusqlite::Error) -> StoreError {
        let path = self.path.clone();
        let detail = e.to_string();
        match e.sqlite_error_code() {
            Some(ErrorCode::DiskFull) => StoreError::Full { path },
            Some(ErrorCode::ReadOnly) => {
                self.remember_fault(&format!("read-only: {detail}"));
                StoreError::ReadOnly { path, detail }
            }
            Some(ErrorCode::DatabaseCorrupt | ErrorCode::NotADatabase) => {
                tracing::error!(path = %path.display(), %detail, "database corruption seen");
                self.remember_fault(&format!("corrupt: {detail}"));
                StoreError::Corrupt { path, detail }
            }
            Some(
                ErrorCode::DatabaseBusy
                | ErrorCode::DatabaseLocked
                | ErrorCode::SystemIoFailure
                | ErrorCode::CannotOpen
                | ErrorCode::PermissionDenied,
            ) => StoreError::Unavailable { path, detail },
            _ => StoreError::Sqlite(e),
        }
    }

    fn remember_fault(&self, what: &str) {
        self.fault.lock().unwrap_or_else(|e| e.into_inner()).get_or_insert_with(|| what.to_string());
    }

    /// [`Self::file_state`], and the [`Self::rescue`] of a deleted file. Not to be called with
    /// the write lock held.
    fn check_file(&self) -> Result<(), StoreError> {
        let state = self.file_state();
        if let Err(StoreError::Replaced { .. }) = state {
            self.rescue();
        }
        state
    }

    /// Whether the path still names the file opened at start, and it can be written: checked by
    /// `/readyz` and inside every write transaction before it commits.
    fn file_state(&self) -> Result<(), StoreError> {
        let path = self.path.clone();
        if Identity::of(&self.path) != Some(self.identity)
            || (self.wal_identity.is_some() && Identity::of(&wal_path(&self.path)) != self.wal_identity)
        {
            return Err(StoreError::Replaced { path });
        }
        if self.opened_read_only {
            return Err(StoreError::ReadOnly {
                path,
                detail: "it was read-only when the service started".into(),
            });
        }
        if let Err(e) = writable(&self.path) {
            return Err(StoreError::ReadOnly { path, detail: e.to_string() });
        }
        if let Some(fault) = self.fault.lock().unwrap_or_else(|e| e.into_inner()).clone() {
            return Err(if fault.starts_with("corrupt") {
                StoreError::Corrupt { path, detail: fault }
            } else {
                StoreError::ReadOnly { path, detail: fault }
            });
        }
        Ok(())
    }

    /// Once, when the file or its WAL is no longer at the path: what the open descriptors still
    /// hold is saved, so that a restart loses nothing acknowledged. A deleted WAL is checkpointed
    /// into the database file; otherwise a copy is written next to the path (`VACUUM INTO`) and,
    /// if the path is empty, linked into place (never over another file).
    fn rescue(&self) {
        if self.rescued.swap(true, Ordering::SeqCst) {
            return;
        }
        let conn = self.writer();
        let shown = self.path.display().to_string();
        if Identity::of(&self.path) == Some(self.identity) {
            let done = conn.query_row("PRAGMA wal_checkpoint(TRUNCATE)", [], |r| r.get::<_, i64>(0));
            tracing::error!(path = %shown, ?done, "the database's WAL was deleted: checkpointed into the database; restart the service");
            return;
        }
        let stamp =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs());
        let copy = PathBuf::from(format!("{shown}.rescued-{stamp}"));
        if let Err(e) = conn.execute("VACUUM INTO ?1", [copy.to_string_lossy()]) {
            tracing::error!(path = %shown, error = %e, "the database file was deleted or replaced, and its content could not be saved");
            return;
        }
        match std::fs::hard_link(&copy, &self.path) {
            Ok(()) => {
                let _ = std::fs::remove_file(&copy);
                tracing::error!(path = %shown, "the database file was deleted while in use: its content was written back; restart the service");
            }
            Err(e) => tracing::error!(path = %shown, copy = %copy.display(), error = %e,
                "the database file was replaced while in use: its content was saved to the copy; restart the service"),
        }
    }

    /// Runs `f` in an immediate transaction (the write lock taken at BEGIN, so whatever `f` reads
    /// or stamps is the state and time of the commit) and commits only if the file is still the
    /// one opened and writable; otherwise rolls back.
    fn write<T>(&self, f: impl FnOnce(&Transaction) -> rusqlite::Result<T>) -> Result<T, StoreError> {
        self.check_file()?;
        let mut conn = self.writer();
        let tx =
            conn.transaction_with_behavior(TransactionBehavior::Immediate).map_err(|e| self.classify(e))?;
        let value = f(&tx).map_err(|e| self.classify(e))?;
        self.file_state()?;
        tx.commit().map_err(|e| self.classify(e))?;
        Ok(value)
    }

    /// Reads with a pooled connection, classifying errors.
    fn read<T>(&self, f: impl FnOnce(&Connection) -> rusqlite::Result<T>) -> Result<T, StoreError> {
        let conn = self.conn();
        f(&conn).map_err(|e| self.classify(e))
    }

    fn audit_query(&self, sql: &str, args: impl rusqlite::Params) -> Result<Vec<AuditEvent>, StoreError> {
        let found = self.read(|c| c.prepare_cached(sql)?.query_map(args, audit_event)?.collect());
        match found {
            // A database opened read-only that an older version wrote has no trail yet.
            Err(StoreError::Sqlite(e)) if e.to_string().contains("no such table") => Ok(Vec::new()),
            other => other,
        }
    }
}

impl Store for SqliteStore {
    /// The file is the one opened, writable, with no corruption seen, and answers. Two `stat`s,
    /// one `access` and a header read: cheap enough to poll.
    fn readiness(&self) -> Result<(), StoreError> {
        self.check_file()?;
        let probe = self.probe.lock().unwrap_or_else(|e| e.into_inner());
        probe.query_row("PRAGMA schema_version", [], |_| Ok(())).map_err(|e| self.classify(e))
    }

    /// No solver work for a write that would be refused anyway: the file as for `/readyz`, and
    /// [`MIN_FREE_BYTES`] free on its file system. The write itself checks again before it
    /// commits (and a disk that fills meanwhile fails it with SQLITE_FULL, rolled back).
    fn check_writable(&self) -> Result<(), StoreError> {
        self.check_file()?;
        match free_bytes(&self.path) {
            Ok(free) if free < MIN_FREE_BYTES => {
                tracing::warn!(path = %self.path.display(), free, "too little free disk space for a table: refused before its synthesis");
                Err(StoreError::Full { path: self.path.clone() })
            }
            Ok(_) => Ok(()),
            // Nothing known: the write will tell.
            Err(e) => {
                tracing::warn!(path = %self.path.display(), error = %e, "the free disk space cannot be read");
                Ok(())
            }
        }
    }

    fn insert_table(
        &self,
        t: &StoredTable,
        specification_hash: &str,
        report: Option<&Svg>,
        actor: &str,
    ) -> Result<Written, StoreError> {
        let report = report.map(svg_value);
        let jws = super::detach_jws(&t.jws, &t.table_json);
        self.write(|tx| {
            let n = tx.execute(
                "INSERT OR IGNORE INTO gain_tables (id, specification_hash, table_json, jws, key_id, created_at, report_svg)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
                params![t.id, specification_hash, t.table_json, jws, t.key_id, t.created_at, report],
            )?;
            if n == 0 {
                return Ok(Written::Existed);
            }
            let at = now_rfc3339();
            append(tx, &at, actor, AuditAction::TableCreated, &t.id, None, None)?;
            Ok(Written::Created)
        })
    }

    fn table(&self, id: &str) -> Result<Option<StoredTable>, StoreError> {
        self.read(|c| {
            c.prepare_cached("SELECT id, table_json, jws, key_id, created_at FROM gain_tables WHERE id = ?1")?
                .query_row([id], |r| {
                    let (table_json, jws): (String, String) = (r.get(1)?, r.get(2)?);
                    Ok(StoredTable {
                        id: r.get(0)?,
                        jws: super::attach_jws(&jws, &table_json),
                        table_json,
                        key_id: r.get(3)?,
                        created_at: r.get(4)?,
                    })
                })
                .optional()
        })
    }

    fn report(&self, id: &str) -> Result<Option<Option<Svg>>, StoreError> {
        let c = self.report_reader.lock().unwrap_or_else(|e| e.into_inner());
        let read = || {
            c.prepare_cached("SELECT report_svg FROM gain_tables WHERE id = ?1")?
                .query_row([id], |r| {
                    Ok(match r.get_ref(0)? {
                        ValueRef::Blob(b) => Some(Svg::Zstd(b.to_vec())),
                        ValueRef::Text(t) => Some(Svg::Plain(t.to_vec())),
                        _ => None,
                    })
                })
                .optional()
        };
        read().map_err(|e| self.classify(e))
    }

    fn list(&self, after: Option<&str>, limit: u32) -> Result<Vec<Summary>, StoreError> {
        self.read(|c| {
            let mut stmt = c.prepare_cached(
                "SELECT id, specification_hash, key_id, created_at FROM gain_tables
                 WHERE id > ?1 ORDER BY id LIMIT ?2",
            )?;
            let rows = stmt.query_map(params![after.unwrap_or(""), limit], |r| {
                Ok(Summary {
                    id: r.get(0)?,
                    specification_hash: r.get(1)?,
                    key_id: r.get(2)?,
                    created_at: r.get(3)?,
                })
            })?;
            rows.collect()
        })
    }

    fn put_profile(
        &self,
        name: &str,
        table_id: &str,
        actor: &str,
    ) -> Result<Option<(Written, String)>, StoreError> {
        self.write(|tx| {
            let found = tx.query_row("SELECT 1 FROM gain_tables WHERE id = ?1", [table_id], |_| Ok(())).optional()?;
            if found.is_none() {
                return Ok(None);
            }
            let previous: Option<String> =
                tx.query_row("SELECT table_id FROM profiles WHERE name = ?1", [name], |r| r.get(0)).optional()?;
            let updated_at = now_rfc3339();
            tx.execute(
                "INSERT INTO profiles (name, table_id, updated_at) VALUES (?1, ?2, ?3)
                 ON CONFLICT(name) DO UPDATE SET table_id = excluded.table_id, updated_at = excluded.updated_at",
                params![name, table_id, updated_at],
            )?;
            let action = AuditAction::ProfileSet;
            append(tx, &updated_at, actor, action, table_id, Some(name), previous.as_deref())?;
            Ok(Some((if previous.is_some() { Written::Existed } else { Written::Created }, updated_at)))
        })
    }

    /// The single writer commits events in `seq` order.
    fn audit(&self, after: Option<i64>, limit: u32) -> Result<Vec<AuditEvent>, StoreError> {
        let sql = format!("SELECT {AUDIT_COLUMNS} FROM audit_events WHERE seq > ?1 ORDER BY seq LIMIT ?2");
        self.audit_query(&sql, params![cursor(after), limit])
    }

    fn profile_history(
        &self,
        name: &str,
        after: Option<i64>,
        limit: u32,
    ) -> Result<Vec<AuditEvent>, StoreError> {
        let sql = format!(
            "SELECT {AUDIT_COLUMNS} FROM audit_events
             WHERE profile = ?1 AND action = 'profile.set' AND seq > ?2 ORDER BY seq LIMIT ?3"
        );
        self.audit_query(&sql, params![name, cursor(after), limit])
    }

    fn profile(&self, name: &str) -> Result<Option<String>, StoreError> {
        self.read(|c| {
            c.prepare_cached("SELECT table_id FROM profiles WHERE name = ?1")?
                .query_row([name], |r| r.get(0))
                .optional()
        })
    }

    fn profiles(&self, after: Option<&str>, limit: u32) -> Result<Vec<ProfileEntry>, StoreError> {
        self.read(|c| {
            let mut stmt = c.prepare_cached(
                "SELECT name, table_id, updated_at FROM profiles WHERE name > ?1 ORDER BY name LIMIT ?2",
            )?;
            let rows = stmt.query_map(params![after.unwrap_or(""), limit], |r| {
                Ok(ProfileEntry { name: r.get(0)?, table_id: r.get(1)?, updated_at: r.get(2)? })
            })?;
            rows.collect()
        })
    }
    fn key_ids(&self) -> Result<Vec<String>, StoreError> {
        let conn = self.conn();
        let mut stmt = conn.prepare("SELECT DISTINCT key_id FROM gain_tables ORDER BY key_id")?;
        let kids = stmt.query_map([], |r| r.get(0))?.collect::<Result<_, _>>()?;
        Ok(kids)
    }

    fn infeasible(
        &self,
        specification_hash: &str,
        service_version: &str,
    ) -> Result<Option<String>, StoreError> {
        let found = self.read(|c| {
            c.prepare_cached(
                "SELECT answer_json FROM infeasible_answers WHERE specification_hash = ?1 AND service_version = ?2",
            )?
            .query_row([specification_hash, service_version], |r| r.get(0))
            .optional()
        });
        match found {
            // A database opened read-only that an older version wrote has no such table: it
            // remembers no answer.
            Err(StoreError::Sqlite(e)) if e.to_string().contains("no such table") => Ok(None),
            other => other,
        }
    }

    fn remember_infeasible(
        &self,
        specification_hash: &str,
        service_version: &str,
        answer_json: &str,
    ) -> Result<(), StoreError> {
        self.write(|tx| {
            tx.execute(
                "INSERT OR IGNORE INTO infeasible_answers (specification_hash, service_version, answer_json)
                 VALUES (?1, ?2, ?3)",
                params![specification_hash, service_version, answer_json],
            )
        })
        .map(|_| ())
    }
}

fn configure(conn: &Connection) -> rusqlite::Result<()> {
    conn.busy_timeout(Duration::from_secs(5))?;
    conn.pragma_update(None, "journal_mode", "WAL")?;
    conn.pragma_update(None, "synchronous", "FULL")?;
    conn.pragma_update(None, "foreign_keys", "ON")
}

/// `PRAGMA quick_check(1)`: the b-tree structure of every page, stopping at the first problem
/// (it reads the whole file, but not the cross-checks of indexes that `integrity_check` does).
fn quick_check(conn: &Connection, path: &Path) -> Result<(), StoreError> {
    let started = std::time::Instant::now();
    let verdict: Result<String, _> = conn.query_row("PRAGMA quick_check(1)", [], |r| r.get(0));
    let detail = match verdict {
        Ok(v) if v == "ok" => {
            tracing::info!(path = %path.display(), ms = started.elapsed().as_millis() as u64, "database quick_check ok");
            return Ok(());
        }
        Ok(v) => v,
        Err(e) if is_corruption(&e) => e.to_string(),
        Err(e) => return Err(StoreError::Sqlite(e)),
    };
    Err(StoreError::Corrupt { path: path.to_path_buf(), detail: format!("quick_check: {detail}") })
}

/// Brings the schema to [`SCHEMA_VERSION`], one step per version.
fn migrate(conn: &Connection) -> rusqlite::Result<()> {
    let version = user_version(conn)?;
    if version >= SCHEMA_VERSION {
        return Ok(());
    }
    if version < 1 {
        compress_reports(conn)?;
    }
    if version < 2 {
        add_audit_trail(conn)?;
    }
    Ok(())
}

/// Schema 1 -> 2, in one transaction: the audit trail, backfilled with one TableCreated per
/// existing table (by `created_at`, then id) and then one ProfileSet per existing profile, all by
/// [`UNRECORDED`] (who made them was not recorded). The write lock is taken first and the
/// version read again under it: another process opening the same file at once may have just
/// migrated it.
fn add_audit_trail(conn: &Connection) -> rusqlite::Result<()> {
    let tx = Transaction::new_unchecked(conn, TransactionBehavior::Immediate)?;
    if user_version(&tx)? >= 2 {
        return Ok(());
    }
    tx.execute_batch(AUDIT_SCHEMA)?;
    let tables = tx.execute(
        "INSERT INTO audit_events (at, actor, action, table_id)
         SELECT created_at, ?1, 'table.created', id FROM gain_tables ORDER BY created_at, id",
        [UNRECORDED],
    )?;
    let profiles = tx.execute(
        "INSERT INTO audit_events (at, actor, action, table_id, profile)
         SELECT updated_at, ?1, 'profile.set', table_id, name FROM profiles ORDER BY updated_at, name",
        [UNRECORDED],
    )?;
    tx.pragma_update(None, "user_version", 2)?;
    tx.commit()?;
    tracing::info!(tables, profiles, "database schema at version 2 (audit trail)");
    Ok(())
}

/// Appends one audit event (inside the caller's write transaction).
fn append(
    tx: &Transaction,
    at: &str,
    actor: &str,
    action: AuditAction,
    table_id: &str,
    profile: Option<&str>,
    previous_table_id: Option<&str>,
) -> rusqlite::Result<()> {
    tx.prepare_cached(
        "INSERT INTO audit_events (at, actor, action, table_id, profile, previous_table_id)
         VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
    )?
    .execute(params![at, actor, action.as_str(), table_id, profile, previous_table_id])?;
    Ok(())
}

/// An [`AuditEvent`] from a row of [`AUDIT_COLUMNS`].
fn audit_event(r: &rusqlite::Row) -> rusqlite::Result<AuditEvent> {
    let name: String = r.get(3)?;
    let action = AuditAction::parse(&name).ok_or_else(|| {
        let unknown = format!("unknown audit action {name:?}");
        rusqlite::Error::FromSqlConversionFailure(3, rusqlite::types::Type::Text, unknown.into())
    })?;
    Ok(AuditEvent {
        seq: r.get(0)?,
        at: r.get(1)?,
        actor: r.get(2)?,
        action,
        table_id: r.get(4)?,
        profile: r.get(5)?,
        previous_table_id: r.get(6)?,
    })
}

/// Schema 0 -> 1: reports stored as TEXT are compressed, a batch per transaction.
fn compress_reports(conn: &Connection) -> rusqlite::Result<()> {
    let started = std::time::Instant::now();
    let mut migrated = 0usize;
    loop {
        let batch: Vec<(String, String)> = conn
            .prepare("SELECT id, report_svg FROM gain_tables WHERE typeof(report_svg) = 'text' LIMIT ?1")?
            .query_map([MIGRATION_BATCH], |r| Ok((r.get(0)?, r.get(1)?)))?
            .collect::<Result<_, _>>()?;
        if batch.is_empty() {
            break;
        }
        let tx = conn.unchecked_transaction()?;
        for (id, svg) in &batch {
            tx.execute(
                "UPDATE gain_tables SET report_svg = ?1 WHERE id = ?2",
                params![svg_value(&Svg::compress_at(svg, MIGRATION_ZSTD_LEVEL)), id],
            )?;
        }
        tx.commit()?;
        migrated += batch.len();
        tracing::info!(migrated, "compressing stored reports");
    }
    raise_version(conn, 1)?;
    tracing::info!(migrated, ms = started.elapsed().as_millis() as u64, "database schema at version 1");
    Ok(())
}

fn user_version(conn: &Connection) -> rusqlite::Result<i64> {
    conn.query_row("PRAGMA user_version", [], |r| r.get(0))
}

/// Sets the schema version to `version` unless it is already past it: another process opening
/// the file at once may have migrated further meanwhile (read again under the write lock).
fn raise_version(conn: &Connection, version: i64) -> rusqlite::Result<()> {
    let tx = Transaction::new_unchecked(conn, TransactionBehavior::Immediate)?;
    if user_version(&tx)? < version {
        tx.pragma_update(None, "user_version", version)?;
    }
    tx.commit()
}

/// How an [`Svg`] is stored: zstd as a BLOB, plain as TEXT.
fn svg_value(svg: &Svg) -> rusqlite::types::Value {
    match svg {
        Svg::Zstd(b) => rusqlite::types::Value::Blob(b.clone()),
        Svg::Plain(b) => rusqlite::types::Value::Text(String::from_utf8_lossy(b).into_owned()),
    }
}

fn wal_path(path: &Path) -> PathBuf {
    let mut name = path.as_os_str().to_owned();
    name.push("-wal");
    PathBuf::from(name)
}

/// Free space below which no synthesis is started (1 MiB): a table with its report and audit
/// event takes at most 128 KiB in the file (tests/hostile/storage.rs checks it), written once
/// to the WAL and once to the file at the checkpoint, with the b-tree pages they touch; the
/// rest is headroom for the WAL. Less than this and the write would most likely fail after
/// the whole synthesis (0.75-0.92 s each on a 3 MiB tmpfs before this check, issue 22).
const MIN_FREE_BYTES: u64 = 1024 * 1024;

/// The bytes an unprivileged writer may still use on the file system holding `path`
/// (`statvfs`: available blocks times the fragment size).
fn free_bytes(path: &Path) -> std::io::Result<u64> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes())
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    // SAFETY: an all-zero statvfs is a valid value of this plain C struct.
    let mut stats: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: `c` is a valid NUL-terminated string and `stats` a valid statvfs, both outliving
    // the call, which only writes `stats`.
    if unsafe { libc::statvfs(c.as_ptr(), &mut stats) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok((stats.f_bavail as u64).saturating_mul(stats.f_frsize as u64))
}

/// `access(W_OK)`: what the kernel says of writing the file now (a read-only mount, or a mode
/// that denies this user), without writing.
fn writable(path: &Path) -> std::io::Result<()> {
    use std::os::unix::ffi::OsStrExt;
    let c = std::ffi::CString::new(path.as_os_str().as_bytes())
        .map_err(|e| std::io::Error::new(std::io::ErrorKind::InvalidInput, e))?;
    // SAFETY: `c` is a valid NUL-terminated string that outlives the call.
    if unsafe { libc::access(c.as_ptr(), libc::W_OK) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(id: &str) -> StoredTable {
        StoredTable {
            id: id.into(),
            table_json: "{}".into(),
            jws: "a.b.c".into(),
            key_id: "k".into(),
            created_at: "2026-01-01T00:00:00Z".into(),
        }
    }

    #[test]
    fn tables_are_immutable_and_paged() {
        let dir = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(&dir.path().join("db.sqlite")).unwrap();
        assert_eq!(store.insert_table(&table("b"), "h", None, "test").unwrap(), Written::Created);
        let mut other = table("b");
        other.table_json = "{\"x\":1}".into();
        assert_eq!(store.insert_table(&other, "h", None, "test").unwrap(), Written::Existed);
        assert_eq!(store.table("b").unwrap().unwrap().table_json, "{}");
        store.insert_table(&table("a"), "h", None, "test").unwrap();
        store.insert_table(&table("c"), "h", None, "test").unwrap();
        let ids = |v: Vec<Summary>| v.into_iter().map(|s| s.id).collect::<Vec<_>>();
        assert_eq!(ids(store.list(None, 2).unwrap()), ["a", "b"]);
        assert_eq!(ids(store.list(Some("b"), 2).unwrap()), ["c"]);
    }

    #[test]
    fn reports_are_stored_compressed_and_come_back_whole() {
        let dir = tempfile::tempdir().unwrap();
        let store = SqliteStore::open(&dir.path().join("db.sqlite")).unwrap();
        let svg: String = (0..2000).map(|i| format!("<line x1=\"{i}\" y1=\"{}\"/>", i % 37)).collect();
        let compressed = Svg::compress(&svg);
        let Svg::Zstd(bytes) = &compressed else { panic!("zstd") };
        assert!(bytes.len() * 5 < svg.len(), "{} of {}", bytes.len(), svg.len());
        let mut gunzipped = Vec::new();
        std::io::Read::read_to_end(
            &mut flate2::read::GzDecoder::new(&compressed.gzip().unwrap()[..]),
            &mut gunzipped,
        )
        .unwrap();
        assert_eq!(gunzipped, svg.as_bytes());
        store.insert_table(&table("a"), "h", Some(&compressed), "test").unwrap();
        store.insert_table(&table("b"), "h", None, "test").unwrap();
        let back = store.report("a").unwrap().unwrap().unwrap();
        assert_eq!(back, compressed);
        assert_eq!(back.plain().unwrap(), svg.as_bytes());
        assert_eq!(store.report("b").unwrap(), Some(None));
        assert_eq!(store.report("missing").unwrap(), None);
    }

    #[test]
    fn a_schema_0_database_has_its_reports_compressed_at_open() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db.sqlite");
        let svg = "<svg>".to_string() + &"<path d=\"M 1 2 L 3 4\"/>".repeat(500) + "</svg>";
        {
            let old = Connection::open(&path).unwrap();
            old.execute_batch(SCHEMA).unwrap();
            old.execute("INSERT INTO gain_tables VALUES ('a', 'h', '{}', 'a.b.c', 'k', 'now', ?1)", [&svg])
                .unwrap();
        }
        let store = SqliteStore::open(&path).unwrap();
        let back = store.report("a").unwrap().unwrap().unwrap();
        assert!(matches!(back, Svg::Zstd(_)), "compressed by the migration");
        assert_eq!(back.plain().unwrap(), svg.as_bytes());
        let version: i64 = store.writer().query_row("PRAGMA user_version", [], |r| r.get(0)).unwrap();
        assert_eq!(version, SCHEMA_VERSION);
    }

    #[test]
    fn a_schema_1_database_gets_its_tables_and_profiles_backfilled_unrecorded() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db.sqlite");
        {
            let old = Connection::open(&path).unwrap();
            old.execute_batch(SCHEMA).unwrap();
            for (id, at) in
                [("b", "2026-01-02T00:00:00Z"), ("c", "2026-01-01T00:00:00Z"), ("a", "2026-01-02T00:00:00Z")]
            {
                old.execute(
                    "INSERT INTO gain_tables VALUES (?1, 'h', '{}', 'a.b.c', 'k', ?2, NULL)",
                    [id, at],
                )
                .unwrap();
            }
            old.execute("INSERT INTO profiles VALUES ('fleet', 'b', '2026-01-03T00:00:00Z')", []).unwrap();
            old.pragma_update(None, "user_version", 1).unwrap();
        }
        let store = SqliteStore::open(&path).unwrap();
        let event = |seq, at: &str, action, table: &str, profile: Option<&str>| AuditEvent {
            seq,
            at: at.into(),
            actor: UNRECORDED.into(),
            action,
            table_id: table.into(),
            profile: profile.map(Into::into),
            previous_table_id: None,
        };
        let created = AuditAction::TableCreated;
        assert_eq!(
            store.audit(None, 10).unwrap(),
            [
                event(1, "2026-01-01T00:00:00Z", created, "c", None),
                event(2, "2026-01-02T00:00:00Z", created, "a", None),
                event(3, "2026-01-02T00:00:00Z", created, "b", None),
                event(4, "2026-01-03T00:00:00Z", AuditAction::ProfileSet, "b", Some("fleet")),
            ],
            "by created_at, then id; then the profiles"
        );
        drop(store);
        let again = SqliteStore::open(&path).unwrap();
        assert_eq!(again.audit(None, 10).unwrap().len(), 4, "backfilled once");
        store_version_is_current(&again);
    }

    fn store_version_is_current(store: &SqliteStore) {
        let version: i64 = store.writer().query_row("PRAGMA user_version", [], |r| r.get(0)).unwrap();
        assert_eq!(version, SCHEMA_VERSION);
    }

    #[test]
    fn no_write_is_committed_once_the_file_is_gone_or_replaced() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db.sqlite");
        let store = SqliteStore::open(&path).unwrap();
        store.insert_table(&table("a"), "h", None, "test").unwrap();
        store.readiness().unwrap();
        std::fs::rename(&path, dir.path().join("moved.sqlite")).unwrap();
        assert!(matches!(store.readiness(), Err(StoreError::Replaced { .. })));
        assert!(matches!(
            store.insert_table(&table("b"), "h", None, "test"),
            Err(StoreError::Replaced { .. })
        ));
        std::fs::write(&path, b"").unwrap();
        assert!(matches!(store.readiness(), Err(StoreError::Replaced { .. })), "another file at the path");
        assert!(store.table("a").unwrap().is_some(), "reads of the open file still answer");
        assert_eq!(store.table("b").unwrap(), None, "the refused write was rolled back");
    }

    #[test]
    fn a_corrupt_file_is_refused_at_open_naming_it() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("db.sqlite");
        {
            let store = SqliteStore::open(&path).unwrap();
            let svg: String = (0..20_000).map(|i| format!("{i:08x}")).collect();
            for i in 0..20 {
                store
                    .insert_table(
                        &table(&format!("t{i}")),
                        "h",
                        Some(&Svg::Plain(svg.clone().into_bytes())),
                        "test",
                    )
                    .unwrap();
            }
        }
        let mut bytes = std::fs::read(&path).unwrap();
        let middle = bytes.len() / 2 / 4096 * 4096;
        bytes[middle..middle + 3 * 4096].fill(0xA5);
        std::fs::write(&path, &bytes).unwrap();
        let Err(e) = SqliteStore::open(&path) else { panic!("a corrupt file opened") };
        assert!(matches!(e, StoreError::Corrupt { .. }), "{e}");
        assert!(e.to_string().contains(&path.display().to_string()), "{e}");
    }
}
