//! Where solver work runs: one OS thread per synthesis, behind the admission and worker
//! semaphores, at a priority below the request handlers'.

use super::error::ApiError;
use super::ApiContext;
use crate::configuration::SolverPriority;
use crate::telemetry::{InFlight, Metrics};
use std::sync::Arc;
use tokio::sync::{OwnedSemaphorePermit, Semaphore};

/// Threads one synthesis (or simulation) uses: its own. `--synthesis-workers` counts cores, so a
/// synthesis must not fan out onto the cores it leaves to downloads.
pub(super) const SOLVER_THREADS: usize = 1;

/// Where admitted work runs: `--synthesis-workers` solver threads at once, with up to
/// `--synthesis-queue` more admitted jobs waiting, at `--solver-priority`.
pub(crate) struct SolverPool {
    /// Workers plus queue places; none left means 503.
    admission: Arc<Semaphore>,
    /// Jobs actually running.
    workers: Arc<Semaphore>,
    priority: SolverPriority,
}

impl SolverPool {
    pub(crate) fn new(workers: usize, queue: usize, priority: SolverPriority) -> Self {
        Self {
            admission: Arc::new(Semaphore::new(workers + queue)),
            workers: Arc::new(Semaphore::new(workers)),
            priority,
        }
    }

    /// Admits a job, or refuses it with 503 and `Retry-After`.
    fn admit(&self, metrics: &Arc<Metrics>) -> Result<Admission, ApiError> {
        let Ok(permit) = Arc::clone(&self.admission).try_acquire_owned() else {
            metrics.synthesis_rejected();
            return Err(ApiError::Overloaded { retry_after_secs: 5 });
        };
        Ok(Admission {
            permit: Arc::new((permit, metrics.synthesis_started())),
            workers: Arc::clone(&self.workers),
            priority: self.priority,
        })
    }
}

/// A job's place among the admitted ones (`--synthesis-workers` running plus
/// `--synthesis-queue` waiting): taken before any work that can cost more than a millisecond,
/// held until the job's last step ends. None left means 503 at once, so a burst queues briefly
/// and then gets 503 instead of starving downloads.
pub(super) struct Admission {
    /// Shared with the solver thread, so that a job whose awaiting task is dropped still holds
    /// its place until its thread ends.
    permit: Arc<(OwnedSemaphorePermit, InFlight)>,
    workers: Arc<Semaphore>,
    priority: SolverPriority,
}

/// Admits a job into the context's pool, or refuses it with 503 and `Retry-After`.
pub(super) fn admit(ctx: &ApiContext) -> Result<Admission, ApiError> {
    ctx.solvers().admit(ctx.metrics())
}

impl Admission {
    /// Runs one step of the admitted job on a solver thread of its own, at solver priority,
    /// once a worker is free.
    pub(super) async fn run<T, F>(&self, work: F) -> Result<T, ApiError>
    where
        T: Send + 'static,
        F: FnOnce() -> T + Send + 'static,
    {
        let worker =
            Arc::clone(&self.workers).acquire_owned().await.map_err(|e| ApiError::Internal(e.to_string()))?;
        let priority = self.priority;
        let admitted = Arc::clone(&self.permit);
        let (tx, rx) = tokio::sync::oneshot::channel();
        std::thread::Builder::new()
            .name("synthesis".into())
            .spawn(move || {
                let _held = (admitted, worker);
                lower_priority(priority);
                let _ = tx.send(work());
            })
            .map_err(|e| ApiError::Internal(format!("cannot start a synthesis thread: {e}")))?;
        // A dropped sender means the work panicked.
        rx.await.map_err(|_| ApiError::Internal("a synthesis panicked".into()))
    }
}

/// Admits a one-step job and runs it (see [`admit`] and [`Admission::run`]).
pub(super) async fn run_blocking<T, F>(ctx: &ApiContext, work: F) -> Result<T, ApiError>
where
    T: Send + 'static,
    F: FnOnce() -> T + Send + 'static,
{
    admit(ctx)?.run(work).await
}

/// Lowers the calling thread's priority (Linux: policy and nice value are per thread, and the
/// threads it starts inherit them).
///
/// `Idle` is `SCHED_IDLE`: the thread gets a core only when no download, health check or store
/// write wants it, and a waking handler preempts it at once. Measured with `scripts/bench-http`
/// on 2 cores, p99 of downloads while syntheses run: nice 10, 6.5-8 ms; `SCHED_IDLE`, 4.1-4.5 ms.
/// Syntheses are not starved for good (the class keeps a small share, and the admission queue
/// answers 503 before work piles up), but on a machine busy with other work they crawl, hence
/// `Low`. Where `SCHED_IDLE` is not available, `Idle` falls back to nice 19.
pub(crate) fn lower_priority(priority: SolverPriority) {
    match priority {
        SolverPriority::Normal => {}
        SolverPriority::Low => set_nice(10),
        SolverPriority::Idle => {
            if !set_sched_idle() {
                set_nice(19);
            }
        }
    }
}

#[cfg(target_os = "linux")]
fn set_sched_idle() -> bool {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: sched_setscheduler only reads `param`; pid 0 is the calling thread.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) == 0 }
}

#[cfg(not(target_os = "linux"))]
fn set_sched_idle() -> bool {
    false
}

/// Raises the calling thread's nice value to `nice`, never lowers it (a service started under
/// `nice -n 15` keeps 15 for its solvers, even as root).
fn set_nice(nice: libc::c_int) {
    // SAFETY: getpriority and setpriority have no memory-safety preconditions; a failure only
    // leaves the priority as it was.
    unsafe {
        if libc::getpriority(libc::PRIO_PROCESS, 0) < nice {
            libc::setpriority(libc::PRIO_PROCESS, 0, nice);
        }
    }
}

#[cfg(all(test, target_os = "linux"))]
mod tests {
    use super::*;

    /// The policy and nice value a fresh thread ends up with after `lower_priority`, read back
    /// with the kernel's getters (not the setters' return values).
    fn applied(priority: SolverPriority) -> (libc::c_int, libc::c_int) {
        std::thread::spawn(move || {
            lower_priority(priority);
            // SAFETY: plain getters for the calling thread.
            unsafe { (libc::sched_getscheduler(0), libc::getpriority(libc::PRIO_PROCESS, 0)) }
        })
        .join()
        .unwrap()
    }

    #[test]
    fn each_priority_reaches_the_kernel() {
        // SAFETY: plain getter for the calling thread.
        let base = unsafe { libc::getpriority(libc::PRIO_PROCESS, 0) };
        assert_eq!(applied(SolverPriority::Idle).0, libc::SCHED_IDLE);
        assert_eq!(applied(SolverPriority::Low), (libc::SCHED_OTHER, base.max(10)));
        assert_eq!(applied(SolverPriority::Normal), (libc::SCHED_OTHER, base));
    }

    #[test]
    fn threads_started_by_a_solver_thread_inherit_its_policy() {
        let inner = std::thread::spawn(|| {
            lower_priority(SolverPriority::Idle);
            // SAFETY: plain getter for the calling thread.
            std::thread::scope(|s| s.spawn(|| unsafe { libc::sched_getscheduler(0) }).join().unwrap())
        });
        assert_eq!(inner.join().unwrap(), libc::SCHED_IDLE);
    }
}
