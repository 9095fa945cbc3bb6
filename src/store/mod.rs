//! Storage of signed tables, profiles and remembered infeasible answers: one [`Store`] trait,
//! two implementations. [`SqliteStore`] is the embedded default (one process, one file);
//! [`PostgresStore`] is for several replicas sharing one database (`--database-url`).
//!
//! The trait is synchronous: the HTTP layer calls it on tokio's blocking pool (see
//! `ApiContext::with_store`), which is what SQLite needs anyway, and the PostgreSQL store drives
//! its own small runtime from those threads, with every wait bounded.
//!
//! What both guarantee (and `tests/store` checks on both): tables are immutable and
//! content-addressed, so a write of an id that exists changes nothing and reports `Existed`
//! (two replicas creating one specification at once store one row); a write returns only once
//! it is durable; a profile update is last-commit-wins and stamped with the time of its commit.
//!
//! The audit trail (`audit_events`): every table created and every profile set appends one
//! [`AuditEvent`] naming the write token that made it, in the SAME transaction as the change, so
//! a change is never stored without its event nor an event without its change (an `Existed`
//! insert appends nothing). The trail is append-only, enforced by the database itself (triggers
//! abort any UPDATE or DELETE, and in PostgreSQL a TRUNCATE), so a bug or a stray statement
//! cannot rewrite who did what (dropping the table or its triggers still can: that takes the
//! schema's owner, not a row write). `seq` follows commit order, also across replicas
//! (PostgreSQL takes a transaction-level advisory lock before the insert, held to the commit;
//! SQLite has one writer), so a reader paging with `after` = the last `seq` it saw never misses
//! an event that commits later with a smaller `seq`. Order the trail by `seq`, not `at`: `at` is
//! the change's own stamp (a profile's `updated_at`), ordered within one profile but, across
//! profiles on PostgreSQL, possibly a few microseconds out of `seq` order.

mod postgres;
mod sqlite;

pub use postgres::PostgresStore;
pub use sqlite::SqliteStore;

use std::io::Write;
use std::path::PathBuf;
use thiserror::Error;

/// What the HTTP layer needs of a store. Every method blocks: call it on the blocking pool.
pub trait Store: Send + Sync {
    /// Ready to serve reads and acknowledge writes (`/readyz`).
    fn readiness(&self) -> Result<(), StoreError>;
    /// A cheap check that a write could be acknowledged now (before a synthesis: SQLite also
    /// checks the free disk space); the write itself checks again.
    fn check_writable(&self) -> Result<(), StoreError>;
    /// Inserts unless the id exists (the first writer wins; nothing is replaced). `Created`
    /// appends a [`AuditAction::TableCreated`] event by `actor` in the same transaction.
    fn insert_table(
        &self,
        t: &StoredTable,
        specification_hash: &str,
        report: Option<&Svg>,
        actor: &str,
    ) -> Result<Written, StoreError>;
    fn table(&self, id: &str) -> Result<Option<StoredTable>, StoreError>;
    /// The report of table `id`: `None` when there is no such table, `Some(None)` when it has
    /// no report.
    fn report(&self, id: &str) -> Result<Option<Option<Svg>>, StoreError>;
    /// Up to `limit` summaries with ids after `after`, in id order (keyset paging).
    fn list(&self, after: Option<&str>, limit: u32) -> Result<Vec<Summary>, StoreError>;
    /// Points profile `name` at `table_id`, stamped with the store's clock taken under the
    /// profile's write lock: of two concurrent PUTs, the one committed last has the later
    /// `updated_at` and is the one kept. `None` when the table does not exist; else whether the
    /// profile is new, and the time (RFC 3339, UTC). Appends a [`AuditAction::ProfileSet`] event
    /// by `actor` at that time in the same transaction, also when the profile already pointed at
    /// `table_id` (someone set it); nothing for an unknown table.
    fn put_profile(
        &self,
        name: &str,
        table_id: &str,
        actor: &str,
    ) -> Result<Option<(Written, String)>, StoreError>;
    fn profile(&self, name: &str) -> Result<Option<String>, StoreError>;
    /// Up to `limit` profiles with names after `after`, in name order (bytewise, as SQLite
    /// compares text; keyset paging).
    fn profiles(&self, after: Option<&str>, limit: u32) -> Result<Vec<ProfileEntry>, StoreError>;
    /// Up to `limit` audit events with `seq` after `after`, in `seq` (commit) order.
    fn audit(&self, after: Option<i64>, limit: u32) -> Result<Vec<AuditEvent>, StoreError>;
    /// The [`AuditAction::ProfileSet`] events of profile `name`, paged like [`Store::audit`].
    fn profile_history(
        &self,
        name: &str,
        after: Option<i64>,
        limit: u32,
    ) -> Result<Vec<AuditEvent>, StoreError>;
    /// The distinct key ids that signed the stored tables (a start refuses when one of them has
    /// no key file, instead of generating a key the stored tables do not verify against).
    fn key_ids(&self) -> Result<Vec<String>, StoreError>;
    /// The infeasibility answer (JSON) remembered for a specification hash by this service
    /// version (another version's solver may answer otherwise, so its answers are not used).
    fn infeasible(
        &self,
        specification_hash: &str,
        service_version: &str,
    ) -> Result<Option<String>, StoreError>;
    /// Remembers an infeasibility answer; a second answer for the same key is ignored.
    fn remember_infeasible(
        &self,
        specification_hash: &str,
        service_version: &str,
        answer_json: &str,
    ) -> Result<(), StoreError>;
}

#[derive(Debug, Error)]
pub enum StoreError {
    /// Found at start (bounded `quick_check`) or by a query at run time.
    #[error(
        "database {path} is corrupt ({detail}); restore it from a backup or move it aside to start empty"
    )]
    Corrupt { path: PathBuf, detail: String },
    /// Deleted, or another file put in its place, since the service opened it: a write now
    /// would be lost at the next start, so none is acknowledged.
    #[error("database {path} is gone or was replaced since the service opened it; restart the service")]
    Replaced { path: PathBuf },
    #[error("database {path} is read-only ({detail})")]
    ReadOnly { path: PathBuf, detail: String },
    /// SQLITE_FULL: the transaction was rolled back, nothing of it is stored.
    #[error("the disk holding database {path} is full")]
    Full { path: PathBuf },
    /// Locked by another process past the busy timeout, or an I/O error.
    #[error("database {path} is unavailable ({detail})")]
    Unavailable { path: PathBuf, detail: String },
    #[error("database: {0}")]
    Sqlite(#[from] rusqlite::Error),
    /// PostgreSQL does not answer in time (down, unreachable, restarting, every pooled
    /// connection busy past the wait timeout) or refuses writes now (a read-only standby).
    #[error("PostgreSQL at {target} is unavailable ({detail})")]
    DatabaseUnavailable { target: String, detail: String },
    /// PostgreSQL ran out of disk (SQLSTATE 53100): the transaction was rolled back.
    #[error("the disk of PostgreSQL at {target} is full ({detail})")]
    DatabaseFull { target: String, detail: String },
    /// The schema could not be brought to this version's (at start).
    #[error("PostgreSQL at {target}: migration failed ({detail})")]
    Migration { target: String, detail: String },
    /// Any other PostgreSQL error: a bug or a misconfiguration, not a passing outage.
    #[error("PostgreSQL at {target}: {detail}")]
    Postgres { target: String, detail: String },
}

/// A table as stored: the exact signed JSON bytes and the compact JWS over them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StoredTable {
    pub id: String,
    pub table_json: String,
    pub jws: String,
    pub key_id: String,
    pub created_at: String,
}

/// A stored `report.svg`: zstd (what is written now), or the plain text an older version wrote
/// and that could not be compressed yet (a read-only database is served as it is).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Svg {
    Zstd(Vec<u8>),
    Plain(Vec<u8>),
}

/// zstd level 19 with its 8 MB window: the four rows of a report repeat the same reference
/// curves far apart, which gzip's 32 KB window cannot see (paper case: 422 KB of SVG, gzip -9
/// 86 KB, zstd 19 ~40 KB). Written once (~0.2 s on the blocking pool), read rarely.
const ZSTD_LEVEL: i32 = 19;

/// The level of the start-up migration of old plain reports: fast, so that a big old database
/// does not hold the start for long (still within a few KB of level 19).
pub(crate) const MIGRATION_ZSTD_LEVEL: i32 = 9;

impl Svg {
    pub fn compress(svg: &str) -> Self {
        Self::compress_at(svg, ZSTD_LEVEL)
    }

    pub(crate) fn compress_at(svg: &str, level: i32) -> Self {
        Self::Zstd(zstd::bulk::compress(svg.as_bytes(), level).expect("compressing in memory"))
    }

    /// The SVG text, decompressed if need be.
    pub fn plain(&self) -> std::io::Result<Vec<u8>> {
        match self {
            Self::Plain(bytes) => Ok(bytes.clone()),
            Self::Zstd(bytes) => zstd::stream::decode_all(&bytes[..]),
        }
    }

    /// The SVG zstd-compressed: as stored, or (a plain report an old version wrote) compressed
    /// at the fast migration level.
    pub(crate) fn zstd(&self) -> std::io::Result<Vec<u8>> {
        match self {
            Self::Zstd(bytes) => Ok(bytes.clone()),
            Self::Plain(bytes) => zstd::bulk::compress(bytes, MIGRATION_ZSTD_LEVEL),
        }
    }

    /// The SVG gzip-compressed (level 6), for HTTP clients that accept gzip but not zstd.
    pub(crate) fn gzip(&self) -> std::io::Result<Vec<u8>> {
        let plain = self.plain()?;
        let mut encoder =
            flate2::write::GzEncoder::new(Vec::with_capacity(plain.len() / 4), flate2::Compression::new(6));
        encoder.write_all(&plain)?;
        encoder.finish()
    }
}

/// The JWS as a store keeps it: with its payload detached (RFC 7515, appendix F) when the
/// payload is the table's JSON, which the row holds already (a paper-case table is ~37 KB of
/// JSON, and its JWS repeated it in base64: 86 KiB of database per table, issue 26). Any other
/// JWS is kept whole.
pub(crate) fn detach_jws(jws: &str, table_json: &str) -> String {
    use base64::Engine;
    match jws.split('.').collect::<Vec<_>>()[..] {
        [header, payload, signature]
            if payload == base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(table_json) =>
        {
            format!("{header}..{signature}")
        }
        _ => jws.to_string(),
    }
}

/// The whole JWS of a stored one: a detached payload ([`detach_jws`]) put back from the
/// table's JSON; a whole one (as older versions stored it) as it is.
pub(crate) fn attach_jws(stored: &str, table_json: &str) -> String {
    use base64::Engine;
    match stored.split('.').collect::<Vec<_>>()[..] {
        [header, "", signature] => format!(
            "{header}.{}.{signature}",
            base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(table_json)
        ),
        _ => stored.to_string(),
    }
}

/// A page of table summaries.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Summary {
    pub id: String,
    pub specification_hash: String,
    pub key_id: String,
    pub created_at: String,
}

/// A profile: its name, the table it points at, and when it was last set (RFC 3339, UTC).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ProfileEntry {
    pub name: String,
    pub table_id: String,
    pub updated_at: String,
}

/// What an audit event records.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum AuditAction {
    TableCreated,
    ProfileSet,
}

impl AuditAction {
    /// The stored name (the schema's CHECK allows exactly these).
    pub(crate) fn as_str(self) -> &'static str {
        match self {
            Self::TableCreated => "table.created",
            Self::ProfileSet => "profile.set",
        }
    }

    /// The action of a stored name; `None` for a name this version does not know.
    pub(crate) fn parse(name: &str) -> Option<Self> {
        [Self::TableCreated, Self::ProfileSet].into_iter().find(|a| a.as_str() == name)
    }
}

/// One row of the append-only audit trail.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct AuditEvent {
    /// Position in the trail: increasing in commit order.
    pub seq: i64,
    /// The store's clock at the write (RFC 3339 UTC); for a ProfileSet it equals the profile's
    /// returned `updated_at`.
    pub at: String,
    /// The token name that made the change, or [`UNRECORDED`] for rows backfilled by the
    /// migration.
    pub actor: String,
    pub action: AuditAction,
    pub table_id: String,
    /// ProfileSet only.
    pub profile: Option<String>,
    /// ProfileSet only: the table the profile pointed at before (None when the profile is new).
    pub previous_table_id: Option<String>,
}

/// The actor of the events the migration backfilled for changes made before the trail existed.
pub(crate) const UNRECORDED: &str = "(unrecorded)";

/// The lowest `after` cursor: every `seq` is greater.
pub(crate) fn cursor(after: Option<i64>) -> i64 {
    after.unwrap_or(i64::MIN)
}

/// Whether a write made something new.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Written {
    Created,
    Existed,
}

#[cfg(test)]
mod jws_tests {
    use super::{attach_jws, detach_jws};
    use base64::Engine;

    #[test]
    fn a_jws_of_the_table_is_stored_detached_and_read_whole() {
        let json = r#"{"id":"a"}"#;
        let payload = base64::engine::general_purpose::URL_SAFE_NO_PAD.encode(json);
        let jws = format!("h.{payload}.s");
        assert_eq!(detach_jws(&jws, json), "h..s");
        assert_eq!(attach_jws("h..s", json), jws);
        // Another payload, or an older row's whole JWS, is kept as it is.
        assert_eq!(detach_jws("h.other.s", json), "h.other.s");
        assert_eq!(attach_jws(&jws, json), jws);
    }
}
