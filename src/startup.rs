//! Opens the data directory (database, keys, token), binds, and serves until SIGTERM or ctrl-c.

use crate::configuration::ServeArgs;
use crate::http::{app, connections, ApiContext, SolverPool};
use crate::signing::{Insecure, KeyError, Keyring, Origin, Permissions};
use crate::store::{PostgresStore, SqliteStore, Store, StoreError};
use crate::tls::{Certificate, TlsError, TlsFiles};
use crate::tokens::{TokenError, TokenFile};
use std::io::ErrorKind;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};
use thiserror::Error;
use tokio::signal::unix::{signal, Signal, SignalKind};

#[derive(Debug, Error)]
pub(crate) enum StartupError {
    #[error("data directory {path}: {source}")]
    DataDir { path: PathBuf, source: std::io::Error },
    /// Another process held the start lock longer than a start takes.
    #[error(
        "data directory {dir} is in use by another process: it has held the lock {lock} for {secs} s \
         (another pdc-gains starting on the same directory; give each service its own --data-dir)"
    )]
    DataDirInUse { dir: PathBuf, lock: PathBuf, secs: u64 },
    #[error(transparent)]
    Token(#[from] TokenError),
    #[error(transparent)]
    Tls(#[from] TlsError),
    /// The write tokens would cross the network in clear.
    #[error(
        "{addr} is not a loopback address: serve it with --tls-cert and --tls-key, or pass \
         --allow-plain-http when a proxy in front terminates TLS"
    )]
    PlainHttp { addr: std::net::SocketAddr },
    #[error(transparent)]
    Insecure(#[from] Insecure),
    #[error(transparent)]
    Keys(#[from] KeyError),
    #[error(transparent)]
    Store(#[from] StoreError),
    /// With PostgreSQL, replicas share one key directory: generating a key per replica would
    /// sign with keys the others (and the published JWKS) do not have.
    #[error(
        "{dir} holds no signing key (key-NNNN.pem). With --database-url the replicas share one key \
         directory and none is generated: create it once with `pdc-gains keys rotate --data-dir DIR` \
         and give every replica DIR/keys (read-only)"
    )]
    NoSharedKey { dir: PathBuf },
    #[error("start-up task failed: {0}")]
    Task(String),
    #[error("cannot listen on {addr}: {source}")]
    Bind { addr: std::net::SocketAddr, source: std::io::Error },
    #[error("server: {0}")]
    Serve(std::io::Error),
}

/// The token file from `--api-token-file`, or the one generated into the data dir at first
/// start (one bare token, named `default`).
///
/// A generated token found missing while the store holds tables is generated again, loudly: the
/// token is no trust anchor (robots verify tables against the JWKS, not the token), so refusing
/// to start would only stop robots from fetching their tables, while writers merely need the
/// new token. A token file that group or others may read is refused like a key file. The log
/// says "generated" for a token made now, "loaded" for one read from an existing file.
fn token_file(args: &ServeArgs, holds_tables: bool, policy: Permissions) -> Result<TokenFile, StartupError> {
    let (path, ours) = match &args.api_token_file {
        Some(p) => (p.clone(), false),
        None => (args.data_dir.join("api-token"), true),
    };
    let origin = if ours && !path.exists() {
        let token_err = |reason: String| TokenError::Read { path: path.clone(), reason };
        let mut raw = [0u8; 32];
        getrandom::fill(&mut raw).map_err(|e| token_err(e.to_string()))?;
        crate::signing::write_private(&path, hex::encode(raw).as_bytes())
            .map_err(|e| token_err(e.to_string()))?;
        Origin::Generated
    } else {
        Origin::Loaded
    };
    let file = TokenFile::open(&path, policy)?;
    let names = file.tokens().names().map(str::to_string).collect::<Vec<_>>();
    match origin {
        Origin::Generated if holds_tables => tracing::warn!(
            path = %path.display(),
            "the API token was missing although the store holds tables: generated a new one; \
             writers using the old token get 401 until they are given the new one"
        ),
        Origin::Generated => tracing::info!(path = %path.display(), ?names, "API token generated for writes"),
        Origin::Loaded => tracing::info!(path = %path.display(), ?names, "API tokens loaded"),
    }
    Ok(file)
}

/// Whether `dir` holds a `key-NNNN.pem` file (what [`Keyring`] loads).
fn holds_a_key(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|entries| {
        entries.flatten().any(|e| {
            let name = e.file_name();
            let name = name.to_string_lossy();
            name.strip_prefix("key-")
                .and_then(|n| n.strip_suffix(".pem"))
                .is_some_and(|n| n.parse::<u32>().is_ok())
        })
    })
}

fn create_data_dir(dir: &Path) -> Result<(), StartupError> {
    std::fs::create_dir_all(dir).map_err(|source| StartupError::DataDir { path: dir.to_path_buf(), source })
}

/// The lock file that serializes the starts on one data directory.
pub(crate) const START_LOCK: &str = ".start.lock";

/// How long a start waits for another one on the same data directory to finish its start.
const START_LOCK_PATIENCE: Duration = Duration::from_secs(120);

/// Takes the data directory's start lock (an exclusive `flock` on [`START_LOCK`] through
/// `File::try_lock`, released when the file is dropped or the process dies), waiting for another
/// start (or `keys rotate`) that holds it.
///
/// Two first starts at once would otherwise both generate a key and a token and create the
/// database: each write of one removes the other's half-written file, and the loser exits with
/// "No such file or directory". Under the lock the second start finds what the first created and
/// starts with the same key. None on a data directory this process may not write (a read-only
/// mount): nothing can be created there either, so there is nothing to serialize.
pub(crate) fn lock_data_dir(dir: &Path) -> Result<Option<std::fs::File>, StartupError> {
    use std::fs::TryLockError;
    use std::os::unix::fs::OpenOptionsExt;
    let lock = dir.join(START_LOCK);
    let file =
        match std::fs::OpenOptions::new().write(true).create(true).truncate(false).mode(0o600).open(&lock) {
            Ok(file) => file,
            Err(e) if matches!(e.kind(), ErrorKind::ReadOnlyFilesystem | ErrorKind::PermissionDenied) => {
                return Ok(None)
            }
            Err(source) => return Err(StartupError::DataDir { path: lock, source }),
        };
    let began = Instant::now();
    let mut announced = false;
    loop {
        match file.try_lock() {
            Ok(()) => return Ok(Some(file)),
            Err(TryLockError::WouldBlock) => {}
            Err(TryLockError::Error(source)) => return Err(StartupError::DataDir { path: lock, source }),
        }
        if began.elapsed() > START_LOCK_PATIENCE {
            let secs = START_LOCK_PATIENCE.as_secs();
            return Err(StartupError::DataDirInUse { dir: dir.to_path_buf(), lock, secs });
        }
        if !announced {
            tracing::info!(lock = %lock.display(), "another process is starting on this data directory: waiting for it");
            announced = true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Builds the shared state from the configuration.
///
/// The store opens first: the kids of its tables decide whether a key may be generated (only
/// when there is no table) and which key files must be there.
pub(crate) fn context(args: &ServeArgs) -> Result<ApiContext, StartupError> {
    create_data_dir(&args.data_dir)?;
    // Held until the database, the key and the token exist and are loaded.
    let _start_lock = lock_data_dir(&args.data_dir)?;
    let policy = Permissions::allowing_insecure(args.allow_insecure_permissions);
    let store: Arc<dyn Store> = match &args.database_url {
        Some(url) => {
            let keys = args.data_dir.join("keys");
            if !holds_a_key(&keys) {
                return Err(StartupError::NoSharedKey { dir: keys });
            }
            if args.api_token_file.is_none() {
                tracing::warn!(
                    "--database-url without --api-token-file: this replica uses the token of its own \
                     data dir; give every replica the same --api-token-file"
                );
            }
            let sqlite = args.data_dir.join("gain-tables.sqlite");
            if sqlite.exists() {
                tracing::warn!(
                    path = %sqlite.display(),
                    "--database-url is given: the SQLite database in the data dir is left as it is and \
                     not served (its tables are not in PostgreSQL unless copied there)"
                );
            }
            Arc::new(PostgresStore::connect(&url.0)?)
        }
        None => Arc::new(SqliteStore::open(&args.data_dir.join("gain-tables.sqlite"))?),
    };
    let table_kids = store.key_ids()?;
    let (keys, origin) = Keyring::open_for_tables(&args.data_dir, &table_kids, policy)?;
    tracing::info!(kid = %keys.signing_key().kid, "signing key {}", origin.as_str());
    let tokens = token_file(args, !table_kids.is_empty(), policy)?;
    let solvers = SolverPool::new(args.workers(), args.synthesis_queue, args.solver_priority);
    Ok(ApiContext::new(store, keys, tokens, args.require_token_for_reads, solvers))
}

/// The signals the service answers, each registered when this is made: before the service
/// says it listens, so that a signal sent the moment `listening on` is logged finds its handler
/// (a SIGTERM would otherwise take its default action and kill the process, or be lost, and a
/// SIGHUP be lost). `None` where one cannot be registered.
struct Signals {
    terminate: Option<Signal>,
    interrupt: Option<Signal>,
    hangup: Option<Signal>,
}

impl Signals {
    fn register() -> Self {
        let on = |kind| signal(kind).ok();
        Self {
            terminate: on(SignalKind::terminate()),
            interrupt: on(SignalKind::interrupt()),
            hangup: on(SignalKind::hangup()),
        }
    }
}

/// Resolves at the first SIGTERM or SIGINT.
async fn shutdown_signal(terminate: Option<Signal>, interrupt: Option<Signal>) {
    async fn first(s: Option<Signal>) {
        match s {
            Some(mut s) => {
                s.recv().await;
            }
            None => std::future::pending().await,
        }
    }
    tokio::select! { _ = first(terminate) => {}, _ = first(interrupt) => {} }
    tracing::info!("shutting down");
}

/// Serves until a shutdown signal, then lets in-flight requests finish within the shutdown
/// timeout (see [`crate::http::connections`]).
pub(crate) async fn serve(args: ServeArgs) -> Result<(), StartupError> {
    // Before anything opens a file: the limit decides the connection cap.
    let fd_limit = connections::raise_fd_limit();
    let certificate = certificate(&args)?;
    // On the blocking pool: the stores block (the PostgreSQL one on a runtime of its own).
    let ctx = {
        let args = args.clone();
        tokio::task::spawn_blocking(move || context(&args))
            .await
            .map_err(|e| StartupError::Task(e.to_string()))??
    };
    let Signals { terminate, interrupt, hangup } = Signals::register();
    let metrics = Arc::clone(ctx.metrics());
    tokio::spawn(crate::telemetry::log_client_errors_periodically(Arc::clone(&metrics)));
    tokio::spawn(reload_on_hangup(hangup, Arc::clone(ctx.token_file()), certificate.clone()));
    let app = app(ctx);
    let tls = match &certificate {
        Some(c) => Some(tokio_rustls::TlsAcceptor::from(c.server_config()?)),
        None => None,
    };
    let listener = tokio::net::TcpListener::bind(args.listen)
        .await
        .map_err(|source| StartupError::Bind { addr: args.listen, source })?;
    let addr = listener.local_addr().map_err(StartupError::Serve)?;
    let limits = connection_limits(&args, fd_limit);
    tracing::info!("listening on {addr} ({})", if tls.is_some() { "https" } else { "http" });
    connections::serve(listener, tls, app, limits, metrics, shutdown_signal(terminate, interrupt)).await;
    tracing::info!("stopped");
    Ok(())
}

/// The TLS pair of `--tls-cert`/`--tls-key`; without it, plain HTTP, on loopback only unless
/// `--allow-plain-http` says a proxy in front terminates TLS.
fn certificate(args: &ServeArgs) -> Result<Option<Arc<Certificate>>, StartupError> {
    let policy = Permissions::allowing_insecure(args.allow_insecure_permissions);
    match (&args.tls_cert, &args.tls_key) {
        (Some(cert), Some(key)) => {
            let files = TlsFiles { cert: cert.clone(), key: key.clone(), policy };
            let certificate = Certificate::load(files)?;
            tracing::info!(cert = %cert.display(), key = %key.display(), "TLS certificate loaded");
            Ok(Some(certificate))
        }
        _ if args.listen.ip().is_loopback() => Ok(None),
        _ if args.allow_plain_http => {
            tracing::warn!(addr = %args.listen, "plain HTTP on a non-loopback address (--allow-plain-http)");
            Ok(None)
        }
        _ => Err(StartupError::PlainHttp { addr: args.listen }),
    }
}

/// On SIGHUP, reads the token file and the TLS pair again. What fails to load is logged and
/// the one in use stays: a typo in a renewed file must not lock out every writer or robot.
async fn reload_on_hangup(
    hangups: Option<Signal>,
    tokens: Arc<TokenFile>,
    certificate: Option<Arc<Certificate>>,
) {
    let Some(mut hangups) = hangups else {
        tracing::warn!("cannot listen for SIGHUP: reloading needs a restart");
        return;
    };
    while hangups.recv().await.is_some() {
        let (tokens, certificate) = (Arc::clone(&tokens), certificate.clone());
        // File reads: on the blocking pool.
        let _ = tokio::task::spawn_blocking(move || reload(&tokens, certificate.as_deref())).await;
    }
}

fn reload(tokens: &TokenFile, certificate: Option<&Certificate>) {
    match tokens.reload() {
        Ok(t) => tracing::info!(
            path = %tokens.path().display(),
            names = ?t.names().collect::<Vec<_>>(),
            "SIGHUP: API tokens reloaded"
        ),
        Err(e) => tracing::error!("SIGHUP: API tokens not reloaded, the previous ones stay: {e}"),
    }
    if let Some(certificate) = certificate {
        match certificate.reload() {
            Ok(()) => {
                tracing::info!(cert = %certificate.files().cert.display(), "SIGHUP: TLS certificate reloaded")
            }
            Err(e) => tracing::error!("SIGHUP: TLS certificate not reloaded, the previous one stays: {e}"),
        }
    }
}

/// The connection bounds from the flags, the cap kept under the file descriptor limit.
fn connection_limits(args: &ServeArgs, fd_limit: u64) -> connections::Limits {
    let max_connections = connections::connection_cap(args.max_connections, fd_limit);
    if max_connections < args.max_connections {
        tracing::warn!(
            requested = args.max_connections,
            max_connections,
            fd_limit,
            "--max-connections lowered to stay under the file descriptor limit"
        );
    }
    let limits = connections::Limits {
        header_read_timeout: args.header_read_timeout,
        body_read_timeout: args.body_read_timeout,
        idle_timeout: args.idle_timeout,
        max_connections,
        shutdown_timeout: args.shutdown_timeout,
    };
    tracing::info!(
        max_connections,
        header_read_timeout = ?limits.header_read_timeout,
        body_read_timeout = ?limits.body_read_timeout,
        idle_timeout = ?limits.idle_timeout,
        shutdown_timeout = ?limits.shutdown_timeout,
        "connection limits"
    );
    limits
}
