//! Service configuration: command-line flags with environment fallbacks.

use clap::Args;
use std::net::SocketAddr;
use std::path::PathBuf;

/// Largest accepted request body: a specification with gains is a few kilobytes.
pub const BODY_LIMIT_BYTES: usize = 1024 * 1024;

/// `pdc-gains serve` flags.
#[derive(Args, Debug, Clone)]
pub struct ServeArgs {
    /// Address to listen on (port 0 picks a free port; the bound address is logged).
    #[arg(long, env = "PDC_GAINS_LISTEN", default_value = "127.0.0.1:8080")]
    pub listen: SocketAddr,
    /// Directory for the database, the signing keys and the generated API token.
    #[arg(long, env = "PDC_GAINS_DATA_DIR", default_value = "./data")]
    pub data_dir: PathBuf,
    /// File holding the bearer token for writes; generated into the data dir when absent.
    #[arg(long, env = "PDC_GAINS_API_TOKEN_FILE")]
    pub api_token_file: Option<PathBuf>,
    /// Accept key files and the token readable by group or others, and a keys directory others
    /// may write (each logged as a warning). By default the start refuses them, as ssh does.
    #[arg(long, env = "PDC_GAINS_ALLOW_INSECURE_PERMISSIONS")]
    pub allow_insecure_permissions: bool,
    /// Also require the token for reads (by default reads are public).
    #[arg(long, env = "PDC_GAINS_REQUIRE_TOKEN_FOR_READS")]
    pub require_token_for_reads: bool,
    /// Syntheses run at once (default: one core fewer than the machine has, at least one, so that
    /// downloads keep a core while syntheses run).
    #[arg(long, env = "PDC_GAINS_SYNTHESIS_WORKERS")]
    pub synthesis_workers: Option<usize>,
    /// Syntheses that may wait for a worker before new ones get 503.
    #[arg(long, env = "PDC_GAINS_SYNTHESIS_QUEUE", default_value_t = 4)]
    pub synthesis_queue: usize,
    /// Scheduling of solver threads: `idle` (Linux SCHED_IDLE: any request handler preempts
    /// them, so downloads stay fast while syntheses run, but syntheses crawl on a machine busy
    /// with other work), `low` (nice 10) or `normal`.
    #[arg(long, env = "PDC_GAINS_SOLVER_PRIORITY", value_enum, default_value_t = SolverPriority::Idle)]
    pub solver_priority: SolverPriority,
    /// Log format.
    #[arg(long, env = "PDC_GAINS_LOG_FORMAT", value_enum, default_value_t = LogFormat::Compact)]
    pub log_format: LogFormat,
}

/// How solver threads are scheduled against request handlers (see `http::solver_threads`).
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum SolverPriority {
    Idle,
    Low,
    Normal,
}

#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum LogFormat {
    Compact,
    Json,
}

impl ServeArgs {
    pub fn workers(&self) -> usize {
        self.synthesis_workers
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get().saturating_sub(1)))
            .max(1)
    }
}
