//! Embedded SQLite storage of signed tables and profiles.
//!
//! WAL mode with `synchronous=FULL`: once an INSERT returns, the table survives a `kill -9` or a
//! power cut. Tables are immutable: rows are only ever inserted. Every call blocks; the HTTP layer
//! runs them on the blocking pool.

use rusqlite::{params, Connection, OptionalExtension};
use std::path::Path;
use std::sync::Mutex;
use thiserror::Error;

#[derive(Debug, Error)]
pub enum StoreError {
    #[error("database: {0}")]
    Sqlite(#[from] rusqlite::Error),
}

/// A table as stored: the exact signed JSON bytes and the compact JWS over them.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct StoredTable {
    pub id: String,
    pub table_json: String,
    pub jws: String,
    pub key_id: String,
    pub created_at: String,
    pub report_svg: Option<String>,
}

/// A page of table summaries.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Summary {
    pub id: String,
    pub specification_hash: String,
    pub key_id: String,
    pub created_at: String,
}

/// Whether a write made something new.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Written {
    Created,
    Existed,
}

pub struct Store {
    conn: Mutex<Connection>,
}

const SCHEMA: &str = "
CREATE TABLE IF NOT EXISTS gain_tables (
    id TEXT PRIMARY KEY,
    specification_hash TEXT NOT NULL,
    table_json TEXT NOT NULL,
    jws TEXT NOT NULL,
    key_id TEXT NOT NULL,
    created_at TEXT NOT NULL,
    report_svg TEXT
);
CREATE TABLE IF NOT EXISTS profiles (
    name TEXT PRIMARY KEY,
    table_id TEXT NOT NULL REFERENCES gain_tables(id),
    updated_at TEXT NOT NULL
);
";

impl Store {
    pub fn open(path: &Path) -> Result<Self, StoreError> {
        let conn = Connection::open(path)?;
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "FULL")?;
        conn.pragma_update(None, "foreign_keys", "ON")?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        conn.execute_batch(SCHEMA)?;
        Ok(Self { conn: Mutex::new(conn) })
    }

    fn conn(&self) -> std::sync::MutexGuard<'_, Connection> {
        // A panic while holding the lock cannot leave SQLite inconsistent (it has its own journal).
        self.conn.lock().unwrap_or_else(|e| e.into_inner())
    }

    pub fn ping(&self) -> Result<(), StoreError> {
        self.conn().query_row("SELECT 1", [], |_| Ok(()))?;
        Ok(())
    }

    /// Inserts unless the id exists (tables are immutable; the first writer wins).
    pub fn insert_table(&self, t: &StoredTable, specification_hash: &str) -> Result<Written, StoreError> {
        let n = self.conn().execute(
            "INSERT OR IGNORE INTO gain_tables (id, specification_hash, table_json, jws, key_id, created_at, report_svg)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
            params![t.id, specification_hash, t.table_json, t.jws, t.key_id, t.created_at, t.report_svg],
        )?;
        Ok(if n == 1 { Written::Created } else { Written::Existed })
    }

    pub fn table(&self, id: &str) -> Result<Option<StoredTable>, StoreError> {
        let row = self
            .conn()
            .query_row(
                "SELECT id, table_json, jws, key_id, created_at, report_svg FROM gain_tables WHERE id = ?1",
                [id],
                |r| {
                    Ok(StoredTable {
                        id: r.get(0)?,
                        table_json: r.get(1)?,
                        jws: r.get(2)?,
                        key_id: r.get(3)?,
                        created_at: r.get(4)?,
                        report_svg: r.get(5)?,
                    })
                },
            )
            .optional()?;
        Ok(row)
    }

    /// Up to `limit` summaries with ids after `after`, in id order (keyset paging).
    pub fn list(&self, after: Option<&str>, limit: u32) -> Result<Vec<Summary>, StoreError> {
        let conn = self.conn();
        let mut stmt = conn.prepare_cached(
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
        Ok(rows.collect::<Result<_, _>>()?)
    }

    /// Points profile `name` at `table_id` (which must exist).
    pub fn put_profile(&self, name: &str, table_id: &str, now: &str) -> Result<Written, StoreError> {
        let mut conn = self.conn();
        let tx = conn.transaction()?;
        let existed: bool =
            tx.query_row("SELECT 1 FROM profiles WHERE name = ?1", [name], |_| Ok(())).optional()?.is_some();
        tx.execute(
            "INSERT INTO profiles (name, table_id, updated_at) VALUES (?1, ?2, ?3)
             ON CONFLICT(name) DO UPDATE SET table_id = excluded.table_id, updated_at = excluded.updated_at",
            params![name, table_id, now],
        )?;
        tx.commit()?;
        Ok(if existed { Written::Existed } else { Written::Created })
    }

    pub fn profile(&self, name: &str) -> Result<Option<String>, StoreError> {
        let id = self
            .conn()
            .query_row("SELECT table_id FROM profiles WHERE name = ?1", [name], |r| r.get(0))
            .optional()?;
        Ok(id)
    }
}

impl Store {
    /// The distinct key ids that signed the stored tables: a start refuses when one of them has
    /// no key file, instead of generating a key the stored tables do not verify against.
    pub fn key_ids(&self) -> Result<Vec<String>, StoreError> {
        let conn = self.conn();
        let mut stmt = conn.prepare("SELECT DISTINCT key_id FROM gain_tables ORDER BY key_id")?;
        let kids = stmt.query_map([], |r| r.get(0))?.collect::<Result<_, _>>()?;
        Ok(kids)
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
            report_svg: None,
        }
    }

    #[test]
    fn tables_are_immutable_and_paged() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).unwrap();
        assert_eq!(store.insert_table(&table("b"), "h").unwrap(), Written::Created);
        let mut other = table("b");
        other.table_json = "{\"x\":1}".into();
        assert_eq!(store.insert_table(&other, "h").unwrap(), Written::Existed);
        assert_eq!(store.table("b").unwrap().unwrap().table_json, "{}");
        store.insert_table(&table("a"), "h").unwrap();
        store.insert_table(&table("c"), "h").unwrap();
        let ids = |v: Vec<Summary>| v.into_iter().map(|s| s.id).collect::<Vec<_>>();
        assert_eq!(ids(store.list(None, 2).unwrap()), ["a", "b"]);
        assert_eq!(ids(store.list(Some("b"), 2).unwrap()), ["c"]);
    }

    #[test]
    fn profiles_follow_and_need_a_table() {
        let dir = tempfile::tempdir().unwrap();
        let store = Store::open(&dir.path().join("db.sqlite")).unwrap();
        store.insert_table(&table("a"), "h").unwrap();
        assert_eq!(store.put_profile("p", "a", "now").unwrap(), Written::Created);
        assert_eq!(store.put_profile("p", "a", "now").unwrap(), Written::Existed);
        assert_eq!(store.profile("p").unwrap().as_deref(), Some("a"));
        assert!(store.put_profile("q", "missing", "now").is_err());
    }
}
