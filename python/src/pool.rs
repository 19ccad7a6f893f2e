//! The thread pool every call from Python runs its parallel loops on.
//!
//! rayon's global pool cannot survive `fork()`: a forked child (the default
//! way `multiprocessing`, and so `gymnasium.vector.AsyncVectorEnv`, starts
//! workers on Linux before Python 3.14) inherits the pool's bookkeeping but
//! none of its threads, and its first parallel loop waits forever. So calls
//! from Python run on a pool of this module's, made again in a process whose
//! id differs from the one that made it. Results do not depend on the pool
//! (the crates' parallel loops are deterministic whatever the thread count);
//! its size is `RAYON_NUM_THREADS` or the number of cores.

use std::sync::{Arc, Mutex};

use pyo3::PyErr;
use pyo3::exceptions::PyRuntimeError;
use rayon::ThreadPool;

static POOL: Mutex<Option<(u32, Arc<ThreadPool>)>> = Mutex::new(None);

/// This process's pool. Call it with the GIL held: `fork()` from Python
/// needs the GIL too, so no fork can happen while the lock is taken.
pub fn pool() -> Result<Arc<ThreadPool>, PyErr> {
    let pid = std::process::id();
    let mut slot = POOL.lock().unwrap_or_else(|e| e.into_inner());
    if let Some((owner, pool)) = slot.as_ref()
        && *owner == pid
    {
        return Ok(Arc::clone(pool));
    }
    let pool = Arc::new(
        rayon::ThreadPoolBuilder::new()
            .thread_name(|i| format!("mpcvs-{i}"))
            .build()
            .map_err(|e| PyRuntimeError::new_err(format!("cannot start threads: {e}")))?,
    );
    if let Some(inherited) = slot.replace((pid, Arc::clone(&pool))) {
        // A pool inherited through fork: its threads do not exist here, and
        // dropping it would wait on them. Leak it.
        std::mem::forget(inherited);
    }
    Ok(pool)
}
