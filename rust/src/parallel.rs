//! The thread pool every kernel runs in, safe across `fork()`.
//!
//! torch `DataLoader` workers are forked from the parent process. A rayon pool created before
//! the fork exists in the child only as memory: its threads did not survive, and the first job
//! sent to it would wait forever. We therefore own the pool (never rayon's global one) and tag it
//! with the pid that built it. When a kernel runs in a process with another pid, the inherited
//! pool is leaked (its threads are gone; dropping it could block) and a fresh one is built.
//!
//! Thread count: `set_num_threads(n)` or the `BEVLOC_NUM_THREADS` environment variable; default
//! is the number of available cores in the process that first used the pool, and 1 in forked
//! children (the DataLoader already parallelises across workers) unless the variable is set.

use std::sync::{Arc, Mutex};

use rayon::ThreadPool;

use crate::error::{BevlocError, Result};

struct PoolState {
    pid: u32,
    threads: usize,
    pool: Arc<ThreadPool>,
}

static POOL: Mutex<Option<PoolState>> = Mutex::new(None);
/// Threads asked for by `set_num_threads` (0 = not set).
static REQUESTED: Mutex<usize> = Mutex::new(0);
/// The pid of the first process that built a pool; a different pid means we are a fork child.
static FIRST_PID: Mutex<Option<u32>> = Mutex::new(None);

fn env_threads() -> Option<usize> {
    std::env::var("BEVLOC_NUM_THREADS").ok()?.trim().parse::<usize>().ok().filter(|&n| n > 0)
}

fn default_threads(pid: u32) -> usize {
    if let Some(n) = env_threads() {
        return n;
    }
    let mut first = FIRST_PID.lock().unwrap_or_else(|e| e.into_inner());
    let first_pid = *first.get_or_insert(pid);
    if first_pid != pid {
        1
    } else {
        std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1)
    }
}

fn build(threads: usize) -> Result<ThreadPool> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("bevloc-{i}"))
        .build()
        .map_err(|e| BevlocError::Internal { kernel: "thread pool".into(), message: e.to_string() })
}

/// The pool for this process, rebuilt after a fork or a change of thread count.
pub fn pool() -> Result<Arc<ThreadPool>> {
    let pid = std::process::id();
    let mut guard = POOL.lock().unwrap_or_else(|e| e.into_inner());
    let requested = *REQUESTED.lock().unwrap_or_else(|e| e.into_inner());
    let want = if requested > 0 { requested } else { default_threads(pid) };
    match guard.as_ref() {
        Some(s) if s.pid == pid && s.threads == want => return Ok(s.pool.clone()),
        Some(s) if s.pid != pid => {
            // Inherited through fork(): its worker threads do not exist here. Leak it.
            if let Some(old) = guard.take() {
                std::mem::forget(old);
            }
        }
        _ => {}
    }
    let pool = Arc::new(build(want)?);
    *guard = Some(PoolState { pid, threads: want, pool: pool.clone() });
    Ok(pool)
}

/// Run `f` inside the bevloc pool. A panic inside `f` becomes `BevlocError::Internal`.
pub fn install<T: Send>(kernel: &str, f: impl FnOnce() -> Result<T> + Send) -> Result<T> {
    let pool = pool()?;
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| pool.install(f))) {
        Ok(r) => r,
        Err(payload) => {
            let message = payload
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".into());
            Err(BevlocError::Internal { kernel: kernel.into(), message })
        }
    }
}

/// Set the number of kernel threads for this process (`n >= 1`).
pub fn set_num_threads(n: usize) -> Result<()> {
    if n == 0 {
        return Err(BevlocError::value("n", "thread count must be >= 1"));
    }
    *REQUESTED.lock().unwrap_or_else(|e| e.into_inner()) = n;
    Ok(())
}

/// The number of threads the next kernel call will use.
pub fn num_threads() -> usize {
    let requested = *REQUESTED.lock().unwrap_or_else(|e| e.into_inner());
    if requested > 0 {
        requested
    } else {
        default_threads(std::process::id())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rayon::prelude::*;

    #[test]
    fn install_runs_and_reports_panics() {
        let s: i64 = install("sum", || Ok((0..1000i64).into_par_iter().sum())).unwrap();
        assert_eq!(s, 499500);
        let e = install::<()>("boom", || panic!("bad index")).unwrap_err();
        assert!(matches!(e, BevlocError::Internal { .. }), "{e:?}");
        assert!(e.to_string().contains("bad index"));
    }

    #[test]
    fn zero_threads_is_rejected() {
        assert!(set_num_threads(0).is_err());
    }
}
