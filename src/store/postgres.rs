//! PostgreSQL storage, for several replicas sharing one database (`--database-url`).
//!
//! The [`Store`] trait is synchronous (SQLite's calls block, and the HTTP layer runs every store
//! call on tokio's blocking pool). This store owns a small tokio runtime of its own that drives
//! the pooled connections; a call blocks its (blocking-pool) thread on that runtime. So the same
//! store serves the service, the start-up code and plain test threads, and it never blocks one
//! of the service's async workers.
//!
//! Every wait is bounded, so that a stopped or unreachable PostgreSQL gives 503s within seconds,
//! never a hang: connecting ([`CONNECT_TIMEOUT`]), waiting for a pooled connection
//! ([`WAIT_TIMEOUT`]), each whole operation ([`OPERATION_TIMEOUT`]) and each readiness probe
//! ([`PROBE_TIMEOUT`]). Connections that broke while PostgreSQL was away are dropped by the pool
//! and replaced on the next call, so the service recovers by itself when PostgreSQL returns.
//!
//! Durability is PostgreSQL's: a write returns once its transaction committed (with the server's
//! default `synchronous_commit = on`, flushed to its WAL). Tables are inserted with
//! `ON CONFLICT (id) DO NOTHING`: two replicas creating one content-addressed id store one row,
//! and the one that lost the race reads back the row that was stored.
//!
//! The schema is migrated at start, under an advisory lock so that replicas starting together
//! do not race; a database whose schema is newer than this binary knows is refused.
//!
//! Audit events are inserted in the transaction of their change, right after taking
//! [`AUDIT_LOCK`] (transaction-level, so held to the commit): the identity `seq` is drawn only
//! by the one writer that will commit next, so `seq` order is commit order across every
//! replica, and a reader following the trail by `seq` never skips a late commit.

use super::{
    cursor, AuditAction, AuditEvent, ProfileEntry, Store, StoreError, StoredTable, Summary, Svg, Written,
    UNRECORDED,
};
use deadpool_postgres::{Manager, ManagerConfig, Pool, PoolError, RecyclingMethod, Runtime};
use std::future::Future;
use std::str::FromStr;
use std::time::Duration;
use tokio_postgres::NoTls;

/// Time to open a TCP connection to PostgreSQL and log in.
pub(super) const CONNECT_TIMEOUT: Duration = Duration::from_secs(2);
/// Time to wait for a free pooled connection (or for a new one to be made).
pub(super) const WAIT_TIMEOUT: Duration = Duration::from_secs(3);
/// Time for one whole store operation, connection included; past it the call fails (503) and
/// the connection it held is dropped.
pub(super) const OPERATION_TIMEOUT: Duration = Duration::from_secs(5);
/// Time for a readiness probe (`/readyz`, the check before a synthesis): shorter than a load
/// balancer's probe timeout.
pub(super) const PROBE_TIMEOUT: Duration = Duration::from_secs(3);
/// Connections per replica: the blocking pool runs store calls concurrently.
const POOL_SIZE: usize = 8;

/// Lock key of the schema migration (`pg_advisory_xact_lock`): "pdcgains" in ASCII.
const MIGRATION_LOCK: i64 = 0x7064_6367_6169_6e73;

/// Lock key that orders audit inserts by commit (`pg_advisory_xact_lock`): "pdcaudit" in ASCII.
const AUDIT_LOCK: i64 = 0x7064_6361_7564_6974;

/// The database's clock now, as the service writes timestamps (RFC 3339, UTC, microseconds).
const NOW: &str = r#"to_char(clock_timestamp() AT TIME ZONE 'UTC', 'YYYY-MM-DD"T"HH24:MI:SS.US"Z"')"#;

/// The columns of an [`AuditEvent`], in the order [`PostgresStore::audit_event`] reads them.
const AUDIT_COLUMNS: &str = "seq, at, actor, action, table_id, profile, previous_table_id";

/// The embedded migrations, in order; `schema_migrations` records those applied. Never edit one
/// that has shipped: add the next.
const MIGRATIONS: &[(i32, &str)] = &[
    (
        1,
        r#"
CREATE TABLE gain_tables (
    id TEXT COLLATE "C" PRIMARY KEY,
    specification_hash TEXT NOT NULL,
    table_json TEXT NOT NULL,
    jws TEXT NOT NULL,
    key_id TEXT NOT NULL,
    created_at TEXT NOT NULL,
    -- zstd-compressed SVG
    report_svg BYTEA
);
CREATE INDEX gain_tables_key_id ON gain_tables (key_id);
CREATE TABLE profiles (
    name TEXT PRIMARY KEY,
    table_id TEXT COLLATE "C" NOT NULL REFERENCES gain_tables (id),
    updated_at TEXT NOT NULL
);
CREATE TABLE infeasible_answers (
    specification_hash TEXT NOT NULL,
    service_version TEXT NOT NULL,
    answer_json TEXT NOT NULL,
    PRIMARY KEY (specification_hash, service_version)
);
"#,
    ),
    (
        2,
        // The audit trail, append-only by triggers (row-level for UPDATE and DELETE, statement-
        // level for TRUNCATE), backfilled with what existed before by "(unrecorded)" ($UNRECORDED
        // is replaced with the quoted constant before running).
        r#"
CREATE TABLE audit_events (
    seq BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY,
    at TEXT NOT NULL,
    actor TEXT NOT NULL,
    action TEXT NOT NULL CHECK (action IN ('table.created', 'profile.set')),
    table_id TEXT COLLATE "C" NOT NULL,
    profile TEXT,
    previous_table_id TEXT COLLATE "C"
);
CREATE INDEX audit_events_profile ON audit_events (profile, seq);
CREATE FUNCTION audit_events_append_only() RETURNS trigger LANGUAGE plpgsql AS $$
BEGIN
    RAISE EXCEPTION 'the audit trail is append-only: % refused', TG_OP;
END
$$;
CREATE TRIGGER audit_events_no_change BEFORE UPDATE OR DELETE ON audit_events
    FOR EACH ROW EXECUTE FUNCTION audit_events_append_only();
CREATE TRIGGER audit_events_no_truncate BEFORE TRUNCATE ON audit_events
    FOR EACH STATEMENT EXECUTE FUNCTION audit_events_append_only();
INSERT INTO audit_events (at, actor, action, table_id)
    SELECT created_at, $UNRECORDED, 'table.created', id FROM gain_tables ORDER BY created_at, id;
INSERT INTO audit_events (at, actor, action, table_id, profile)
    SELECT updated_at, $UNRECORDED, 'profile.set', table_id, name FROM profiles ORDER BY updated_at, name;
"#,
    ),
];

pub struct PostgresStore {
    pool: Pool,
    /// host:port/database, for logs and errors (never the password).
    target: String,
    /// Drives the connections; `None` only while dropping.
    runtime: Option<tokio::runtime::Runtime>,
}

impl Drop for PostgresStore {
    fn drop(&mut self) {
        // Allowed in async contexts too, unlike dropping a runtime.
        if let Some(runtime) = self.runtime.take() {
            runtime.shutdown_background();
        }
    }
}

/// An error and its causes (tokio-postgres says "error connecting to server"; the cause says why).
fn with_causes(e: &dyn std::error::Error) -> String {
    let mut text = e.to_string();
    let mut cause = e.source();
    while let Some(c) = cause {
        text.push_str(&format!(": {c}"));
        cause = c.source();
    }
    text
}

/// `host:port/dbname` of a configuration.
fn describe(config: &tokio_postgres::Config) -> String {
    use tokio_postgres::config::Host;
    let host = match config.get_hosts().first() {
        Some(Host::Tcp(h)) => h.clone(),
        Some(Host::Unix(p)) => p.display().to_string(),
        None => "localhost".into(),
    };
    let port = config.get_ports().first().copied().unwrap_or(5432);
    format!("{host}:{port}/{}", config.get_dbname().unwrap_or("(default database)"))
}

impl PostgresStore {
    /// Connects (bounded), migrates the schema, and checks that the database answers. Fails
    /// when PostgreSQL cannot be reached: a replica without its database does not start.
    pub fn connect(url: &str) -> Result<Self, StoreError> {
        let mut config = tokio_postgres::Config::from_str(url).map_err(|e| StoreError::Postgres {
            target: "(unparsed URL)".into(),
            detail: format!("bad database URL: {e}"),
        })?;
        if config.get_connect_timeout().is_none() {
            config.connect_timeout(CONNECT_TIMEOUT);
        }
        config.keepalives(true).keepalives_idle(Duration::from_secs(30));
        if config.get_application_name().is_none() {
            config.application_name("pdc-gains");
        }
        let target = describe(&config);
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("pdc-gains-postgres")
            .enable_all()
            .build()
            .map_err(|e| StoreError::Postgres { target: target.clone(), detail: format!("runtime: {e}") })?;
        let manager =
            Manager::from_config(config, NoTls, ManagerConfig { recycling_method: RecyclingMethod::Fast });
        let pool = Pool::builder(manager)
            .max_size(POOL_SIZE)
            .runtime(Runtime::Tokio1)
            .wait_timeout(Some(WAIT_TIMEOUT))
            .create_timeout(Some(CONNECT_TIMEOUT + Duration::from_secs(1)))
            .recycle_timeout(Some(Duration::from_secs(2)))
            .build()
            .map_err(|e| StoreError::Postgres { target: target.clone(), detail: e.to_string() })?;
        let store = Self { pool, target, runtime: Some(runtime) };
        store.migrate()?;
        tracing::info!(database = %store.target, "PostgreSQL store ready");
        Ok(store)
    }

    /// Runs `op` on the store's runtime within [`OPERATION_TIMEOUT`], blocking this thread.
    /// Not to be called from an async task (the HTTP layer calls it on the blocking pool).
    fn run<'a, T>(&'a self, op: impl Future<Output = Result<T, StoreError>> + 'a) -> Result<T, StoreError> {
        self.run_within(OPERATION_TIMEOUT, op)
    }

    fn run_within<'a, T>(
        &'a self,
        limit: Duration,
        op: impl Future<Output = Result<T, StoreError>> + 'a,
    ) -> Result<T, StoreError> {
        let runtime = self.runtime.as_ref().expect("present until drop");
        runtime.block_on(async {
            match tokio::time::timeout(limit, op).await {
                Ok(result) => result,
                Err(_) => Err(self.unavailable(format!("no answer within {limit:?}"))),
            }
        })
    }

    fn unavailable(&self, detail: String) -> StoreError {
        StoreError::DatabaseUnavailable { target: self.target.clone(), detail }
    }

    async fn client(&self) -> Result<deadpool_postgres::Object, StoreError> {
        self.pool.get().await.map_err(|e| match e {
            PoolError::Backend(e) => self.classify(e),
            other => self.unavailable(other.to_string()),
        })
    }

    /// What an error means for the service: an outage (503), a full disk (507), or a bug (500).
    fn classify(&self, e: tokio_postgres::Error) -> StoreError {
        let target = self.target.clone();
        let Some(db) = e.as_db_error() else {
            // Not an answer of the server: the connection broke, or could not be made.
            return StoreError::DatabaseUnavailable { target, detail: with_causes(&e) };
        };
        let code = db.code().code();
        let detail = format!("{code}: {}", db.message());
        match code {
            "53100" => StoreError::DatabaseFull { target, detail },
            // Connection exceptions, insufficient resources, operator intervention (shutdown,
            // cannot connect now), serialization failures and deadlocks, a read-only server.
            _ if ["08", "53", "57", "40"].contains(&&code[..2]) || code == "25006" => {
                StoreError::DatabaseUnavailable { target, detail }
            }
            _ => StoreError::Postgres { target, detail },
        }
    }

    fn migrate(&self) -> Result<(), StoreError> {
        let failed = |detail: String| StoreError::Migration { target: self.target.clone(), detail };
        self.run(async {
            let mut client = self.client().await?;
            let tx = client.transaction().await.map_err(|e| self.classify(e))?;
            let step = |e: tokio_postgres::Error| failed(with_causes(&e));
            tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK]).await.map_err(step)?;
            tx.batch_execute(
                "CREATE TABLE IF NOT EXISTS schema_migrations (
                     version INTEGER PRIMARY KEY,
                     applied_at TIMESTAMPTZ NOT NULL DEFAULT now())",
            )
            .await
            .map_err(step)?;
            let current: i32 = tx
                .query_one("SELECT coalesce(max(version), 0) FROM schema_migrations", &[])
                .await
                .map_err(step)?
                .get(0);
            let latest = MIGRATIONS.last().map_or(0, |(v, _)| *v);
            if current > latest {
                return Err(failed(format!(
                    "the database's schema is at version {current}, newer than this binary's {latest}: \
                     run the newer version"
                )));
            }
            for (version, sql) in MIGRATIONS.iter().filter(|(v, _)| *v > current) {
                tx.batch_execute(&sql.replace("$UNRECORDED", &format!("'{UNRECORDED}'")))
                    .await
                    .map_err(|e| failed(format!("version {version}: {}", with_causes(&e))))?;
                tx.execute("INSERT INTO schema_migrations (version) VALUES ($1)", &[version])
                    .await
                    .map_err(step)?;
                tracing::info!(database = %self.target, version, "PostgreSQL schema migrated");
            }
            tx.commit().await.map_err(|e| self.classify(e))
        })
    }

    /// Appends one audit event in `tx`, under [`AUDIT_LOCK`] (held to the commit, so `seq` is
    /// drawn in commit order). `at` `None` is the database's clock now.
    async fn append(
        &self,
        tx: &deadpool_postgres::Transaction<'_>,
        at: Option<&str>,
        actor: &str,
        event: (AuditAction, &str, Option<&str>, Option<&str>),
    ) -> Result<(), StoreError> {
        let (action, table_id, profile, previous) = event;
        let classify = |e: tokio_postgres::Error| self.classify(e);
        tx.execute("SELECT pg_advisory_xact_lock($1)", &[&AUDIT_LOCK]).await.map_err(classify)?;
        let sql = format!(
            "INSERT INTO audit_events (at, actor, action, table_id, profile, previous_table_id)
             VALUES (coalesce($1::text, {NOW}), $2, $3, $4, $5, $6)"
        );
        tx.execute(&sql, &[&at, &actor, &action.as_str(), &table_id, &profile, &previous])
            .await
            .map_err(classify)?;
        Ok(())
    }

    /// Audit events by `sql` (selecting [`AUDIT_COLUMNS`]) with `args`.
    fn audit_query(
        &self,
        sql: &str,
        args: &[&(dyn tokio_postgres::types::ToSql + Sync)],
    ) -> Result<Vec<AuditEvent>, StoreError> {
        self.run(async {
            let client = self.client().await?;
            let rows = client.query(sql, args).await.map_err(|e| self.classify(e))?;
            rows.iter().map(|r| self.audit_event(r)).collect()
        })
    }

    /// An [`AuditEvent`] from a row of [`AUDIT_COLUMNS`].
    fn audit_event(&self, r: &tokio_postgres::Row) -> Result<AuditEvent, StoreError> {
        let name: String = r.get(3);
        let action = AuditAction::parse(&name).ok_or_else(|| StoreError::Postgres {
            target: self.target.clone(),
            detail: format!("unknown audit action {name:?}"),
        })?;
        Ok(AuditEvent {
            seq: r.get(0),
            at: r.get(1),
            actor: r.get(2),
            action,
            table_id: r.get(4),
            profile: r.get(5),
            previous_table_id: r.get(6),
        })
    }

    /// The database answers, and takes writes (not a read-only standby).
    fn check_writes(&self) -> Result<(), StoreError> {
        self.run_within(PROBE_TIMEOUT, async {
            let client = self.client().await?;
            let row = client
                .query_one("SELECT current_setting('transaction_read_only')", &[])
                .await
                .map_err(|e| self.classify(e))?;
            match row.get::<_, String>(0).as_str() {
                "off" => Ok(()),
                _ => Err(self.unavailable("the server is read-only (a standby?)".into())),
            }
        })
    }
}

impl Store for PostgresStore {
    fn readiness(&self) -> Result<(), StoreError> {
        self.check_writes()
    }

    /// No free-space check, unlike SQLite: the database's disk is on another machine, not
    /// visible here. A full disk there fails the write (SQLSTATE 53100, 507) after the synthesis.
    fn check_writable(&self) -> Result<(), StoreError> {
        self.check_writes()
    }

    /// The row and its TableCreated event commit together; an existing id appends nothing.
    fn insert_table(
        &self,
        t: &StoredTable,
        hash: &str,
        report: Option<&Svg>,
        actor: &str,
    ) -> Result<Written, StoreError> {
        // Only zstd is written (a plain report, as an old SQLite file may hold, is compressed).
        let report: Option<Vec<u8>> = report.map(|svg| match svg {
            Svg::Zstd(bytes) => bytes.clone(),
            Svg::Plain(text) => match Svg::compress(&String::from_utf8_lossy(text)) {
                Svg::Zstd(bytes) => bytes,
                Svg::Plain(_) => unreachable!("compress gives zstd"),
            },
        });
        let jws = super::detach_jws(&t.jws, &t.table_json);
        self.run(async {
            let mut client = self.client().await?;
            let classify = |e: tokio_postgres::Error| self.classify(e);
            let tx = client.transaction().await.map_err(classify)?;
            let n = tx
                .execute(
                    "INSERT INTO gain_tables (id, specification_hash, table_json, jws, key_id, created_at, report_svg)
                     VALUES ($1, $2, $3, $4, $5, $6, $7) ON CONFLICT (id) DO NOTHING",
                    &[&t.id, &hash, &t.table_json, &jws, &t.key_id, &t.created_at, &report],
                )
                .await
                .map_err(classify)?;
            if n == 0 {
                return Ok(Written::Existed);
            }
            self.append(&tx, None, actor, (AuditAction::TableCreated, &t.id, None, None)).await?;
            tx.commit().await.map_err(classify)?;
            Ok(Written::Created)
        })
    }

    fn table(&self, id: &str) -> Result<Option<StoredTable>, StoreError> {
        self.run(async {
            let client = self.client().await?;
            let row = client
                .query_opt(
                    "SELECT id, table_json, jws, key_id, created_at FROM gain_tables WHERE id = $1",
                    &[&id],
                )
                .await
                .map_err(|e| self.classify(e))?;
            Ok(row.map(|r| {
                let (table_json, jws): (String, String) = (r.get(1), r.get(2));
                StoredTable {
                    id: r.get(0),
                    jws: super::attach_jws(&jws, &table_json),
                    table_json,
                    key_id: r.get(3),
                    created_at: r.get(4),
                }
            }))
        })
    }

    fn report(&self, id: &str) -> Result<Option<Option<Svg>>, StoreError> {
        self.run(async {
            let client = self.client().await?;
            let row = client
                .query_opt("SELECT report_svg FROM gain_tables WHERE id = $1", &[&id])
                .await
                .map_err(|e| self.classify(e))?;
            Ok(row.map(|r| r.get::<_, Option<Vec<u8>>>(0).map(Svg::Zstd)))
        })
    }

    fn list(&self, after: Option<&str>, limit: u32) -> Result<Vec<Summary>, StoreError> {
        // PostgreSQL text cannot hold NUL. Ids are hex, so "ids after `a\0...`" are exactly the
        // ids after `a`.
        let after = after.unwrap_or("");
        let after = after.split('\0').next().unwrap_or("");
        self.run(async {
            let client = self.client().await?;
            let rows = client
                .query(
                    "SELECT id, specification_hash, key_id, created_at FROM gain_tables
                     WHERE id > $1 ORDER BY id LIMIT $2",
                    &[&after, &i64::from(limit)],
                )
                .await
                .map_err(|e| self.classify(e))?;
            Ok(rows
                .into_iter()
                .map(|r| Summary {
                    id: r.get(0),
                    specification_hash: r.get(1),
                    key_id: r.get(2),
                    created_at: r.get(3),
                })
                .collect())
        })
    }

    /// Writers of one profile name are serialized by an advisory lock held to the commit, and
    /// the time is the database's clock read under it: one clock for every replica, and the
    /// update committed last carries the latest `updated_at`. The ProfileSet event commits with it.
    fn put_profile(
        &self,
        name: &str,
        table_id: &str,
        actor: &str,
    ) -> Result<Option<(Written, String)>, StoreError> {
        self.run(async {
            let mut client = self.client().await?;
            let classify = |e: tokio_postgres::Error| self.classify(e);
            let tx = client.transaction().await.map_err(classify)?;
            tx.execute("SELECT pg_advisory_xact_lock(hashtextextended($1, 0))", &[&name])
                .await
                .map_err(classify)?;
            if tx.query_opt("SELECT 1 FROM gain_tables WHERE id = $1", &[&table_id]).await.map_err(classify)?.is_none()
            {
                return Ok(None);
            }
            let previous: Option<String> = tx
                .query_opt("SELECT table_id FROM profiles WHERE name = $1", &[&name])
                .await
                .map_err(classify)?
                .map(|r| r.get(0));
            let updated_at: String =
                tx.query_one(&format!("SELECT {NOW}"), &[]).await.map_err(classify)?.get(0);
            tx.execute(
                "INSERT INTO profiles (name, table_id, updated_at) VALUES ($1, $2, $3)
                 ON CONFLICT (name) DO UPDATE SET table_id = excluded.table_id, updated_at = excluded.updated_at",
                &[&name, &table_id, &updated_at],
            )
            .await
            .map_err(classify)?;
            let event = (AuditAction::ProfileSet, table_id, Some(name), previous.as_deref());
            self.append(&tx, Some(&updated_at), actor, event).await?;
            tx.commit().await.map_err(classify)?;
            Ok(Some((if previous.is_some() { Written::Existed } else { Written::Created }, updated_at)))
        })
    }

    fn profile(&self, name: &str) -> Result<Option<String>, StoreError> {
        self.run(async {
            let client = self.client().await?;
            let row = client
                .query_opt("SELECT table_id FROM profiles WHERE name = $1", &[&name])
                .await
                .map_err(|e| self.classify(e))?;
            Ok(row.map(|r| r.get(0)))
        })
    }

    /// Ordered bytewise (`COLLATE \"C\"`), as SQLite orders them, whatever the database's locale.
    fn profiles(&self, after: Option<&str>, limit: u32) -> Result<Vec<ProfileEntry>, StoreError> {
        // PostgreSQL text cannot hold NUL, and names never do: the names after `a\0...` are
        // exactly the names after `a`.
        let after = after.unwrap_or("");
        let after = after.split('\0').next().unwrap_or("");
        self.run(async {
            let client = self.client().await?;
            let rows = client
                .query(
                    "SELECT name, table_id, updated_at FROM profiles
                     WHERE name COLLATE \"C\" > $1 ORDER BY name COLLATE \"C\" LIMIT $2",
                    &[&after, &i64::from(limit)],
                )
                .await
                .map_err(|e| self.classify(e))?;
            Ok(rows
                .into_iter()
                .map(|r| ProfileEntry { name: r.get(0), table_id: r.get(1), updated_at: r.get(2) })
                .collect())
        })
    }

    fn audit(&self, after: Option<i64>, limit: u32) -> Result<Vec<AuditEvent>, StoreError> {
        let sql = format!("SELECT {AUDIT_COLUMNS} FROM audit_events WHERE seq > $1 ORDER BY seq LIMIT $2");
        self.audit_query(&sql, &[&cursor(after), &i64::from(limit)])
    }

    fn profile_history(
        &self,
        name: &str,
        after: Option<i64>,
        limit: u32,
    ) -> Result<Vec<AuditEvent>, StoreError> {
        let sql = format!(
            "SELECT {AUDIT_COLUMNS} FROM audit_events
             WHERE profile = $1 AND action = 'profile.set' AND seq > $2 ORDER BY seq LIMIT $3"
        );
        self.audit_query(&sql, &[&name, &cursor(after), &i64::from(limit)])
    }

    fn key_ids(&self) -> Result<Vec<String>, StoreError> {
        self.run(async {
            let client = self.client().await?;
            let rows = client
                .query("SELECT DISTINCT key_id FROM gain_tables ORDER BY key_id", &[])
                .await
                .map_err(|e| self.classify(e))?;
            Ok(rows.into_iter().map(|r| r.get(0)).collect())
        })
    }

    fn infeasible(&self, hash: &str, version: &str) -> Result<Option<String>, StoreError> {
        self.run(async {
            let client = self.client().await?;
            let row = client
                .query_opt(
                    "SELECT answer_json FROM infeasible_answers WHERE specification_hash = $1 AND service_version = $2",
                    &[&hash, &version],
                )
                .await
                .map_err(|e| self.classify(e))?;
            Ok(row.map(|r| r.get(0)))
        })
    }

    fn remember_infeasible(&self, hash: &str, version: &str, answer_json: &str) -> Result<(), StoreError> {
        self.run(async {
            let client = self.client().await?;
            client
                .execute(
                    "INSERT INTO infeasible_answers (specification_hash, service_version, answer_json)
                     VALUES ($1, $2, $3) ON CONFLICT DO NOTHING",
                    &[&hash, &version, &answer_json],
                )
                .await
                .map_err(|e| self.classify(e))?;
            Ok(())
        })
    }
}
